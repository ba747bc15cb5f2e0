#version 450 core
// The single-pass ray caster: one fragment per covered pixel; the ray is cut
// into pieces of a global grid (grid + n * step) that count for their true
// length, each piece is sampled at its midpoint and handed to the mode's
// hooks mode_begin / mode_step / mode_end.  Twin: glvol/reference/march.py:march.

#include "lib/common.glsl"
#include "lib/camera.glsl"
#include "lib/volume.glsl"
#include "lib/transfer.glsl"
#include "lib/clipping.glsl"
#if JITTER
#include "lib/hash.glsl"
uniform uint u_jitter_pass;  // [render] samples: which of the jittered passes this is
#endif

uniform float u_step;        // dt, world units
uniform float u_inv_step;
#if TERMINATION
uniform float u_min_transmittance;  // 1 - termination
float min_transmittance;            // its copy, set first in main() (lib/transfer.glsl says why)
#endif
#if BACKGROUND
uniform vec3 u_background;   // linear RGB, composited last
#endif
// AOV_ERROR: dvr refines its march (lib/error_refine.glsl); mip and minip
// find the exact extreme after it (ERROR_EXTREME: lib/error_extreme.glsl)
// or, with the cubic filters, march coarser rules beside it (lib/coarse.glsl).
#if AOV_ERROR && MODE == MODE_DVR
#include "lib/error_refine.glsl"
#elif AOV_ERROR && ERROR_EXTREME
#include "lib/error_extreme.glsl"
#elif AOV_ERROR && MODE != MODE_DVR
#include "lib/coarse.glsl"
#endif

#if MODE == MODE_DVR
#include "modes/dvr.glsl"
#elif MODE == MODE_MIP || MODE == MODE_MINIP
#include "modes/mip.glsl"
#elif MODE == MODE_AVERAGE
#include "modes/average.glsl"
#elif MODE == MODE_ISO
#include "modes/iso.glsl"
#elif MODE == MODE_CEILING || MODE == MODE_CEILING_TF
#include "modes/ceiling.glsl"
#else
#error "unknown MODE"
#endif

#if BRICKS != BRICKS_NONE
#include "lib/bricks.glsl"
#endif

layout(location = 0) out vec4 out_color;
#if DEPTH_OUTPUT
layout(location = LOC_DEPTH) out float out_depth;
#endif
#if AOV_STEPS
layout(location = LOC_STEPS) out float out_steps;
#endif
#if AOV_NORMAL
layout(location = LOC_NORMAL) out vec4 out_normal;  // mode_normal(): modes/iso.glsl
#endif
#if AOV_ERROR
// mip, minip: differences of the coarser rules (lib/coarse.glsl): step
// 2h phase 0 - 1, step 4h phases 0 - 2 and 1 - 3 (0 where the pixel marches
// the other pair); with ERROR_EXTREME image - limit, 0, 0.  dvr: image -
// refined, (margin, 0, 0, 0), 0.
layout(location = LOC_COARSE) out vec4 out_coarse_2h;
layout(location = LOC_COARSE + 1) out vec4 out_coarse_4h_even;
layout(location = LOC_COARSE + 2) out vec4 out_coarse_4h_odd;
#endif

// Grid piece n cut to [s_begin, s_end]: its ends sa, sb; false where it is
// too thin to sample (PIECE_EPSILON steps).
bool partial_piece(int n, float s_begin, float s_end, float grid, out float sa, out float sb) {
    sa = max(grid + float(n) * u_step, s_begin);
    sb = min(grid + float(n) * u_step + u_step, s_end);
    return sb - sa > PIECE_EPSILON * u_step;
}

// Grid piece n, cut to [s_begin, s_end] if it is partial: sample it at its
// midpoint and hand it to the mode; true if the mode asked to stop (early
// termination, opaque hit).
bool march_piece(Ray ray, int n, float s_begin, float s_end, float grid, bool partial,
                 inout ModeState state, inout int steps) {
    float sa = grid + float(n) * u_step;
    float sb = sa + u_step;
    float dt = u_step;
    if (partial) {
        if (!partial_piece(n, s_begin, s_end, grid, sa, sb)) {
            return false;
        }
        dt = sb - sa;
    }
#if PREINTEGRATED
    vec3 tc = to_texcoord(ray.origin + sb * ray.dir);  // back end; dvr keeps the front
#else
    vec3 tc = to_texcoord(ray.origin + (0.5 * (sa + sb)) * ray.dir);
#endif
    float value = sample_volume(tc);
    steps += 1;
    bool stop = mode_step(state, value, tc, ray, sa, dt, partial);
#if AOV_ERROR && MODE == MODE_DVR
    mode_refine(state, value, ray, sa, dt, partial);
#elif AOV_ERROR && MODE != MODE_DVR && !ERROR_EXTREME
    mode_coarse_step(state, value, n, dt);
#endif
    return stop;
}

