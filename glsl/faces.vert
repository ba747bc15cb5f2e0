#version 450 core
// Rasterizes axis-aligned faces (world units) for empty-space skipping: the
// proxy's occupied-set boundary, or the occupancy boxes of segment lists.
// Only coverage comes from the rasterizer: the fragment shader intersects
// its pixel's exact ray with the face's plane.
// Twin: glvol/skipping.py:boundary_faces, box_faces.

layout(location = 0) in vec3 in_position;
layout(location = 1) in vec2 in_face;     // (axis 0/1/2, outward sign -1/+1)
layout(location = 2) in vec2 in_corner_side;  // corner side (-1/+1) along the in-plane axes

uniform mat4 u_view_projection;
uniform float u_face_margin;              // world units (glvol.gpu.uniforms.camera_uniforms: a 16th of a pixel's footprint)

flat out vec3 v_face;                     // (axis, outward sign, plane coordinate)

// Each face is grown outward by the margin, in its plane and along its
// normal, like the ray caster's box proxy (raycast.vert): a ray that runs
// exactly along a face must still get a fragment whatever the rasterizer's
// tie rule.  The intervals only grow, and what they add is empty space or
// outside the box, so the image is unchanged.
void main() {
    int axis = int(in_face.x);
    int ua = axis == 0 ? 1 : 0;
    int va = axis == 2 ? 1 : 2;
    vec3 p = in_position;
    p[axis] += in_face.y * u_face_margin;
    p[ua] += in_corner_side.x * u_face_margin;
    p[va] += in_corner_side.y * u_face_margin;
    v_face = vec3(in_face.x, in_face.y, p[axis]);
    gl_Position = u_view_projection * vec4(p, 1.0);
}
