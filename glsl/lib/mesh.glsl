#ifndef GLVOL_LIB_MESH
#define GLVOL_LIB_MESH
// Opaque meshes, rasterized first with the same camera (mesh.vert/mesh.frag)
// into a colour texture and a texture of s, the ray parameter of the hit
// (t = t_offset + s, as in lib/camera.glsl); BIG where no mesh covers the
// pixel.  The ray ends there and the mesh is composited behind the volume.

layout(binding = MESH_COLOR_UNIT) uniform sampler2D u_mesh_color;  // premultiplied RGBA, alpha 1 on a mesh
layout(binding = MESH_S_UNIT) uniform sampler2D u_mesh_s;      // ray parameter s of the nearest mesh hit

float mesh_distance() {
    return texelFetch(u_mesh_s, ivec2(gl_FragCoord.xy), 0).r;
}

// Composite the mesh behind the volume's colour; where the volume's opacity
// has not reached 0.5 in front of the mesh, the depth is the mesh's.
void mesh_composite(Ray ray, inout vec4 color, inout float depth, inout bool has_depth) {
    vec4 mesh = texelFetch(u_mesh_color, ivec2(gl_FragCoord.xy), 0);
    color += (1.0 - color.a) * mesh;
    if (!has_depth && mesh.a > 0.0) {
        depth = ray.t_offset + mesh_distance();
        has_depth = true;
    }
}

#endif