#if SPLIT_PARTIAL_PIECES
// Whole grid piece n, its sample point tc_first + n * tc_step in texture
// coordinates (the same point as march_piece's, one multiply-add instead of
// a position and its mapping per sample).
bool march_whole_piece(Ray ray, int n, float grid, vec3 tc_first, vec3 tc_step,
                       inout ModeState state, inout int steps) {
    vec3 tc = tc_first + float(n) * tc_step;
    // bricks: sample_volume maps tc into the brick's texture, exactly
    // (lib/volume.glsl); stepping through brick coordinates instead moved
    // the samples by float32 rounding (docs/bricks.md)
    float value = sample_volume(tc);
    steps += 1;
    bool stop = mode_step(state, value, tc, ray, grid + float(n) * u_step, u_step, false);
#if AOV_ERROR && MODE == MODE_DVR
    mode_refine(state, value, ray, grid + float(n) * u_step, u_step, false);
#elif AOV_ERROR && MODE != MODE_DVR && !ERROR_EXTREME
    mode_coarse_step(state, value, n, u_step);
#endif
    return stop;
}
#endif

#if BRICKS == BRICKS_MARCH && SKIPPING != SKIPPING_NONE
// Skipping inside a brick (march_brick): the walk runs over the brick's part
// of the ray, but marches only the brick's own run of pieces, cut where the
// ray's whole interval cuts them.
float brick_ray_begin;
float brick_ray_end;
int brick_run_lo;
int brick_run_hi;
#endif

// March the grid pieces that overlap [s_begin, s_end], only those numbered
// n_lo..n_hi (empty-space skipping picks them); true if the mode asked to
// stop.  MARCH_LOOP: lib/common.glsl (the driver's loop limit);
// glvol/limits.py bounds the pieces of a ray.
bool march_pieces(Ray ray, float s_begin, float s_end, float grid, int n_lo, int n_hi,
                  inout ModeState state, inout int steps) {
#if BRICKS == BRICKS_MARCH && SKIPPING != SKIPPING_NONE
    s_begin = brick_ray_begin;
    s_end = brick_ray_end;
    n_lo = max(n_lo, brick_run_lo);
    n_hi = min(n_hi, brick_run_hi);
#endif
    int n_first = int(floor((s_begin - grid) * u_inv_step));
    int n_last = int(ceil((s_end - grid) * u_inv_step)) - 1;
    int n = max(n_first, n_lo);
    int n_end = min(n_last, n_hi);
    bool stop = false;
#if AOV_ERROR && MODE != MODE_DVR && !ERROR_EXTREME
    coarse_begin(n_first, n_last, s_begin, s_end, grid);
#endif
#if SPLIT_PARTIAL_PIECES
    // The mode does extra work on the two pieces the interval cuts (dvr:
    // opacity correction).  They take the outer loop; whole pieces run in
    // the inner loop, compiled with partial = false, so its body has none of
    // that work (a CPU rasterizer runs both sides of a divergent branch).
    while (n <= n_end && !stop) {
        const int end_pieces = 1;
        if (n == n_first || n == n_last) {
            stop = march_piece(ray, n, s_begin, s_end, grid, true, state, steps);
            ++n;
        } else {
            int n_whole_end = min(n_end, n_last - end_pieces);
#if PREINTEGRATED
            const float at = 1.0;  // the back end (march_piece)
#else
            const float at = 0.5;
#endif
            vec3 tc_first = to_texcoord(ray.origin + (grid + at * u_step) * ray.dir);
            vec3 tc_step = ray.dir * (u_step * u_inv_extent);
            MARCH_LOOP(n <= n_whole_end && !stop,
                       stop = march_whole_piece(ray, n, grid, tc_first, tc_step, state, steps); ++n)
#if ISO_DEFERRED
            if (stop) {
                stop = mode_resume(state, ray);  // modes/iso.glsl: the bracket the loop stopped at
            }
#endif
        }
    }
#else
    MARCH_LOOP(n <= n_end && !stop,
               stop = march_piece(ray, n, s_begin, s_end, grid, n == n_first || n == n_last, state, steps); ++n)
#endif
    return stop;
}

bool march(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
    return march_pieces(ray, s_begin, s_end, grid, -ALL_PIECES, ALL_PIECES, state, steps);
}

