#ifndef GLVOL_LIB_SHADOWS
#define GLVOL_LIB_SHADOWS
// Volumetric shadows toward one directional light, by shadow rays: from a
// sample point p, march toward the light (-u_shadow_light) to where the
// volume's box or a clip plane ends it, with the camera ray's step on a
// grid anchored at p, and multiply the transmittance of each piece (the
// same opacity correction as dvr).  The sample's colour is scaled by it:
// rgb = integral of T_light(p(s)) c sigma T ds.  Meshes cast no shadows.
// With SHADOW_VOLUME the same rays run once per voxel centre in a compute
// pass (shadow_volume.comp) and samples interpolate the result.
// Twin: glvol/reference/lib/shadows.py:shadow_transmittance, light_transmittance.

#include "lib/effects.glsl"
#include "lib/clipping.glsl"
#include "lib/light_path.glsl"

#if SHADOW_VOLUME
layout(binding = LIGHT_VOLUME_UNIT) uniform sampler3D u_shadow_volume;  // T_light at voxel centres (shadow_volume.comp)
#else
uniform vec3 u_shadow_light;  // unit direction the first light travels (world)

float shadow_transmittance(vec3 p) {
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
