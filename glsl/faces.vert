#version 450 core
// Rasterizes axis-aligned faces (world units) for empty-space skipping: the
// proxy's occupied-set boundary, or the occupancy boxes of segment lists.
// Only coverage comes from the rasterizer: the fragment shader intersects
// its pixel's exact ray with the face's plane.  Twin: glvol/skipping.py
// (boundary_faces, box_faces).

layout(location = 0) in vec3 in_position;
layout(location = 1) in vec2 in_face;     // (axis 0/1/2, outward sign -1/+1)

uniform mat4 u_view_projection;

flat out vec3 v_face;                     // (axis, outward sign, plane coordinate)

void main() {
    v_face = vec3(in_face.x, in_face.y, in_position[int(in_face.x)]);
    gl_Position = u_view_projection * vec4(in_position, 1.0);
}
