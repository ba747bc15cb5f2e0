// Modes mip / minip: the max / min of the sampled values, mapped through the
// TF as rgb = c * a, alpha = a.  Depth: where the running extreme's opacity
// first reaches 0.5.  Twin: glvol/reference/modes/mip.py:mode_begin, mode_step, mode_end.

struct ModeState {
    float value;
    int samples;
    float depth;
    bool has_depth;
};

void mode_begin(out ModeState state) {
#if MODE == MODE_MIP
    state.value = -BIG;
#else
    state.value = BIG;
#endif
    state.samples = 0;
    state.depth = 0.0;
    state.has_depth = false;
}

bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
#if MODE == MODE_MIP
    bool better = value > state.value;
#else
    bool better = value < state.value;
#endif
    if (better) {
        state.value = value;
#if DEPTH_OUTPUT
        if (!state.has_depth && tf_lookup(value).a >= 0.5) {
            state.depth = ray.t_offset + sa + 0.5 * dt;
            state.has_depth = true;
        }
#endif
    }
    state.samples += 1;
    return false;
}

vec4 mode_end(ModeState state, Ray ray, out float depth, out bool has_depth) {
    depth = state.depth;
    has_depth = state.has_depth;
    if (state.samples == 0) {
        return vec4(0.0);
    }
    vec4 c = tf_lookup(state.value);
    return vec4(c.rgb * c.a, c.a);
}
