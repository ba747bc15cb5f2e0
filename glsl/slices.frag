#version 450 core
// One fragment of one textured slice: sample the volume (hardware
// trilinear), look the value up in the same TF table as the ray caster
// (alpha pre-corrected for the slice spacing dt along the view axis), and
// correct the opacity once more for the ray's obliquity: a ray at angle
// theta to the view axis crosses the slices dt / cos(theta) apart.
// Output is premultiplied; blending ONE, ONE_MINUS_SRC_ALPHA composites
// the slices back to front ("over").
uniform sampler3D u_volume;
uniform sampler2D u_tf;
uniform vec2 u_tf_map;
uniform vec3 u_inv_extent;
uniform vec3 u_eye;
uniform vec3 u_forward;
uniform int u_orthographic;
in vec3 v_world;
out vec4 f_color;

void main() {
    vec3 tc = v_world * u_inv_extent + 0.5;
    float value = texture(u_volume, tc).r;
    vec4 c = texture(u_tf, vec2(value * u_tf_map.x + u_tf_map.y, 0.5));
    float cos_theta = u_orthographic == 1 ? 1.0 : dot(normalize(v_world - u_eye), u_forward);
    float alpha = c.a >= 1.0 ? 1.0 : 1.0 - pow(1.0 - c.a, 1.0 / max(cos_theta, 1e-3));
    f_color = vec4(c.rgb * alpha, alpha);
}
