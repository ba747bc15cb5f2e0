#version 450 core
// Teaching figure "ray-setup" (glvol/teach/ray_setup.py): the volume's box,
// exactly (not grown like raycast.vert's proxy), with each fragment's world
// point interpolated so that a face shows its texture coordinates.

layout(location = 0) in vec3 in_corner;  // corner of the unit box [-1, 1]^3

uniform mat4 u_view_projection;
uniform vec3 u_box_half;                 // E/2, world units (lib/camera.glsl's)

out vec3 v_world;

void main() {
    v_world = in_corner * u_box_half;
    gl_Position = u_view_projection * vec4(v_world, 1.0);
}
