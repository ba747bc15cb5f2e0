#ifndef GLVOL_LIB_SHADING
#define GLVOL_LIB_SHADING
// Blinn-Phong shading with directional lights, two-sided.
// Twin: glvol/reference/lib/shading.py:shade, surface_normal; constants mirrored in
// glvol/iso.py; model documented in docs/iso.md.
//
//   c = K_AMBIENT * base
//     + sum_lights light * (K_DIFFUSE * max(n.l, 0) * base
//                           + K_SPECULAR * [n.l > 0] * max(n.h, 0)^SHININESS)
//
// with l the unit vector toward the light, v toward the viewer, h =
// normalize(l + v) and n flipped to face the viewer (two-sided).  Without
// [[light]] entries (NUM_LIGHTS == 0) there is one head light: l = v, colour 1.
// `p` (world) is unused here; it is the hook for shadows toward each light.

const float K_AMBIENT = 0.1;
const float K_DIFFUSE = 0.7;
const float K_SPECULAR = 0.2;
const float SHININESS = 32.0;

#if NUM_LIGHTS > 0
uniform vec3 u_light_dir[NUM_LIGHTS];    // unit vector, the way the light travels
uniform vec3 u_light_color[NUM_LIGHTS];  // colour * intensity
#endif
uniform float u_gradient_epsilon;        // |grad| at or below this: no normal

// n = -normalize(g), pointing toward lower values; a degenerate gradient
// (|g| <= u_gradient_epsilon) gives n = view (the surface faces the viewer).
vec3 surface_normal(vec3 g, vec3 view) {
    float len = length(g);
    return len > u_gradient_epsilon ? -g / len : view;
}

// One light's diffuse + specular term; n already faces the viewer.
vec3 blinn_phong(vec3 base, vec3 n, vec3 view, vec3 to_light, vec3 light) {
    float ndl = dot(n, to_light);
    if (ndl <= 0.0) {
        return vec3(0.0);
    }
    vec3 h = to_light + view;      // |h| > 0 here: ndl > 0 and n.v >= 0
    float ndh = max(dot(n, normalize(h)), 0.0);
    return light * (K_DIFFUSE * ndl * base + K_SPECULAR * pow(ndh, SHININESS));
}

// The shaded colour of a surface point p (world) of colour `base` with
// normal n, seen along view (unit, from the point toward the eye).
vec3 shade(vec3 base, vec3 p, vec3 n, vec3 view) {
    vec3 nf = dot(n, view) < 0.0 ? -n : n;
    vec3 c = K_AMBIENT * base;
#if NUM_LIGHTS == 0
    c += blinn_phong(base, nf, view, view, vec3(1.0));
#else
    for (int i = 0; i < NUM_LIGHTS; ++i) {
        c += blinn_phong(base, nf, view, -u_light_dir[i], u_light_color[i]);
    }
#endif
    return c;
}

#endif
