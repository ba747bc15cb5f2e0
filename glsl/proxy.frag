#version 450 core
// Proxy pass of empty-space skipping: every boundary face of the occupied
// bricks writes where this pixel's ray crosses it; blending with MIN keeps,
// per pixel, (first entry, first exit, -last exit, unused).  Cleared to BIG.
// The ray caster then marches [first entry, last exit] (lib/skipping.glsl).

#include "lib/common.glsl"
#include "lib/camera.glsl"
#include "lib/faces.glsl"

layout(location = 0) out vec4 out_crossing;

void main() {
    Ray ray = camera_ray(gl_FragCoord.xy);
    float s;
    bool entry;
    if (!face_crossing(ray, s, entry)) {
        discard;
    }
    out_crossing = entry ? vec4(s, BIG, BIG, BIG) : vec4(BIG, s, -s, BIG);
}
