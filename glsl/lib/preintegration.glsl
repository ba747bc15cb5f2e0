#ifndef GLVOL_LIB_PREINTEGRATION
#define GLVOL_LIB_PREINTEGRATION
// Pre-integrated transfer function (Engel, Kraus & Ertl 2001).  u_preint
// (N x N, RGBA32F) holds, for a piece of one full step whose value runs
// linearly from `front` (x) to `back` (y), the exact premultiplied colour
// integral and the opacity (or, with ACCUMULATION_LOG, the optical depth).
// Built by glvol/preintegration.py.  Interpolated here from 4 imageLoad
// with float32 weights (hardware bilinear weights can be 8-bit; imageLoad,
// not texelFetch: see lib/transfer.glsl); u_preint_map maps texel values to
// table indices (image unit PREINT_IMAGE_UNIT).
// Twin: glvol/preintegration.py:lookup.

layout(rgba32f, binding = PREINT_IMAGE_UNIT) readonly uniform image2D u_preint;
uniform vec2 u_preint_map;   // index = texel * u_preint_map.x + u_preint_map.y
uniform int u_preint_last;   // N - 1

vec4 preint_lookup(float front, float back) {
    vec2 x = clamp(vec2(front, back) * u_preint_map.x + u_preint_map.y, 0.0, float(u_preint_last));
    ivec2 i = min(ivec2(x), ivec2(u_preint_last - 1));
    vec2 f = x - vec2(i);
    vec4 c00 = imageLoad(u_preint, i);
    vec4 c10 = imageLoad(u_preint, i + ivec2(1, 0));
    vec4 c01 = imageLoad(u_preint, i + ivec2(0, 1));
    vec4 c11 = imageLoad(u_preint, i + ivec2(1, 1));
    return mix(mix(c00, c10, f.x), mix(c01, c11, f.x), f.y);
}

#endif