#if SKIPPING != SKIPPING_NONE
#include "lib/skipping.glsl"
#endif

#if BRICKS == BRICKS_MARCH
// The sample point march_pieces computes for piece n (the same expressions,
// so the same float32 values).
vec3 piece_texcoord(Ray ray, int n, int n_first, int n_last, float s_begin, float s_end, float grid) {
#if PREINTEGRATED
    const float at = 1.0;
#else
    const float at = 0.5;
#endif
#if SPLIT_PARTIAL_PIECES
    if (n != n_first && n != n_last) {
        vec3 tc_first = to_texcoord(ray.origin + (grid + at * u_step) * ray.dir);
        vec3 tc_step = ray.dir * (u_step * u_inv_extent);
        return tc_first + float(n) * tc_step;
    }
#endif
    float sa = grid + float(n) * u_step;
    float sb = sa + u_step;
    if (n == n_first || n == n_last) {
        sa = max(sa, s_begin);
        sb = min(sb, s_end);
    }
#if PREINTEGRATED
    return to_texcoord(ray.origin + sb * ray.dir);
#else
    return to_texcoord(ray.origin + (0.5 * (sa + sb)) * ray.dir);
#endif
}

#if MODE == MODE_ISO
// Sort-last (glvol/sortlast.py): a region's rays start here without the
// sample in front of its first piece, which the region in front took.  A
// crossing belongs to the region that holds its later sample, so the region
// takes piece p's last sample as its previous one, by march_piece's
// expressions (the first piece's cut end; a whole piece's midpoint, at
// piece_texcoord's point); it lies within 1.5 steps of the brick (the apron).
void region_previous_sample(Ray ray, int p, int n_first, int n_last, float s_begin, float s_end, float grid,
                            inout ModeState state) {
    float sa = grid + float(p) * u_step;
    if (p == n_first) {
        float sb = min(sa + u_step, s_end);
        sa = max(sa, s_begin);
        float dt = sb - sa;
        if (dt <= PIECE_EPSILON * u_step) {
            return;  // march_piece samples nothing there: the ray's first sample is this region's
        }
        state.s_prev = sa + dt;
        state.v_prev = iso_sample(ray, sa + dt);
    } else {
        state.s_prev = sa + 0.5 * u_step;
        state.v_prev = sample_volume(piece_texcoord(ray, p, n_first, n_last, s_begin, s_end, grid));
    }
    state.has_prev = true;
}
#endif

// March the pieces of [s_begin, s_end] whose sample lies in this brick
// (in_brick).  Sample points move monotonically along the ray, so the owned
// pieces are one run of piece numbers: its ends are found by testing the
// pieces around the brick's slab interval (one piece of margin each side),
// and the run is marched without a test per sample.  `marched`: whether
// any piece was; returns true if the mode asked to stop.
bool march_brick(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps,
                 out bool marched) {
    marched = false;
    float b_near;
    float b_far;
    if (!intersect_brick(ray, b_near, b_far)) {
        return false;
    }
    int n_first = int(floor((s_begin - grid) * u_inv_step));
    int n_last = int(ceil((s_end - grid) * u_inv_step)) - 1;
    int n_lo = max(int(floor((b_near - grid) * u_inv_step)) - 1, n_first);
    int n_hi = min(int(ceil((b_far - grid) * u_inv_step)) + 1, n_last);
    while (n_lo <= n_hi && !in_brick(piece_texcoord(ray, n_lo, n_first, n_last, s_begin, s_end, grid))) {
        ++n_lo;
    }
    while (n_hi >= n_lo && !in_brick(piece_texcoord(ray, n_hi, n_first, n_last, s_begin, s_end, grid))) {
        --n_hi;
    }
    if (n_lo > n_hi) {
        return false;
    }
    marched = true;
#if MODE == MODE_ISO
    if (u_brick_region != 0 && !state.has_prev && n_lo > n_first) {
        region_previous_sample(ray, n_lo - 1, n_first, n_last, s_begin, s_end, grid, state);
    }
#endif
#if SKIPPING == SKIPPING_NONE
    bool stop = march_pieces(ray, s_begin, s_end, grid, n_lo, n_hi, state, steps);
#else
    // The single texture's skipping walk (hierarchy or segment lists), over
    // the pieces n_lo..n_hi and those it pads them with (one either side,
    // SKIP_PAD more for iso): it marches those of them the single pass marches.
    brick_ray_begin = s_begin;
    brick_ray_end = s_end;
    brick_run_lo = n_lo;
    brick_run_hi = n_hi;
    float walk_begin = max(s_begin, grid + float(n_lo - 1 - SKIP_PAD) * u_step);
    float walk_end = min(s_end, grid + float(n_hi + 2 + SKIP_PAD) * u_step);
    bool stop = march_skipping(ray, walk_begin, walk_end, grid, state, steps);
#endif
#if MODE == MODE_ISO && ISO_OPAQUE
    // The single pass refines the first bracket in mode_end; the volume is
    // this brick's texture only here (the bracket lies within the apron).
    if (state.bracketed) {
        iso_segment(state, ray, state.s_prev, state.v_prev, state.s_next, state.v_next);
        state.bracketed = false;
    }
#endif
    return stop;
}
#endif

