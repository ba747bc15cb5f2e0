#ifndef GLVOL_LIB_TRANSFER2D
#define GLVOL_LIB_TRANSFER2D
// Two-dimensional transfer function: RGBA over (value, |grad value|)
// (Kniss et al. 2002; glvol/transfer2d.py).  The table is an image of
// nv x ng nodes (x: value, y: gradient magnitude) of raw RGBA, read with
// imageLoad as the 1-D table is (lib/transfer.glsl) and interpolated
// bilinearly with float32 weights; beyond the ranges the edge nodes repeat.
// The interpolated opacity is then corrected for a full step,
// 1 - (1 - a)^ratio, per sample: a table of corrected opacities would
// interpolate the corrected values, which differs from correcting the
// interpolant by up to 1e-3 across a coarse table's cell (the 1-D table's
// 4096 entries make that negligible; a 2-D table has far fewer per axis).
// Twin: glvol/reference/lib/transfer2d.py:tf2d_lookup.

layout(rgba32f, binding = TF2D_IMAGE_UNIT) readonly uniform image2D u_tf2d;
// node coordinates = (texel value, |gradient| in texel units per world unit)
//                    * u_tf2d_map.xz + u_tf2d_map.yw
uniform vec4 u_tf2d_map;
uniform ivec2 u_tf2d_last;        // (nv - 1, ng - 1); row ng: tf2d_visible
uniform float u_tf2d_step_ratio;  // dt / d_ref (1 without opacity correction)

// -ln(1 - a) and 1 - exp(-tau) without cancellation for small a, tau
// (series below 1e-2: relative error < 1e-8).
float tf2d_optical_depth(float a) {
    return a < 1.0e-2 ? a * (1.0 + a * (0.5 + a * (1.0 / 3.0 + a * 0.25))) : -log(1.0 - a);
}

float tf2d_opacity(float tau) {
    return tau < 1.0e-2 ? tau * (1.0 - 0.5 * tau * (1.0 - tau * (1.0 / 3.0))) : 1.0 - exp(-tau);
}

// Node coordinate along the value axis (one expression for both functions below).
float tf2d_value_coordinate(float texel_value) {
    return clamp(texel_value * u_tf2d_map.x + u_tf2d_map.y, 0.0, float(u_tf2d_last.x));
}

// Whether some gradient gives this value an opacity > 0: row ng of the
// table holds each value node's largest opacity over the gradient nodes, so
// false means all four nodes tf2d_lookup would read are 0 (exactly); the
// march then needs no gradient for this sample.
bool tf2d_visible(float texel_value) {
    float x = tf2d_value_coordinate(texel_value);
    int i = min(int(x), u_tf2d_last.x - 1);
    int row = u_tf2d_last.y + 1;
    return mix(imageLoad(u_tf2d, ivec2(i, row)).a, imageLoad(u_tf2d, ivec2(i + 1, row)).a, x - float(i)) > 0.0;
}

// rgb not premultiplied; alpha for a full step (opacity 1 stays 1).
vec4 tf2d_lookup(float texel_value, float gradient_length) {
    vec2 x = vec2(tf2d_value_coordinate(texel_value),
                  clamp(gradient_length * u_tf2d_map.z + u_tf2d_map.w, 0.0, float(u_tf2d_last.y)));
    ivec2 i = min(ivec2(x), u_tf2d_last - 1);
    vec2 f = x - vec2(i);
    vec4 bottom = mix(imageLoad(u_tf2d, i), imageLoad(u_tf2d, i + ivec2(1, 0)), f.x);
    vec4 top = mix(imageLoad(u_tf2d, i + ivec2(0, 1)), imageLoad(u_tf2d, i + ivec2(1, 1)), f.x);
    vec4 c = mix(bottom, top, f.y);
    c.a = c.a >= 1.0 ? 1.0 : tf2d_opacity(tf2d_optical_depth(c.a) * u_tf2d_step_ratio);
    return c;
}

#endif
