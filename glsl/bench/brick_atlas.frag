#version 450 core
// Design (b) of docs/bricks.md, a benchmark prototype (glvol bench atlas, not
// a production path): raycast.frag's single pass (dvr, mip, minip; no
// skipping structure, bricks, shading, pre-integration, mesh or AOVs but
// steps) over a brick pool (lib/atlas.glsl).  The pieces, their sample
// points (the same expressions as raycast.frag's march_piece and
// march_whole_piece), the opacity correction and early termination are the
// single pass's; only the volume fetch differs: the brick of the sample
// point, its page, then the atlas.  A sample in an empty brick is not
// taken: the ray jumps to the piece before the one whose sample point lies
// beyond the brick (conservatively: the next piece's page says where it is).
//
// glvol/bench/atlas.py prepends ATLAS_PAGES (how the slot is found) and
// ATLAS_COUNT_PAGES (AOV steps: 1 counts page-table reads instead of samples).
// IDENTITY: every brick resident in grid order, slot = brick * slot size, no
// table; PER_SAMPLE: one page-table read per sample; PER_BRICK: a read only
// when the sample's brick changes along the ray; PER_RUN: the whole pieces
// are marched brick by brick: at each brick one page-table read and the run
// of pieces whose sample lies in it, then the single pass's loop stepping
// through the slot's coordinates (glvol's (a) does that per draw).
#define ATLAS_PAGES_IDENTITY 0
#define ATLAS_PAGES_PER_SAMPLE 1
#define ATLAS_PAGES_PER_BRICK 2
#define ATLAS_PAGES_PER_RUN 3

#include "lib/common.glsl"
#include "lib/camera.glsl"
#include "lib/volume.glsl"
#include "lib/transfer.glsl"
#include "lib/clipping.glsl"
#include "lib/atlas.glsl"
#if JITTER
#include "lib/hash.glsl"
uniform uint u_jitter_pass;
#endif

uniform float u_step;
uniform float u_inv_step;
#if TERMINATION
uniform float u_min_transmittance;
float min_transmittance;  // its copy, set first in main() (lib/transfer.glsl says why)
#endif
#if BACKGROUND
uniform vec3 u_background;
#endif

#if MODE == MODE_DVR
#include "modes/dvr.glsl"
#elif MODE == MODE_MIP || MODE == MODE_MINIP
#include "modes/mip.glsl"
#else
#error "brick atlas: modes dvr, mip and minip only (glvol/bench/atlas.py refuses the others)"
#endif
#if BRICKS != BRICKS_NONE || SKIPPING != SKIPPING_NONE || PREINTEGRATED || SHADING || TRANSFER_2D || MESH
#error "brick atlas: a feature the prototype does not have (glvol/bench/atlas.py refuses it)"
#endif
#if DEPTH_OUTPUT || AOV_NORMAL || AOV_ERROR || SHADOWS || OCCLUSION || UBER
#error "brick atlas: a feature the prototype does not have (glvol/bench/atlas.py refuses it)"
#endif
#if FILTER != FILTER_LINEAR && FILTER != FILTER_LINEAR_EXACT
#error "brick atlas: filters linear and linear-exact only"
#endif
#if ATLAS_PAGES == ATLAS_PAGES_PER_RUN && (!SPLIT_PARTIAL_PIECES || FILTER != FILTER_LINEAR)
#error "brick atlas: runs step through the slot's coordinates: split pieces and the linear filter only"
#endif

layout(location = 0) out vec4 out_color;
#if AOV_STEPS
layout(location = LOC_STEPS) out float out_steps;
#endif

// The page of the brick last read (ATLAS_PAGES_PER_BRICK) and the reads so far.
struct Pages {
    ivec3 brick;
    uvec4 page;
    int reads;
};

