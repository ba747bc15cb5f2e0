#version 450 core
// Rasterizes the volume's bounding box; one fragment per pixel whose ray may
// meet the box.  The fragment shader recomputes the exact ray and its box
// interval, so only coverage is taken from the rasterizer.

layout(location = 0) in vec3 in_corner;  // corner of the unit box [-1, 1]^3

uniform mat4 u_view_projection;
uniform vec3 u_box_half;                 // E/2, world units

void main() {
#if MESH
    // A mesh may cover pixels outside the box: every pixel runs, through one
    // screen-filling triangle (vertex ids 0, 1, 2; no attributes).
    gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0);
#else
    gl_Position = u_view_projection * vec4(in_corner * u_box_half, 1.0);
#endif
}
