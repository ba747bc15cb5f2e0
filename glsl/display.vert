#version 450 core
// Full-window triangle for the viewer's display pass (no vertex buffer):
// vertices (-1,-1), (3,-1), (-1,3); v_uv is (0,0) at the bottom-left corner.
out vec2 v_uv;

void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    v_uv = p;
    gl_Position = vec4(2.0 * p - 1.0, 0.0, 1.0);
}
