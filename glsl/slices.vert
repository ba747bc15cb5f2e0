#version 450 core
// Object-order volume rendering (glvol/slicer.py): view-aligned slice
// polygons in world units, rasterized with the ray caster's camera matrix.
uniform mat4 u_view_projection;
in vec3 in_position;
out vec3 v_world;

void main() {
    v_world = in_position;
    gl_Position = u_view_projection * vec4(in_position, 1.0);
}
