// Benchmark modes: march and sample exactly like the others, but no
// compositing.  MODE_CEILING: no transfer function either, the fetch-bound
// ceiling of the ray loop.  MODE_CEILING_TF: plus the TF table read of
// every sample (all four channels), so that bench render can split dvr's
// time into sampling, classification and compositing.

struct ModeState {
    float sum;
};

void mode_begin(out ModeState state) {
    state.sum = 0.0;
}

bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
#if MODE == MODE_CEILING_TF
    state.sum += dot(tf_lookup(value), vec4(1.0));
#else
    state.sum += value;
#endif
    return false;
}

vec4 mode_end(ModeState state, Ray ray, out float depth, out bool has_depth) {
    depth = 0.0;
    has_depth = false;
    return vec4(state.sum * 1.0e-9, 0.0, 0.0, 0.0);
}
