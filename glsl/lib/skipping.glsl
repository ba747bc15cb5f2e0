#ifndef GLVOL_LIB_SKIPPING
#define GLVOL_LIB_SKIPPING
// Empty-space skipping: march_skipping() marches only the grid pieces that
// overlap occupied bricks.  Included by raycast.frag after march_pieces().
// Twin: glvol/skipping.py (where the occupancy and its structures come from).
//
// The three kinds only differ in how they find the occupied intervals
// [a, b] along the ray (in increasing order): proxy (one interval per pixel
// from rasterized faces), hierarchy (a walk through the pyramid in the ray
// loop), segments (per-pixel lists from rasterized boxes).  Each interval
// becomes a range of *piece indices* of the ray's global grid; touching or
// overlapping ranges merge, so no piece is marched twice and every marched
// piece is exactly the piece "none" marches: same midpoint, same length,
// same partial flag.  Skipping changes speed, never the image.
//
// A skipped piece lies wholly outside the occupied intervals, so its
// midpoint lies in an empty brick (the bricks' one-voxel apron leaves half a
// voxel of slack for float error), where the sample cannot change the
// result (glvol/skipping.py explains why, per mode).

#if MODE == MODE_ISO
// Iso detects a crossing between consecutive samples: keep one more piece on
// each side of an interval so the sample pair around every crossing is the
// one "none" sees.
const int SKIP_PAD = 1;
#else
const int SKIP_PAD = 0;
#endif

// A pending range of piece indices lo..hi, marched when a gap follows it
// (or when run_flush asks); pieces up to done are marched already.
struct Run {
    int lo;
    int hi;
    bool open;
    int done;
};

void run_begin(out Run run) {
    run.lo = 0;
    run.hi = -1;
    run.open = false;
    run.done = -2147483647;
}

// Add the occupied interval [a, b] (not before the previous one); true if
// the mode asked to stop.  s_begin, s_end: the ray's whole interval.
bool run_add(inout Run run, float a, float b, Ray ray, float s_begin, float s_end, float grid,
             inout ModeState state, inout int steps) {
    a = max(a, s_begin);
    b = min(b, s_end);
    if (b < a) {
        return false;
    }
    int lo = int(floor((a - grid) * u_inv_step)) - SKIP_PAD;
    int hi = max(int(ceil((b - grid) * u_inv_step)) - 1, lo + SKIP_PAD) + SKIP_PAD;
    lo = max(lo, run.done + 1);
    if (hi < lo) {
        return false;
    }
    if (run.open && lo <= run.hi + 1) {
        run.hi = max(run.hi, hi);
        return false;
    }
    bool stop = run.open && march_pieces(ray, s_begin, s_end, grid, run.lo, run.hi, state, steps);
    run.lo = lo;
    run.hi = hi;
    run.open = true;
    return stop;
}

// March the pending range now (the mode state then counts its samples);
// true if the mode asked to stop.
bool run_flush(inout Run run, Ray ray, float s_begin, float s_end, float grid, inout ModeState state,
               inout int steps) {
    if (!run.open) {
        return false;
    }
    run.open = false;
    run.done = run.hi;
    return march_pieces(ray, s_begin, s_end, grid, run.lo, run.hi, state, steps);
}

bool run_end(Run run, Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
    return run.open && march_pieces(ray, s_begin, s_end, grid, run.lo, run.hi, state, steps);
}

#if VALUE_SKIPPING
// MIP / MinIP by value in the proxy and segment lists (glvol/skipping.py:
// value_floor, value_occupancy).  u_value_floor: a value no sample of the
// volume is below (mip), exactly; -inf (MinIP: +inf) where there is none.
// The bricks whose every sample equals it are left out of the occupancy,
// and the running extreme of a ray that has a sample starts there, as if it
// had sampled them: the maximum of the rest is the maximum of all.  Depth
// output is not compiled with it (the first sample reaching the maximum may
// lie in a skipped brick).
uniform float u_value_floor;

#if MODE == MODE_MIP
#define VALUE_EXTREME(a, b) max((a), (b))
#else
#define VALUE_EXTREME(a, b) min((a), (b))
#endif

// False if the ray takes fewer than three pieces (then it is marched whole,
// where whether it has a sample at all is decided piece by piece); else its
// running extreme starts at the floor: piece n_first + 1 is whole, so "none"
// samples it and its extreme is at least the floor.
bool value_floor_begin(inout ModeState state, float s_begin, float s_end, float grid) {
    int n_first = int(floor((s_begin - grid) * u_inv_step));
    int n_last = int(ceil((s_end - grid) * u_inv_step)) - 1;
    if (n_last - n_first < 2) {
        return false;
    }
    state.value = VALUE_EXTREME(state.value, u_value_floor);
    return true;
}
#endif

#if SKIPPING == SKIPPING_PROXY
// Per pixel (first entry, first exit, -last exit) of the occupied set's
// boundary faces, BIG where none (proxy.frag).  An exit before any entry
// means the ray starts inside the occupied set.
layout(binding = PROXY_UNIT) uniform sampler2D u_proxy;

bool march_skipping(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
#if VALUE_SKIPPING
    if (!value_floor_begin(state, s_begin, s_end, grid)) {
        return march(ray, s_begin, s_end, grid, state, steps);
    }
#endif
    vec4 c = texelFetch(u_proxy, ivec2(gl_FragCoord.xy), 0);
    const float NONE = 0.5 * BIG;
    if (c.r >= NONE && c.g >= NONE) {
        return false;
    }
    float a = c.g < c.r ? s_begin : c.r;
    float b = c.b >= NONE ? s_end : -c.b;
    Run run;
    run_begin(run);
    if (run_add(run, a, b, ray, s_begin, s_end, grid, state, steps)) {
        return true;
    }
    return run_end(run, ray, s_begin, s_end, grid, state, steps);
}
#elif SKIPPING == SKIPPING_HIERARCHY
#include "lib/hierarchy.glsl"
#elif SKIPPING == SKIPPING_SEGMENTS
#include "lib/segments.glsl"
#else
#error "unknown SKIPPING"
#endif

#endif
