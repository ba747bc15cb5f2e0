#ifndef GLVOL_LIB_COMMON
#define GLVOL_LIB_COMMON

const float BIG = 3.0e38;
// Pieces shorter than this fraction of a step are dropped (GPU and reference alike).
const float PIECE_EPSILON = 1.0e-5;

#endif
