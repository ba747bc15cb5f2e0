#version 450 core
// Opaque meshes, rasterized before the ray caster with the same camera.

layout(location = 0) in vec3 in_position;  // file units

uniform mat4 u_model;            // the [[mesh]] transform: file -> world units
uniform mat4 u_view_projection;

out vec3 v_world;

void main() {
    v_world = (u_model * vec4(in_position, 1.0)).xyz;
    gl_Position = u_view_projection * vec4(v_world, 1.0);
}
