#ifndef GLVOL_LIB_TRANSFER
#define GLVOL_LIB_TRANSFER
// Transfer-function lookup.  The table (width N, one row) holds the TF at N
// evenly spaced data values; u_tf_map folds "texel -> data units -> table
// coordinate" into one multiply-add, so integer storage costs nothing extra.
// In dvr the alpha channel is already opacity-corrected for a full step.
// The table has two rows: row 0 is r, g, b, alpha; row 1 holds in .r the
// full step's optical depth tau = -ln(1 - alpha), computed in float64,
// which keeps its precision where alpha rounds to 1.0 and 1 - alpha
// underflows (partial pieces and depth need it; a = 1 is stored as 1e30).
// Sampling at a row's centre gives that row exactly.

uniform sampler2D u_tf;
uniform vec2 u_tf_map;

vec4 tf_lookup(float texel_value) {
    return texture(u_tf, vec2(texel_value * u_tf_map.x + u_tf_map.y, 0.25));
}

float tf_step_optical_depth(float texel_value) {
    return texture(u_tf, vec2(texel_value * u_tf_map.x + u_tf_map.y, 0.75)).r;
}

#endif
