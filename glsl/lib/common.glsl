#ifndef GLVOL_LIB_COMMON
#define GLVOL_LIB_COMMON

const float BIG = 3.0e38;
// Pieces shorter than this fraction of a step are dropped (GPU and reference alike).
const float PIECE_EPSILON = 1.0e-5;
// More pieces than any ray has: march_pieces(..., -ALL_PIECES, ALL_PIECES, ...) marches them all.
const int ALL_PIECES = 0x7FFFFFFF;

#endif
