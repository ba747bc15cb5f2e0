#ifndef GLVOL_LIB_TRANSFER
#define GLVOL_LIB_TRANSFER
// Transfer-function lookup.  The table (width N, one row) holds the TF at N
// evenly spaced data values; u_tf_map folds "texel -> data units -> table
// coordinate" into one multiply-add, so integer storage costs nothing extra.
// In dvr the alpha channel is already opacity-corrected for a full step.

uniform sampler2D u_tf;
uniform vec2 u_tf_map;

vec4 tf_lookup(float texel_value) {
    return texture(u_tf, vec2(texel_value * u_tf_map.x + u_tf_map.y, 0.5));
}

#endif
