// Modes mip / minip: the max / min of the sampled values, mapped through the
// TF as rgb = c * a, alpha = a, once after the loop (SPEC: the TF of the
// extreme).  Depth: where the running extreme's opacity first reaches 0.5.
// Twin: glvol/reference/modes/mip.py:mode_begin, mode_step, mode_end.
//
// The per-sample work is one max (min); the running extreme starts at -inf
// (+inf), which no volume value is (volumes are finite), so "no sample"
// needs no counter.  Only DEPTH_OUTPUT reads the TF inside the loop.

const float MIP_NONE = uintBitsToFloat(MODE == MODE_MIP ? 0xFF800000u : 0x7F800000u);  // -inf / +inf

struct ModeState {
    float value;
#if AOV_ERROR
    float coarse[6];      // the extremes of the rules of lib/coarse.glsl (2h: 0, 1; 4h: 2..5)
#endif
#if DEPTH_OUTPUT
    float depth;
    bool has_depth;
#endif
};

void mode_begin(out ModeState state) {
    state.value = MIP_NONE;
#if AOV_ERROR
    for (int rule = 0; rule < 6; ++rule) {
        state.coarse[rule] = MIP_NONE;
    }
#endif
#if DEPTH_OUTPUT
    state.depth = 0.0;
    state.has_depth = false;
#endif
}

bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
#if DEPTH_OUTPUT
#if MODE == MODE_MIP
    bool better = value > state.value;
#else
    bool better = value < state.value;
#endif
    if (better && !state.has_depth && tf_lookup(value).a >= 0.5) {
        state.depth = ray.t_offset + sa + 0.5 * dt;
        state.has_depth = true;
    }
#endif
#if MODE == MODE_MIP
    state.value = max(state.value, value);
#else
    state.value = min(state.value, value);
#endif
    return false;
}

vec4 mode_end(ModeState state, Ray ray, out float depth, out bool has_depth) {
#if DEPTH_OUTPUT
    depth = state.depth;
    has_depth = state.has_depth;
#else
    depth = 0.0;
    has_depth = false;
#endif
    if (state.value == MIP_NONE) {
        return vec4(0.0);
    }
    vec4 c = tf_lookup(state.value);
    return vec4(c.rgb * c.a, c.a);
}

#if AOV_ERROR
vec4 extreme_color(float value) {
    if (value == MIP_NONE) {
        return vec4(0.0);
    }
    vec4 c = tf_lookup(value);
    return vec4(c.rgb * c.a, c.a);
}

void coarse_extreme(inout float extreme, float value) {
#if MODE == MODE_MIP
    extreme = max(extreme, value);
#else
    extreme = min(extreme, value);
#endif
}

// The sample in the rules it belongs to (cells > 0; the cell length does not matter).
void mode_coarse_step(inout ModeState state, float value, vec2 cells2, vec4 cells4) {
    for (int r = 0; r < 2; ++r) {
        if (cells2[r] > 0.0) {
            coarse_extreme(state.coarse[r], value);
        }
    }
    for (int r = 0; r < 4; ++r) {
        if (cells4[r] > 0.0) {
            coarse_extreme(state.coarse[2 + r], value);
        }
    }
}

vec4 mode_end_coarse(ModeState state, int rule) {
    return extreme_color(state.coarse[rule]);
}
#endif
