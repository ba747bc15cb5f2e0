#ifndef GLVOL_LIB_BRICKS
#define GLVOL_LIB_BRICKS
// Bricked rendering (glvol/gpu/bricks.py, docs/bricks.md): the volume is cut
// into bricks of u_brick_size voxels, each a texture of its own with an
// apron; one draw per brick, in visibility order.  The sample grid is the
// ray's (anchored at its entry into the whole box, as in the single pass);
// a brick's draw marches only the pieces whose sample point lies in the
// brick, so every piece is sampled exactly once, by one brick, in ray
// order.  Between draws a ray's mode state lives in up to four rgba32f images
// (one texel per pixel: a fragment reads and writes only its own).

// The state images (glvol/gpu/bricks.py:state_images says which a program
// uses; all start at 0):
//   state0 = (flag: 0 nothing yet, 1 stored, 2 the ray has ended; samples;
//             depth or -1; w) with w = mip/minip's extreme, average's
//             weighted sum, iso's previous sample value, else 0;
//   state1 = dvr, iso: (colour, transmittance); average: (length, 0, 0, 0);
//   state2 = dvr (COMPENSATION or log): the Kahan carries of colour and
//            transmittance; iso: (normal at the first hit, s of the previous sample);
//   state3 = dvr (log or PREINTEGRATED): (tau, its carry, front value, s_front).
layout(binding = BRICK_STATE_IMAGE_UNIT, rgba32f) uniform image2D u_brick_state0;
#if MODE == MODE_DVR || MODE == MODE_AVERAGE || MODE == MODE_ISO
layout(binding = BRICK_STATE_IMAGE_UNIT + 1, rgba32f) uniform image2D u_brick_state1;
#endif
#if (MODE == MODE_DVR && (COMPENSATION || ACCUMULATION == ACCUMULATION_LOG)) || MODE == MODE_ISO
layout(binding = BRICK_STATE_IMAGE_UNIT + 2, rgba32f) uniform image2D u_brick_state2;
#endif
#if MODE == MODE_DVR && (ACCUMULATION == ACCUMULATION_LOG || PREINTEGRATED)
layout(binding = BRICK_STATE_IMAGE_UNIT + 3, rgba32f) uniform image2D u_brick_state3;
#endif

#if BRICKS == BRICKS_MARCH
uniform ivec3 u_brick_index;        // this brick, (bx, by, bz)
uniform ivec3 u_brick_count;        // bricks per axis
uniform float u_brick_size;         // voxels per brick axis (the core)
#if MODE == MODE_ISO
uniform int u_brick_region;         // 1: a sort-last region's render (raycast.frag: region_previous_sample)
#endif
uniform vec3 u_brick_lo;            // world box of the brick, grown by a fraction of a voxel
uniform vec3 u_brick_hi;

// The brick whose core holds the sample point tc (volume texture
// coordinates), by the same float operations for every brick: each point
// belongs to exactly one.
bool in_brick(vec3 tc) {
    ivec3 b = clamp(ivec3(floor(tc * vec3(u_volume_size) / u_brick_size)), ivec3(0), u_brick_count - 1);
    return b == u_brick_index;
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

// The ray's state after the bricks drawn so far (mode_begin's if none has
// stored); `ended`: the single pass would have stopped this ray already.
void brick_state_load(out ModeState state, out int steps, out bool ended) {
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    vec4 meta = imageLoad(u_brick_state0, pixel);
    mode_begin(state);
    steps = 0;
    ended = meta.x == 2.0;
    if (meta.x == 0.0) {
        return;
    }
    steps = int(meta.y);
#if (MODE != MODE_MIP && MODE != MODE_MINIP) || DEPTH_OUTPUT
    state.depth = max(meta.z, 0.0);
    state.has_depth = meta.z >= 0.0;
#endif
#if MODE == MODE_DVR || MODE == MODE_ISO
    vec4 s1 = imageLoad(u_brick_state1, pixel);
    state.color = s1.rgb;
    state.transmittance = s1.a;
#endif
#if MODE == MODE_DVR
#if (MODE == MODE_DVR && (COMPENSATION || ACCUMULATION == ACCUMULATION_LOG)) || MODE == MODE_ISO
    vec4 s2 = imageLoad(u_brick_state2, pixel);
    state.color_carry = s2.rgb;
    state.transmittance_carry = s2.a;
#endif
#if MODE == MODE_DVR && (ACCUMULATION == ACCUMULATION_LOG || PREINTEGRATED)
    vec4 s3 = imageLoad(u_brick_state3, pixel);
#if ACCUMULATION == ACCUMULATION_LOG
    state.tau = s3.x;
    state.tau_carry = s3.y;
#endif
#if PREINTEGRATED
    state.front = s3.z;
    state.s_front = s3.w;
    state.has_front = steps > 0;  // every step leaves a front
#endif
#endif
#elif MODE == MODE_ISO
    vec4 s2 = imageLoad(u_brick_state2, pixel);
    state.normal = s2.xyz;
    state.s_prev = s2.w;
    state.v_prev = meta.w;
    state.has_prev = steps > 0;  // every step leaves a previous sample
#elif MODE == MODE_MIP || MODE == MODE_MINIP
    state.value = meta.w;
#elif MODE == MODE_AVERAGE
    state.weighted_sum = meta.w;
    state.length = imageLoad(u_brick_state1, pixel).x;
#else
#error "bricked rendering: mode not implemented (glvol/support.py refuses it)"
#endif
}

void brick_state_store(ModeState state, int steps, bool ended) {
    ivec2 pixel = ivec2(gl_FragCoord.xy);
    float w = 0.0;
#if MODE == MODE_DVR || MODE == MODE_ISO
    imageStore(u_brick_state1, pixel, vec4(state.color, state.transmittance));
#endif
#if MODE == MODE_DVR
#if (MODE == MODE_DVR && (COMPENSATION || ACCUMULATION == ACCUMULATION_LOG)) || MODE == MODE_ISO
    imageStore(u_brick_state2, pixel, vec4(state.color_carry, state.transmittance_carry));
#endif
#if MODE == MODE_DVR && (ACCUMULATION == ACCUMULATION_LOG || PREINTEGRATED)
    vec4 s3 = vec4(0.0);
#if ACCUMULATION == ACCUMULATION_LOG
    s3.xy = vec2(state.tau, state.tau_carry);
#endif
#if PREINTEGRATED
    s3.zw = vec2(state.front, state.s_front);
#endif
    imageStore(u_brick_state3, pixel, s3);
#endif
#elif MODE == MODE_ISO
    imageStore(u_brick_state2, pixel, vec4(state.normal, state.s_prev));
    w = state.v_prev;
#elif MODE == MODE_MIP || MODE == MODE_MINIP
    w = state.value;
#elif MODE == MODE_AVERAGE
    w = state.weighted_sum;
    imageStore(u_brick_state1, pixel, vec4(state.length, 0.0, 0.0, 0.0));
#endif
    float depth = -1.0;
#if (MODE != MODE_MIP && MODE != MODE_MINIP) || DEPTH_OUTPUT
    depth = state.has_depth ? state.depth : -1.0;
#endif
    imageStore(u_brick_state0, pixel, vec4(ended ? 2.0 : 1.0, float(steps), depth, w));
}

#endif
