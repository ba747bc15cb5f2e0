#ifndef GLVOL_LIB_TRANSFER
#define GLVOL_LIB_TRANSFER
// Transfer-function lookup.  The table holds the TF at N evenly spaced data
// values; u_tf_map folds "texel -> data units -> table index" into one
// multiply-add, so integer storage costs nothing extra.  Two loads and a
// float32 lerp: no reduced-precision filter weights (GPUs filter with
// 8-bit fractions).  The table is read as an image (imageLoad), not through
// a sampler: on llvmpipe a texelFetch pays for the sampler's level and
// bounds logic and costs ~2x as much (scripts/tf_read_cost.py).
// In dvr the alpha channel is already opacity-corrected for a full step.
// The table has two rows: row 0 is r, g, b, alpha; row 1 holds in .r the
// full step's optical depth tau = -ln(1 - alpha), computed in float64,
// which keeps its precision where alpha rounds to 1.0 and 1 - alpha
// underflows (partial pieces and depth need it; a = 1 is stored as 1e30).

layout(rgba32f, binding = TF_IMAGE_UNIT) readonly uniform image2D u_tf;
uniform vec2 u_tf_map;     // index = texel * u_tf_map.x + u_tf_map.y
uniform int u_tf_last;     // N - 1

// Copies of the two uniforms, set by transfer_begin() before any loop: every
// main() of a program with this file calls it first.  llvmpipe reads a uniform
// by a per-lane gather, and in a loop around the texture sampler re-reads it
// every iteration (lib/volume.glsl: volume_begin; docs/bricks.md).
vec2 tf_map;
float tf_last;
int tf_last_entry;  // N - 2: the last entry a lerp starts from

void transfer_begin() {
    tf_map = u_tf_map;
    tf_last = float(u_tf_last);
    tf_last_entry = u_tf_last - 1;
}

vec4 tf_lookup(float texel_value) {
    float x = clamp(texel_value * tf_map.x + tf_map.y, 0.0, tf_last);
    int i = min(int(x), tf_last_entry);
    return mix(imageLoad(u_tf, ivec2(i, 0)), imageLoad(u_tf, ivec2(i + 1, 0)), x - float(i));
}

float tf_step_optical_depth(float texel_value) {
    float x = clamp(texel_value * tf_map.x + tf_map.y, 0.0, tf_last);
    int i = min(int(x), tf_last_entry);
    return mix(imageLoad(u_tf, ivec2(i, 1)).r, imageLoad(u_tf, ivec2(i + 1, 1)).r, x - float(i));
}

#endif
