#version 450 core
// The light-attenuation volume: T_light at every voxel centre, by the same
// shadow ray as lib/shadows.glsl, into an r32f 3D image.  Run when the
// light, the TF, the step or the clip planes change; each dvr sample then
// reads T_light with one trilinear fetch instead of marching a ray.
// Twin: glvol/reference/shadow_volume.py:shadow_volume.

layout(local_size_x = LIGHT_VOLUME_GROUP, local_size_y = LIGHT_VOLUME_GROUP, local_size_z = LIGHT_VOLUME_GROUP) in;

#include "lib/common.glsl"
#include "lib/camera.glsl"
#include "lib/volume.glsl"
#include "lib/transfer.glsl"

uniform float u_step;
uniform float u_inv_step;

#include "lib/shadows.glsl"

layout(r32f, binding = LIGHT_OUT_IMAGE_UNIT) uniform writeonly image3D u_shadow_out;

void main() {
    transfer_begin();
    ivec3 voxel = ivec3(gl_GlobalInvocationID);
    if (any(greaterThanEqual(voxel, u_volume_size))) {
        return;
    }
    vec3 centre = ((vec3(voxel) + 0.5) / vec3(u_volume_size) - 0.5) / u_inv_extent;
    imageStore(u_shadow_out, voxel, vec4(shadow_transmittance(centre), 0.0, 0.0, 0.0));
}
