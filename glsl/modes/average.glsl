// Mode average: the length-weighted mean of the sampled values, mapped
// through the TF as rgb = c * a, alpha = a.  Depth: where the running mean's
// opacity first reaches 0.5.
// Twin: glvol/reference/modes/average.py:mode_begin, mode_step, mode_end.

struct ModeState {
    float weighted_sum;
    float length;
    float depth;
    bool has_depth;
};

void mode_begin(out ModeState state) {
    state.weighted_sum = 0.0;
    state.length = 0.0;
    state.depth = 0.0;
    state.has_depth = false;
}

bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
    state.weighted_sum += value * dt;
    state.length += dt;
#if DEPTH_OUTPUT
    if (!state.has_depth && tf_lookup(state.weighted_sum / state.length).a >= 0.5) {
        state.depth = ray.t_offset + sa + 0.5 * dt;
        state.has_depth = true;
    }
#endif
    return false;
}

vec4 mode_end(ModeState state, Ray ray, out float depth, out bool has_depth) {
    depth = state.depth;
    has_depth = state.has_depth;
    if (state.length <= 0.0) {
        return vec4(0.0);
    }
    vec4 c = tf_lookup(state.weighted_sum / state.length);
    return vec4(c.rgb * c.a, c.a);
}
