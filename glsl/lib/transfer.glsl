#ifndef GLVOL_LIB_TRANSFER
#define GLVOL_LIB_TRANSFER
// Transfer-function lookup.  The table holds the TF at N evenly spaced data
// values; u_tf_map folds "texel -> data units -> table index" into one
// multiply-add, so integer storage costs nothing extra.  The table lives in
// a storage buffer and is interpolated here with float32 weights: cheaper
// than a filtered texture fetch, and without reduced-precision weights.
// In dvr the alpha channel is already opacity-corrected for a full step.

uniform sampler2D u_tf;
uniform vec2 u_tf_map;     // index = texel * u_tf_map.x + u_tf_map.y
uniform int u_tf_last;     // N - 1

vec4 tf_lookup(float texel_value) {
    float x = clamp(texel_value * u_tf_map.x + u_tf_map.y, 0.0, float(u_tf_last));
    int i = min(int(x), u_tf_last - 1);
    return mix(texelFetch(u_tf, ivec2(i, 0), 0), texelFetch(u_tf, ivec2(i + 1, 0), 0), x - float(i));
}

#endif
