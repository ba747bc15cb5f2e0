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
#if AOV_ERROR && ERROR_EXTREME
    float limit;          // the exact extreme over the ray's interval (lib/error_extreme.glsl)
#elif AOV_ERROR
    vec4 coarse;          // the extremes of the four rules of lib/coarse.glsl
#endif
#if DEPTH_OUTPUT
    float depth;
    bool has_depth;
#endif
};

void mode_begin(out ModeState state) {
    state.value = MIP_NONE;
#if AOV_ERROR && ERROR_EXTREME
    state.limit = MIP_NONE;
#elif AOV_ERROR
    state.coarse = vec4(MIP_NONE);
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
// (A piece's rules cost a few vector compares anywhere on the ray: the
// pieces near the ends run in march_pieces' inner loop like every whole
// piece.)

vec4 extreme_color(float value) {
    if (value == MIP_NONE) {
        return vec4(0.0);
    }
    vec4 c = tf_lookup(value);
    return vec4(c.rgb * c.a, c.a);
}

#if !ERROR_EXTREME
void coarse_extremes(inout ModeState state, float value, bvec4 in_rule) {
#if MODE == MODE_MIP
    state.coarse = mix(state.coarse, max(state.coarse, vec4(value)), in_rule);
#else
    state.coarse = mix(state.coarse, min(state.coarse, vec4(value)), in_rule);
#endif
}

// The sample (piece n) in the rules it belongs to (the cell length does not matter).
void mode_coarse_step(inout ModeState state, float value, int n, float dt) {
    coarse_extremes(state, value, greaterThan(coarse_cells(n, dt), vec4(0.0)));
}

// Rule 0, 1: step 2h phases 0, 1; 2..5: step 4h phases 0..3; a step-4h rule
// this pixel does not march is 0.
vec4 mode_end_coarse(ModeState state, int rule) {
    int slot = coarse_slot(rule);
    return slot < 0 ? vec4(0.0) : extreme_color(state.coarse[slot]);
}
#endif
#endif
