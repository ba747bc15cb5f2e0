#version 450 core
// Rasterizes the volume's bounding box; one fragment per pixel whose ray may
// meet the box.  The fragment shader recomputes the exact ray and its box
// interval, so only coverage is taken from the rasterizer.

layout(location = 0) in vec3 in_corner;  // corner of the unit box [-1, 1]^3

uniform mat4 u_view_projection;
uniform vec3 u_proxy_half;               // E/2 grown by about a pixel, world units (a brick's: its own)
#if BRICKS == BRICKS_MARCH
uniform vec3 u_brick_centre;             // world centre of the brick drawn
#endif

// The proxy is a little larger than the box: a pixel whose centre ray runs
// exactly along a face or edge (which the closed box contains) must still get
// a fragment, and the rasterizer's tie rule drops pixel centres that lie
// exactly on a right or top edge.  Extra fragments find no box and stay empty.
void main() {
#if (MESH && BRICKS == BRICKS_NONE) || BRICKS == BRICKS_RESOLVE
    // A mesh (composited by the single pass or by the resolve pass of bricked
    // rendering) may cover pixels outside the box: every pixel runs, through one
    // screen-filling triangle (vertex ids 0, 1, 2; no attributes).  A brick's
    // draw marches only within its box.
    gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0);
#elif BRICKS == BRICKS_MARCH
    gl_Position = u_view_projection * vec4(u_brick_centre + in_corner * u_proxy_half, 1.0);
#else
    gl_Position = u_view_projection * vec4(in_corner * u_proxy_half, 1.0);
#endif
}
