#ifndef GLVOL_LIB_COMMON
#define GLVOL_LIB_COMMON

// BIG, PIECE_EPSILON and the binding points are #defines from glvol/constants.py.
// More pieces than any ray has: march_pieces(..., -ALL_PIECES, ALL_PIECES, ...) marches them all.
const int ALL_PIECES = 0x7FFFFFFF;

// llvmpipe ends every loop of a shader invocation once all its loops
// together have run 65 535 iterations (one counter per invocation, nested
// loops included; Mesa's LP_MAX_TGSI_LOOP_ITERATIONS), silently.  Loops
// whose count depends on the data are written MARCH_LOOP(guard, body): with
// LONG_RAYS (glvol/limits.py decides, and bounds the total) each iteration
// runs LOOP_UNROLL guarded copies of the body, written out (a compiler
// unrolls a constant-count loop only while its body is small); without it,
// the plain loop (the copies cost ~2x on llvmpipe's hot path).
#if LONG_RAYS
#define LOOP_UNROLL 8
#define MARCH_LOOP(guard, body) while (guard) { \
    if (guard) { body; } if (guard) { body; } if (guard) { body; } if (guard) { body; } \
    if (guard) { body; } if (guard) { body; } if (guard) { body; } if (guard) { body; } }
#else
#define LOOP_UNROLL 1
#define MARCH_LOOP(guard, body) while (guard) { body; }
#endif

#endif
