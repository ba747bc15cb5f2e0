#ifndef GLVOL_LIB_BRICKS
#define GLVOL_LIB_BRICKS
// Bricked rendering (glvol/gpu/bricks.py, docs/bricks.md): the volume is cut
// into bricks of u_brick_size voxels, each a texture of its own with an
// apron; one draw per brick, in visibility order.  The sample grid is the
// ray's (anchored at its entry into the whole box, as in the single pass);
// a brick's draw marches only the pieces whose sample point lies in the
// brick, so every piece is sampled exactly once, by one brick, in ray
// order.  Between draws a ray's mode state lives in three rgba32f images
// (one texel per pixel: a fragment reads and writes only its own).

// state0 = (depth or -1 if none, mip/minip's extreme, samples, 1 once a
// brick has stored); dvr adds state1 = (colour, transmittance) and, with
// COMPENSATION, state2 = their Kahan carries; average state1 = (weighted
// sum, length) (glvol/gpu/bricks.py:state_images).
layout(binding = BRICK_STATE_IMAGE_UNIT, rgba32f) uniform image2D u_brick_state0;
#if MODE == MODE_DVR || MODE == MODE_AVERAGE
layout(binding = BRICK_STATE_IMAGE_UNIT + 1, rgba32f) uniform image2D u_brick_state1;
#endif
#if MODE == MODE_DVR
#if COMPENSATION
layout(binding = BRICK_STATE_IMAGE_UNIT + 2, rgba32f) uniform image2D u_brick_state2;
#endif
#endif

#if BRICKS == BRICKS_MARCH
uniform ivec3 u_brick_index;        // this brick, (bx, by, bz)
uniform ivec3 u_brick_count;        // bricks per axis
uniform float u_brick_size;         // voxels per brick axis (the core)
uniform vec3 u_brick_texel_origin;  // voxel coordinate of the brick texture's first texel (core origin - apron)
uniform vec3 u_brick_inv_texture;   // 1 / texture size; a power of two, so the mapping is exact
uniform vec3 u_brick_lo;            // world box of the brick, grown by a fraction of a voxel
uniform vec3 u_brick_hi;

// The brick whose core holds the sample point tc (volume texture
// coordinates), by the same float operations for every brick: each point
// belongs to exactly one.
bool in_brick(vec3 tc) {
    ivec3 b = clamp(ivec3(floor(tc * vec3(u_volume_size) / u_brick_size)), ivec3(0), u_brick_count - 1);
    return b == u_brick_index;
}

// Volume texture coordinates -> the brick texture's.  tc * size is the
// voxel coordinate the single texture's sampler computes; subtracting an
// integer and dividing by a power of two are exact, so the filter's texel
// indices and weights are those of the single texture.
vec3 brick_texcoord(vec3 tc) {
    return (tc * vec3(u_volume_size) - u_brick_texel_origin) * u_brick_inv_texture;
}

// Slab test of the ray against the brick's (grown) box, without the cut at
// the ray's start (the whole box's interval does that).
bool intersect_brick(Ray ray, out float s_near, out float s_far) {
    s_near = -BIG;
    s_far = BIG;
    for (int axis = 0; axis < 3; ++axis) {
        float o = ray.origin[axis];
        float d = ray.dir[axis];
        if (d != 0.0) {
            float a = (u_brick_lo[axis] - o) / d;
            float b = (u_brick_hi[axis] - o) / d;
            s_near = max(s_near, min(a, b));
            s_far = min(s_far, max(a, b));
        } else if (o < u_brick_lo[axis] || o > u_brick_hi[axis]) {
            return false;
        }
    }
    return s_far >= s_near;
}
#endif

// The ray's state after the bricks drawn so far; mode_begin's if none has run.
void brick_state_load(out ModeState state, out int steps) {
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    vec4 meta = imageLoad(u_brick_state0, pixel);
    mode_begin(state);
    steps = 0;
    if (meta.w == 0.0) {
        return;
    }
    steps = int(meta.z);
#if MODE == MODE_DVR
    vec4 s1 = imageLoad(u_brick_state1, pixel);
    state.color = s1.rgb;
    state.transmittance = s1.a;
#if COMPENSATION
    vec4 s2 = imageLoad(u_brick_state2, pixel);
    state.color_carry = s2.rgb;
    state.transmittance_carry = s2.a;
#endif
    state.depth = max(meta.x, 0.0);
    state.has_depth = meta.x >= 0.0;
#elif MODE == MODE_MIP || MODE == MODE_MINIP
    state.value = meta.y;
#if DEPTH_OUTPUT
    state.depth = max(meta.x, 0.0);
    state.has_depth = meta.x >= 0.0;
#endif
#elif MODE == MODE_AVERAGE
    vec4 s1 = imageLoad(u_brick_state1, pixel);
    state.weighted_sum = s1.x;
    state.length = s1.y;
    state.depth = max(meta.x, 0.0);
    state.has_depth = meta.x >= 0.0;
#else
#error "bricked rendering: mode not implemented (glvol/support.py refuses it)"
#endif
}

void brick_state_store(ModeState state, int steps) {
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    float depth = -1.0;
    float value = 0.0;
#if MODE == MODE_DVR
    imageStore(u_brick_state1, pixel, vec4(state.color, state.transmittance));
#if COMPENSATION
    imageStore(u_brick_state2, pixel, vec4(state.color_carry, state.transmittance_carry));
#endif
    depth = state.has_depth ? state.depth : -1.0;
#elif MODE == MODE_AVERAGE
    imageStore(u_brick_state1, pixel, vec4(state.weighted_sum, state.length, 0.0, 0.0));
    depth = state.has_depth ? state.depth : -1.0;
#else
    value = state.value;
#if DEPTH_OUTPUT
    depth = state.has_depth ? state.depth : -1.0;
#endif
#endif
    imageStore(u_brick_state0, pixel, vec4(depth, value, float(steps), 1.0));
}

// True if the single pass would have stopped this ray already (early termination).
bool brick_ray_done(ModeState state) {
#if MODE == MODE_DVR && TERMINATION
    return state.transmittance <= u_min_transmittance;
#else
    return false;
#endif
}

#endif