void main() {
    volume_begin();
    transfer_begin();
#if TERMINATION
    min_transmittance = u_min_transmittance;
#endif
    Ray ray = camera_ray(gl_FragCoord.xy);
    ModeState state;
    int steps = 0;
#if BRICKS == BRICKS_NONE
    mode_begin(state);
#else
    bool ended;
    brick_state_load(state, steps, ended);
#endif
#if BRICKS != BRICKS_RESOLVE
    float s_near;
    float s_far;
#if BRICKS == BRICKS_MARCH
    bool marched = false;  // a fragment whose ray takes no piece here leaves its state as it is
    if (!ended && intersect_box(ray, s_near, s_far)) {
#else
    if (intersect_box(ray, s_near, s_far)) {
#endif
#if JITTER
        float jitter = pixel_jitter(gl_FragCoord.xy, u_viewport, u_jitter_pass);
#else
        const float jitter = 1.0;
#endif
        // The grid is anchored at the ray's entry; jitter shifts it back by
        // a fraction of a step, so the first piece is partial.
        float grid = s_near - (1.0 - jitter) * u_step;
        // Clip planes, crop box and mesh depth cut the interval, not the grid.
        if (clip_ray(ray, s_near, s_far)) {
#if BRICKS == BRICKS_MARCH
            ended = march_brick(ray, s_near, s_far, grid, state, steps, marched);
#elif SKIPPING == SKIPPING_NONE
            march(ray, s_near, s_far, grid, state, steps);
#else
            march_skipping(ray, s_near, s_far, grid, state, steps);
#endif
#if AOV_ERROR && ERROR_EXTREME
            state.limit = ray_extreme(ray, s_near, s_far, state.value);
#endif
        }
    }
#endif
#if BRICKS == BRICKS_MARCH
    if (marched) {
        brick_state_store(state, steps, ended);
    }
#else
    float depth = 0.0;
    bool has_depth = false;
    vec4 color = mode_end(state, ray, depth, has_depth);
#if MESH
    mesh_composite(ray, color, depth, has_depth);
#endif
#if BACKGROUND
    color.rgb += (1.0 - color.a) * u_background;
    color.a = 1.0;
#endif
    out_color = color;
#if AOV_ERROR && MODE == MODE_DVR
    mode_refine_end(state, ray);
    vec4 refined = mode_refined(state);
#if BACKGROUND
    refined = vec4(refined.rgb + (1.0 - refined.a) * u_background, 1.0);
#endif
    out_coarse_2h = color - refined;
    out_coarse_4h_even = vec4(mode_refine_margin(state), 0.0, 0.0, 0.0);
    out_coarse_4h_odd = vec4(0.0);
#elif AOV_ERROR && ERROR_EXTREME
    vec4 limit = extreme_color(state.limit);
#if BACKGROUND
    limit = vec4(limit.rgb + (1.0 - limit.a) * u_background, 1.0);
#endif
    out_coarse_2h = color - limit;
    out_coarse_4h_even = vec4(0.0);
    out_coarse_4h_odd = vec4(0.0);
#elif AOV_ERROR && MODE != MODE_DVR
    vec4 rules[6];  // step 2h phases 0, 1; step 4h phases 0..3 (0 where not marched)
    for (int rule = 0; rule < 6; ++rule) {
        rules[rule] = mode_end_coarse(state, rule);
#if BACKGROUND
        rules[rule] = vec4(rules[rule].rgb + (1.0 - rules[rule].a) * u_background, 1.0);
#endif
    }
    out_coarse_2h = rules[0] - rules[1];
    out_coarse_4h_even = rules[2] - rules[4];
    out_coarse_4h_odd = rules[3] - rules[5];
#endif
#if DEPTH_OUTPUT
    out_depth = has_depth ? depth : uintBitsToFloat(0x7F800000u);
#endif
#if AOV_STEPS
    out_steps = float(steps);
#endif
#if AOV_NORMAL
    out_normal = vec4(mode_normal(state), 0.0);
#endif
#endif
}