// The value at sample point tc; false if its brick is empty (`brick` is that brick).
bool atlas_sample(vec3 tc, inout Pages pages, out ivec3 brick, out float value) {
    vec3 u = tc * vec3(u_volume_size);
    brick = atlas_brick(u);
    value = 0.0;
#if ATLAS_PAGES == ATLAS_PAGES_IDENTITY
    value = atlas_value(u, brick, atlas_identity_slot(brick));
    return true;
#else
#if ATLAS_PAGES == ATLAS_PAGES_PER_BRICK || ATLAS_PAGES == ATLAS_PAGES_PER_RUN
    if (brick != pages.brick) {
        pages.page = atlas_page(brick);
        pages.brick = brick;
        pages.reads += 1;
    }
#else
    pages.page = atlas_page(brick);
    pages.reads += 1;
#endif
    if (pages.page.w == 0u) {
        return false;
    }
    value = atlas_value(u, brick, vec3(pages.page.xyz));
    return true;
#endif
}

// The piece to go on with after piece n found brick `brick` empty: one before the
// first whole piece whose sample point (grid + (n + 0.5) step) lies beyond the
// brick, at least n + 1, at most n_end + 1.
int atlas_skip(Ray ray, ivec3 brick, float grid, int n, int n_end, float s_end) {
    float s_exit = atlas_brick_exit(ray, brick, s_end);
    float beyond = ceil((s_exit - grid) * u_inv_step - 0.5);
    return clamp(int(beyond) - 1, n + 1, n_end + 1);
}

// raycast.frag's march_piece (partial pieces), its volume fetch through the
// atlas; advances n (past an empty brick's pieces).
bool atlas_piece(Ray ray, inout int n, int n_end, float s_begin, float s_end, float grid, bool partial,
                 inout ModeState state, inout int steps, inout Pages pages) {
    float sa = grid + float(n) * u_step;
    float sb = sa + u_step;
    float dt = u_step;
    if (partial) {
        sa = max(sa, s_begin);
        sb = min(sb, s_end);
        dt = sb - sa;
        if (dt <= PIECE_EPSILON * u_step) {
            ++n;
            return false;
        }
    }
    vec3 tc = to_texcoord(ray.origin + (0.5 * (sa + sb)) * ray.dir);
    ivec3 brick;
    float value;
    if (!atlas_sample(tc, pages, brick, value)) {
        n = atlas_skip(ray, brick, grid, n, n_end, s_end);
        return false;
    }
    steps += 1;
    ++n;
    return mode_step(state, value, tc, ray, sa, dt, partial);
}

#if SPLIT_PARTIAL_PIECES
// raycast.frag's march_whole_piece: sample point tc_first + n * tc_step.
bool atlas_whole_piece(Ray ray, inout int n, int n_end, float grid, float s_end, vec3 tc_first, vec3 tc_step,
                       inout ModeState state, inout int steps, inout Pages pages) {
    vec3 tc = tc_first + float(n) * tc_step;
    ivec3 brick;
    float value;
    if (!atlas_sample(tc, pages, brick, value)) {
        n = atlas_skip(ray, brick, grid, n, n_end, s_end);
        return false;
    }
    steps += 1;
    bool stop = mode_step(state, value, tc, ray, grid + float(n) * u_step, u_step, false);
    ++n;
    return stop;
}
#endif

#if ATLAS_PAGES == ATLAS_PAGES_PER_RUN
// Whole piece n of a run: its sample point in the slot's coordinates, a_first + n * a_step.
bool atlas_run_piece(Ray ray, int n, float grid, vec3 a_first, vec3 a_step, inout ModeState state,
                     inout int steps) {
    float value = texture(u_atlas, a_first + float(n) * a_step).r;
    steps += 1;
    return mode_step(state, value, vec3(0.0), ray, grid + float(n) * u_step, u_step, false);
}

