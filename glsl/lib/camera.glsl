#ifndef GLVOL_LIB_CAMERA
#define GLVOL_LIB_CAMERA
// Camera rays and the ray-box interval.
// Twin: glvol/camera.py:Camera.rays, intersect_box.
//
// A ray is p(s) = origin + s * dir, where `origin` is the ray's point on the
// plane through the box centre perpendicular to the view direction f, and
// t = t_offset + s is the distance from the ray's true start (the eye, or the
// orthographic image plane), which lies at s = -t_offset.  Keeping s small
// near the box keeps float32 precision for cameras far from the volume.

uniform vec3 u_cam_q;       // eye + z0 * f
uniform vec3 u_cam_f;
uniform vec3 u_cam_r;
uniform vec3 u_cam_t;
uniform float u_cam_z0;     // dot(-eye, f)
uniform float u_tan_half_fov;
uniform float u_ortho_half_height;
uniform int u_orthographic;
uniform float u_aspect;
uniform vec2 u_viewport;    // (W, H) in pixels
uniform vec3 u_box_half;    // E/2

struct Ray {
    vec3 origin;
    vec3 dir;
    float t_offset;
};

// frag: gl_FragCoord.xy (origin bottom-left, pixel centres at +0.5).
// Row 0 of the image is the top row, so v = 1 - 2*(py+0.5)/H = 2*y/H - 1.
Ray camera_ray(vec2 frag) {
    vec2 uv = vec2((2.0 * frag.x / u_viewport.x - 1.0) * u_aspect, 2.0 * frag.y / u_viewport.y - 1.0);
    Ray ray;
    vec2 offset;
    if (u_orthographic != 0) {
        offset = uv * u_ortho_half_height;
        ray.dir = u_cam_f;
        ray.t_offset = u_cam_z0;
    } else {
        vec2 ab = uv * u_tan_half_fov;
        vec3 w = u_cam_f + ab.x * u_cam_r + ab.y * u_cam_t;
        float len = length(w);
        ray.dir = w / len;
        offset = u_cam_z0 * ab;
        ray.t_offset = u_cam_z0 * len;
    }
    ray.origin = u_cam_q + offset.x * u_cam_r + offset.y * u_cam_t;
    return ray;
}

// Slab test by the sign of each direction component: a zero component meets
// the (closed) slab only if the origin lies inside it.  The interval is cut
// to start at the ray's start, so a camera inside the box sees what is in
// front of it.  Returns false if the interval is empty.
bool intersect_box(Ray ray, out float s_near, out float s_far) {
    s_near = -BIG;
    s_far = BIG;
    for (int axis = 0; axis < 3; ++axis) {
        float o = ray.origin[axis];
        float d = ray.dir[axis];
        float h = u_box_half[axis];
        if (d > 0.0) {
            s_near = max(s_near, (-h - o) / d);
            s_far = min(s_far, (h - o) / d);
        } else if (d < 0.0) {
            s_near = max(s_near, (h - o) / d);
            s_far = min(s_far, (-h - o) / d);
        } else if (abs(o) > h) {
            return false;
        }
    }
    s_near = max(s_near, -ray.t_offset);
    return s_far > s_near;
}

#endif
