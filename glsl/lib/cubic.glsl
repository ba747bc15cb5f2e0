#ifndef GLVOL_LIB_CUBIC
#define GLVOL_LIB_CUBIC
// Tricubic reconstruction: not implemented yet.
#error "filter cubic is not implemented in this build"
#endif
