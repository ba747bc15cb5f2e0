#ifndef GLVOL_LIB_CLIPPING
#define GLVOL_LIB_CLIPPING
// Clip planes, the crop box (six more planes) and opaque meshes cut a ray's
// box interval [s_begin, s_end] to a sub-interval before it is marched.
// The sample grid stays anchored at the box entry, so the first piece after
// a clip plane counts for its true length (jitter too).
// Twin: glvol/reference/lib/clipping.py:clip_segment, clip_ray.
//
// Plane i keeps the half-space dot(p, n_i) <= d_i (SPEC [[clip]]); along
// p(s) = o + s * dir that is s * dot(dir, n) <= d - dot(o, n).

#include "lib/effects.glsl"
#if MESH
#include "lib/mesh.glsl"
#endif

#if CLIP_PLANES > 0
uniform vec4 u_clip_planes[CLIP_PLANES];  // (normal, offset), world units
#endif

// Cut [s0, s1] of the line o + s * dir to the kept side of every plane;
// false if nothing is left.  Also used by shadow and occlusion rays.
bool clip_segment(vec3 o, vec3 dir, inout float s0, inout float s1) {
#if CLIP_PLANES > 0
    for (int i = 0; i < CLIP_PLANES; ++i) {
#if UBER
        if (i >= u_clip_count) {
            break;
        }
#endif
        vec3 n = u_clip_planes[i].xyz;
        float room = u_clip_planes[i].w - dot(o, n);
        float rate = dot(dir, n);
        if (rate > 0.0) {
            s1 = min(s1, room / rate);
        } else if (rate < 0.0) {
            s0 = max(s0, room / rate);
        } else if (room < 0.0) {
            return false;
        }
    }
#endif
    return s1 > s0;
}

// The camera ray's interval: clip planes, then the opaque mesh in front.
bool clip_ray(Ray ray, inout float s_begin, inout float s_end) {
#if MESH
    s_end = min(s_end, mesh_distance());
#endif
    return clip_segment(ray.origin, ray.dir, s_begin, s_end);
}

#endif
