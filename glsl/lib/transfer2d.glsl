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
uniform ivec2 u_tf2d_last;        // (nv - 1, ng - 1)
uniform float u_tf2d_step_ratio;  // dt / d_ref (1 without opacity correction)

// -ln(1 - a) and 1 - exp(-tau) without cancellation for small a, tau
// (series below 1e-2: relative error < 1e-8).
float tf2d_optical_depth(float a) {
    return a < 1.0e-2 ? a * (1.0 + a * (0.5 + a * (1.0 / 3.0 + a * 0.25))) : -log(1.0 - a);
}

float tf2d_opacity(float tau) {
    return tau < 1.0e-2 ? tau * (1.0 - 0.5 * tau * (1.0 - tau * (1.0 / 3.0))) : 1.0 - exp(-tau);
}

// rgb not premultiplied; alpha for a full step (opacity 1 stays 1).
vec4 tf2d_lookup(float texel_value, float gradient_length) {
    vec2 last = vec2(u_tf2d_last);
    vec2 x = clamp(vec2(texel_value, gradient_length) * u_tf2d_map.xz + u_tf2d_map.yw, vec2(0.0), last);
    ivec2 i = min(ivec2(x), u_tf2d_last - 1);
    vec2 f = x - vec2(i);
    vec4 bottom = mix(imageLoad(u_tf2d, i), imageLoad(u_tf2d, i + ivec2(1, 0)), f.x);
    vec4 top = mix(imageLoad(u_tf2d, i + ivec2(0, 1)), imageLoad(u_tf2d, i + ivec2(1, 1)), f.x);
    vec4 c = mix(bottom, top, f.y);
    c.a = c.a >= 1.0 ? 1.0 : tf2d_opacity(tf2d_optical_depth(c.a) * u_tf2d_step_ratio);
    return c;
}

#endif
