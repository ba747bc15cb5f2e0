#ifndef GLVOL_LIB_SHADOWS
#define GLVOL_LIB_SHADOWS
// Volumetric shadows toward one directional light, by shadow rays: from a
// sample point p, moved out of its own surface (shadow_origin), march toward
// the light (-u_shadow_light) to where the volume's box or a clip plane ends
// it, with the camera ray's step on a grid anchored at that origin, and
// multiply the transmittance of each piece (the same opacity correction as
// dvr).  The sample's colour is scaled by it:
// rgb = integral of T_light(p(s)) c sigma T ds.  Meshes cast no shadows.
// With SHADOW_VOLUME the same rays run once per voxel centre in a compute
// pass (shadow_volume.comp) and samples interpolate the result.
// Twin: glvol/reference/lib/shadows.py:shadow_origin, shadow_transmittance, light_transmittance.

#include "lib/effects.glsl"
#include "lib/clipping.glsl"
#include "lib/light_path.glsl"

#if SHADOW_VOLUME
layout(binding = LIGHT_VOLUME_UNIT) uniform sampler3D u_shadow_volume;  // T_light at voxel centres (shadow_volume.comp)
#else
#include "lib/gradient.glsl"

uniform vec3 u_shadow_light;      // unit direction the first light travels (world)
uniform float u_shadow_bias;      // world units: how far a shadow ray's origin moves along the outward normal
uniform float u_shadow_gradient;  // |grad v| (texel units per world unit) of the full move

// Where the shadow ray of a sample at p starts: p moved along the outward
// normal -grad v / |grad v| by u_shadow_bias * min(1, |grad v| / u_shadow_gradient)
// (not at all in homogeneous matter).  Without it a sample on a dense
// surface is shadowed by its own matter, by an amount that depends on where
// the camera's step grid falls in the surface: shadow acne.
vec3 shadow_origin(vec3 p) {
    vec3 g = volume_gradient(to_texcoord(p));
    return p - (u_shadow_bias / max(length(g), u_shadow_gradient)) * g;
}

float shadow_transmittance(vec3 p_sample) {
    vec3 p = shadow_origin(p_sample);
    Ray toward;
    toward.origin = p;
    toward.dir = -u_shadow_light;
    toward.t_offset = 0.0;  // so intersect_box starts the interval at p
    float s0;
    float s1;
    if (!intersect_box(toward, s0, s1) || !clip_segment(p, toward.dir, s0, s1)) {
        return 1.0;
    }
    return light_path_transmittance(p, toward.dir, s0, s1, u_step);
}
#endif

// T_light at a sample: the shadow ray itself, or the light-attenuation
// volume's trilinear value there (SHADOW_VOLUME).
float light_transmittance(vec3 p, vec3 tc) {
#if SHADOW_VOLUME
    return texture(u_shadow_volume, tc).r;
#else
    return shadow_transmittance(p);
#endif
}

#endif
