#version 450 core
// One fragment of one textured slice (glvol/slicer.py): the ray caster's
// own volume reconstruction and TF lookup (lib/volume.glsl,
// lib/transfer.glsl; the TF alpha is pre-corrected for the slice spacing dt
// along the view axis), with the opacity corrected once more for the ray's
// obliquity: a ray at angle theta to the view axis crosses the slices
// dt / cos(theta) apart.  Output is premultiplied; blending ONE,
// ONE_MINUS_SRC_ALPHA composites the slices back to front ("over").
#include "lib/volume.glsl"
#include "lib/transfer.glsl"

uniform vec3 u_eye;
uniform vec3 u_forward;
uniform int u_orthographic;
in vec3 v_world;
out vec4 f_color;

void main() {
    transfer_begin();
    vec4 c = tf_lookup(sample_volume(to_texcoord(v_world)));
    float cos_theta = u_orthographic == 1 ? 1.0 : dot(normalize(v_world - u_eye), u_forward);
    float alpha = c.a >= 1.0 ? 1.0 : 1.0 - pow(1.0 - c.a, 1.0 / max(cos_theta, 1e-3));
    f_color = vec4(c.rgb * alpha, alpha);
}
