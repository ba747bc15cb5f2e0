#ifndef GLVOL_LIB_HIERARCHY
#define GLVOL_LIB_HIERARCHY
// Hierarchy traversal: the pyramid of bricks (glvol/skipping.py, pyramid)
// walked along the ray.  At the current position, descend to the first node
// that is empty (leap to its exit) or full (march to its exit; a brick is
// always empty or full).  The descent starts one level above the node just
// left, not at the root: the walk climbs one level per step while it keeps
// leaping and stays low next to occupied bricks.  Each step crosses at least
// one node, so the loop ends; u_skip_budget only guards against float
// trouble (it then marches the rest of the ray: still exact).

#if VALUE_SKIPPING
// mip / minip without depth output: the seeded march along the whole ray
// (lib/skipping.glsl: value_march); its brick walk is the hierarchy's level 0.
bool march_skipping(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
    value_floor_begin(state, s_begin, s_end, grid);
    return value_march(ray, s_begin, s_end, s_begin, s_end, grid, state, steps);
}
#else
// All levels side by side along x: r = any, g = all occupied.  Read as an
// image (HIERARCHY_IMAGE_UNIT): cheaper than texelFetch on
// llvmpipe (lib/transfer.glsl), ~7 % on bench ess.
layout(rg8, binding = HIERARCHY_IMAGE_UNIT) readonly uniform image3D u_occupancy;
uniform int u_levels;              // level 0 = bricks, u_levels-1 = root
uniform int u_level_offset[MAX_PYRAMID_LEVELS];    // x offset of each level in u_occupancy
uniform ivec3 u_grid_size;         // level-0 size (a power of two per axis)
uniform vec3 u_brick_scale;        // texture coordinate -> brick coordinate (n / B)
uniform float u_skip_epsilon;      // world units: nudge into the next node
uniform int u_skip_budget;

#if MODE == MODE_MIP || MODE == MODE_MINIP
// Skipping by value: a node is also skipped when no sample in it can replace
// the ray's running extreme (glvol/skipping.py, value_pyramid): the largest
// signed bound of its bricks (mip: max, minip: -min) is <= VALUE_SIGN *
// state.value.  A full node is marched whole unless one of its bricks could
// be skipped (its smallest bound is <= the running extreme).  The pending
// run is marched first when that could make a brick of the node skippable
// (the smallest bound is below what the run may reach): the running extreme
// is then current.
layout(rg32f, binding = HIERARCHY_BOUND_IMAGE_UNIT) readonly uniform image3D u_node_bound;
#if MODE == MODE_MIP
const float VALUE_SIGN = 1.0;
#else
const float VALUE_SIGN = -1.0;
#endif
#endif

bool march_skipping(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
    vec3 q0 = to_texcoord(ray.origin) * u_brick_scale;   // brick coordinates at s = 0
    vec3 qd = ray.dir * u_inv_extent * u_brick_scale;    // per unit s
    vec3 inv_qd = vec3(qd.x != 0.0 ? 1.0 / qd.x : BIG, qd.y != 0.0 ? 1.0 / qd.y : BIG,
                       qd.z != 0.0 ? 1.0 / qd.z : BIG);
    vec3 upper = step(0.0, qd);                          // which face of a node the ray leaves by
    // the uniforms the walk's loops read, once (lib/volume.glsl: volume_begin says why)
    float epsilon = u_skip_epsilon;
    ivec3 grid_size = u_grid_size;
    int top_level = u_levels - 1;
    Run run;
    run_begin(run);
    float s = s_begin;
    int budget = u_skip_budget;
    int start = top_level;
    float run_bound = -BIG;  // the largest signed bound of the nodes added since the last flush
    while (s < s_end) {
        if (--budget < 0) {
            if (run_add(run, s, s_end, ray, s_begin, s_end, grid, state, steps)) {
                return true;
            }
            break;
        }
        vec3 q = q0 + (s + epsilon) * qd;
        int level = start;
        bool occupied;
        ivec3 cell;
        float bound = BIG;
        while (true) {
            float w = exp2(float(level));
            ivec3 dims = max(grid_size >> level, ivec3(1));
            cell = clamp(ivec3(floor(q / w)), ivec3(0), dims - 1);
            ivec3 texel = cell + ivec3(u_level_offset[level], 0, 0);
            vec2 node = imageLoad(u_occupancy, texel).rg;
            if (node.r == 0.0) {
                occupied = false;
                break;
            }
#if MODE == MODE_MIP || MODE == MODE_MINIP
            vec2 bounds = imageLoad(u_node_bound, texel).rg;  // largest, smallest brick bound
            bound = bounds.x;
            float running = VALUE_SIGN * state.value;
            if (bounds.y > running && run.open && bounds.y <= run_bound) {
                if (run_flush(run, ray, s_begin, s_end, grid, state, steps)) {
                    return true;
                }
                run_bound = -BIG;
                running = VALUE_SIGN * state.value;
            }
            if (bound <= running) {
                occupied = false;
                break;
            }
            // before the first sample (running = -BIG) descend: the first brick sets the extreme
            if (level == 0 || (node.g > 0.0 && bounds.y > running && running > -0.5 * BIG)) {
                occupied = true;
                break;
            }
#else
            if (node.g > 0.0 || level == 0) {
                occupied = true;
                break;
            }
#endif
            --level;
        }
        start = min(level + 1, top_level);
        float w = exp2(float(level));
        vec3 t = ((vec3(cell) + upper) * w - q0) * inv_qd;
        float s_exit = max(min(min(t.x, t.y), t.z), s + epsilon);
        if (occupied) {
            run_bound = max(run_bound, bound);
            if (run_add(run, s, s_exit, ray, s_begin, s_end, grid, state, steps)) {
                return true;
            }
        }
        s = s_exit;
    }
    return run_end(run, ray, s_begin, s_end, grid, state, steps);
}
#endif

#endif