// The whole pieces n..n_whole_end (sample points tc_first + n * tc_step), brick by brick.
bool atlas_runs(Ray ray, inout int n, int n_whole_end, float grid, float s_end, vec3 tc_first, vec3 tc_step,
                inout ModeState state, inout int steps, inout Pages pages) {
    vec3 size = vec3(u_volume_size);
    bool stop = false;
    while (n <= n_whole_end && !stop) {
        ivec3 brick = atlas_brick((tc_first + float(n) * tc_step) * size);
        if (brick != pages.brick) {
            pages.page = atlas_page(brick);
            pages.brick = brick;
            pages.reads += 1;
        }
        // the run n..n_run of pieces whose sample lies in the brick: from where
        // the ray leaves it, checked at its end by each sample's brick
        float s_exit = atlas_brick_exit(ray, brick, s_end);
        int n_run = clamp(int(ceil((s_exit - grid) * u_inv_step - 0.5)), n, n_whole_end);
        while (n_run > n && atlas_brick((tc_first + float(n_run) * tc_step) * size) != brick) {
            --n_run;
        }
        while (n_run < n_whole_end && atlas_brick((tc_first + float(n_run + 1) * tc_step) * size) == brick) {
            ++n_run;
        }
        if (pages.page.w == 0u) {
            n = n_run + 1;
            continue;
        }
        vec3 shift = vec3(pages.page.xyz) - atlas_texel_origin(brick);
        vec3 a_first = (tc_first * size + shift) * u_atlas_inv_size;
        vec3 a_step = tc_step * size * u_atlas_inv_size;
        MARCH_LOOP(n <= n_run && !stop, stop = atlas_run_piece(ray, n, grid, a_first, a_step, state, steps); ++n)
    }
    return stop;
}
#endif

// raycast.frag's march_pieces over every piece of [s_begin, s_end].
void atlas_march(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps,
                 inout Pages pages) {
    int n_first = int(floor((s_begin - grid) * u_inv_step));
    int n_last = int(ceil((s_end - grid) * u_inv_step)) - 1;
    int n = n_first;
    bool stop = false;
#if SPLIT_PARTIAL_PIECES
    while (n <= n_last && !stop) {
        if (n == n_first || n == n_last) {
            stop = atlas_piece(ray, n, n_last, s_begin, s_end, grid, true, state, steps, pages);
        } else {
            int n_whole_end = n_last - 1;
            vec3 tc_first = to_texcoord(ray.origin + (grid + 0.5 * u_step) * ray.dir);
            vec3 tc_step = ray.dir * (u_step * u_inv_extent);
#if ATLAS_PAGES == ATLAS_PAGES_PER_RUN
            stop = atlas_runs(ray, n, n_whole_end, grid, s_end, tc_first, tc_step, state, steps, pages);
#else
            MARCH_LOOP(n <= n_whole_end && !stop,
                       stop = atlas_whole_piece(ray, n, n_last, grid, s_end, tc_first, tc_step, state, steps, pages))
#endif
        }
    }
#else
    MARCH_LOOP(n <= n_last && !stop,
               stop = atlas_piece(ray, n, n_last, s_begin, s_end, grid, n == n_first || n == n_last, state, steps,
                                  pages))
#endif
}

void main() {
    transfer_begin();
#if TERMINATION
    min_transmittance = u_min_transmittance;
#endif
    Ray ray = camera_ray(gl_FragCoord.xy);
    ModeState state;
    mode_begin(state);
    int steps = 0;
    Pages pages;
    pages.brick = ivec3(-1);
    pages.page = uvec4(0u);
    pages.reads = 0;
    float s_near;
    float s_far;
    if (intersect_box(ray, s_near, s_far)) {
#if JITTER
        float jitter = pixel_jitter(gl_FragCoord.xy, u_viewport, u_jitter_pass);
#else
        const float jitter = 1.0;
#endif
        float grid = s_near - (1.0 - jitter) * u_step;
        if (clip_ray(ray, s_near, s_far)) {
            atlas_march(ray, s_near, s_far, grid, state, steps, pages);
        }
    }
    float depth = 0.0;
    bool has_depth = false;
    vec4 color = mode_end(state, ray, depth, has_depth);
#if BACKGROUND
    color.rgb += (1.0 - color.a) * u_background;
    color.a = 1.0;
#endif
    out_color = color;
#if AOV_STEPS
    out_steps = float(ATLAS_COUNT_PAGES != 0 ? pages.reads : steps);
#endif
}
