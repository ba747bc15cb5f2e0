#ifndef GLVOL_LIB_OCCLUSION
#define GLVOL_LIB_OCCLUSION
// Local ambient occlusion: the mean transmittance over OCCLUSION_RAYS fixed
// directions (the six axes) within u_occlusion_radius of the sample, each
// cut into OCCLUSION_PIECES pieces (and at the box or a clip plane), scales
// the sample's colour.  Short range and few directions: it darkens creases
// and the inside of dense matter, not a global illumination.
// Twin: glvol/reference/lib/occlusion.py:ambient_occlusion.

#include "lib/effects.glsl"
#include "lib/clipping.glsl"
#include "lib/light_path.glsl"

uniform float u_occlusion_radius;  // world units

const vec3 OCCLUSION_DIRS[OCCLUSION_RAYS] = vec3[](
    vec3(1.0, 0.0, 0.0), vec3(-1.0, 0.0, 0.0), vec3(0.0, 1.0, 0.0),
    vec3(0.0, -1.0, 0.0), vec3(0.0, 0.0, 1.0), vec3(0.0, 0.0, -1.0));

float ambient_occlusion(vec3 p) {
    float piece = u_occlusion_radius / float(OCCLUSION_PIECES);
    float sum = 0.0;
    for (int d = 0; d < OCCLUSION_RAYS; ++d) {
        Ray probe;
        probe.origin = p;
        probe.dir = OCCLUSION_DIRS[d];
        probe.t_offset = 0.0;
        float s0;
        float s1;
        float transmittance = 1.0;
        if (intersect_box(probe, s0, s1) && clip_segment(p, probe.dir, s0, s1)) {
            transmittance = light_path_transmittance(p, probe.dir, s0, min(s1, u_occlusion_radius), piece);
        }
        sum += transmittance;
    }
    return sum / float(OCCLUSION_RAYS);
}

#endif
