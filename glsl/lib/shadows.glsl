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
// Twin: glvol/effects.py (shadow_transmittance, shadow_volume).

#include "lib/effects.glsl"
#include "lib/clipping.glsl"

#if SHADOW_VOLUME
uniform sampler3D u_shadow_volume;  // T_light at voxel centres (shadow_volume.comp)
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
    float transmittance = 1.0;
    int n_first = int(floor(s0 * u_inv_step));
    int n_last = int(ceil(s1 * u_inv_step)) - 1;
    for (int n = n_first; n <= n_last; ++n) {
        float sa = max(float(n) * u_step, s0);
        float sb = min(float(n + 1) * u_step, s1);
        float dt = sb - sa;
        if (dt <= PIECE_EPSILON * u_step) {
            continue;
        }
        float alpha = tf_lookup(sample_volume(to_texcoord(p + (0.5 * (sa + sb)) * toward.dir))).a;
#if OPACITY_CORRECTION
        if ((n == n_first || n == n_last) && alpha < 1.0) {
            alpha = 1.0 - pow(1.0 - alpha, dt * u_inv_step);
        }
#endif
        transmittance *= 1.0 - alpha;
    }
    return transmittance;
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
