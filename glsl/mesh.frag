#version 450 core
// Writes the mesh colour and the ray parameter s of the hit: the pixel's own
// camera ray (lib/camera.glsl) meets the triangle at v_world, so
// s = dot(v_world - origin, dir) ends that ray exactly at the surface.
// Shaded meshes get a diffuse term toward the light (flat normals from
// screen-space derivatives, two-sided); `shading = false` is flat colour.

#include "lib/common.glsl"
#include "lib/camera.glsl"

in vec3 v_world;

uniform vec3 u_mesh_rgb;          // linear colour
uniform int u_mesh_shading;       // per mesh: 0 flat, 1 diffuse
uniform vec3 u_light_travel;      // unit direction the light travels (world)

layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_s;

const float MESH_AMBIENT = 0.2;

void main() {
    Ray ray = camera_ray(gl_FragCoord.xy);
    vec3 rgb = u_mesh_rgb;
    if (u_mesh_shading != 0) {
        vec3 n = normalize(cross(dFdx(v_world), dFdy(v_world)));
        if (dot(n, ray.dir) > 0.0) {
            n = -n;
        }
        rgb *= MESH_AMBIENT + (1.0 - MESH_AMBIENT) * max(dot(n, -u_light_travel), 0.0);
    }
    out_color = vec4(rgb, 1.0);
    out_s = dot(v_world - ray.origin, ray.dir);
}
