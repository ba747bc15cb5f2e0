// Benchmark mode: march and sample exactly like the others, but no transfer
// function and no compositing: the fetch-bound ceiling of the ray loop.

struct ModeState {
    float sum;
};

void mode_begin(out ModeState state) {
    state.sum = 0.0;
}

bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
    state.sum += value;
    return false;
}

vec4 mode_end(ModeState state, Ray ray, out float depth, out bool has_depth) {
    depth = 0.0;
    has_depth = false;
    return vec4(state.sum * 1.0e-9, 0.0, 0.0, 0.0);
}
