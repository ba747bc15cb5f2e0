#ifndef GLVOL_LIB_PREINTEGRATION
#define GLVOL_LIB_PREINTEGRATION
// Pre-integrated transfer function (Engel, Kraus & Ertl 2001).  u_preint
// (N x N, RGBA32F, bilinear, clamp to edge) holds, for a piece of one full
// step whose value runs linearly from `front` (x) to `back` (y), the exact
// premultiplied colour integral and the opacity (or, with ACCUMULATION_LOG,
// the optical depth).  Built by glvol/preintegration.py; u_preint_map maps
// texel values to table coordinates like u_tf_map.  Twin: preintegration.lookup.

uniform sampler2D u_preint;
uniform vec2 u_preint_map;

vec4 preint_lookup(float front, float back) {
    return texture(u_preint, vec2(front, back) * u_preint_map.x + u_preint_map.y);
}

#endif
