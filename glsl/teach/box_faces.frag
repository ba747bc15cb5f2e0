#version 450 core
// Teaching figure "ray-setup": per covered pixel, the rasterized face point,
// the pixel's ray (lib/camera.glsl: camera_ray) and the entry and exit its
// slab test by sign (intersect_box) finds, as texture coordinates p / E + 0.5.

#include "lib/camera.glsl"

in vec3 v_world;

layout(location = 0) out vec4 out_face;       // rgb: the rasterized face point; a: 1
layout(location = 1) out vec4 out_direction;  // rgb: the ray direction (unit, world); a: 1
layout(location = 2) out vec4 out_entry;      // rgb: the slab test's entry; a: 1 if the ray meets the box
layout(location = 3) out vec4 out_exit;       // rgb: its exit; a: 1 + exit face (2 axis + (d > 0)), 0 if none

vec3 texcoord(vec3 p) {
    return p / (2.0 * u_box_half) + 0.5;
}

void main() {
    Ray ray = camera_ray(gl_FragCoord.xy);
    out_face = vec4(texcoord(v_world), 1.0);
    out_direction = vec4(ray.dir, 1.0);
    float s_near, s_far;
    if (!intersect_box(ray, s_near, s_far)) {
        out_entry = vec4(0.0);
        out_exit = vec4(0.0);
        return;
    }
    // The exit face: per axis the sign of d names the one slab plane a ray can
    // leave by (+h if d > 0, -h if d < 0); the nearest of those is the exit.
    int face = 0;
    float nearest = BIG;
    for (int axis = 0; axis < 3; ++axis) {
        float d = ray.dir[axis];
        if (d != 0.0) {
            float s = ((d > 0.0 ? 1.0 : -1.0) * u_box_half[axis] - ray.origin[axis]) / d;
            if (s < nearest) {
                nearest = s;
                face = 2 * axis + (d > 0.0 ? 1 : 0);
            }
        }
    }
    out_entry = vec4(texcoord(ray.origin + s_near * ray.dir), 1.0);
    out_exit = vec4(texcoord(ray.origin + s_far * ray.dir), 1.0 + float(face));
}
