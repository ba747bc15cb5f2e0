#ifndef GLVOL_LIB_COMMON
#define GLVOL_LIB_COMMON

// BIG, PIECE_EPSILON and the binding points are #defines from glvol/constants.py.
// More pieces than any ray has: march_pieces(..., -ALL_PIECES, ALL_PIECES, ...) marches them all.
const int ALL_PIECES = 0x7FFFFFFF;

#endif
