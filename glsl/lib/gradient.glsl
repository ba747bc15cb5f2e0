#ifndef GLVOL_LIB_GRADIENT
#define GLVOL_LIB_GRADIENT
// Gradient of the reconstructed field by central differences one voxel
// apart along each axis, in texel units per world unit.
// Twin: glvol/reference/lib/gradient.py:volume_gradient.
//
// In index coordinates x (voxel centres at 0 .. n-1) the point is first
// clamped to [0, n-1]; the two probes x - 1 and x + 1 are clamped to the
// same range, so next to the border the difference becomes one-sided over
// the shorter span (never wrapping).  An axis with one voxel has zero
// derivative.  Needs lib/volume.glsl.

uniform vec3 u_spacing;          // world units per voxel (sx, sy, sz)

vec3 volume_gradient(vec3 tc) {
    vec3 size = vec3(u_volume_size);
    vec3 x = clamp(tc * size - 0.5, vec3(0.0), size - 1.0);
    vec3 g = vec3(0.0);
    for (int axis = 0; axis < 3; ++axis) {
        float xb = max(x[axis] - 1.0, 0.0);
        float xf = min(x[axis] + 1.0, size[axis] - 1.0);
        float span = xf - xb;
        if (span > 0.0) {
            vec3 tb = tc;
            vec3 tf = tc;
            tb[axis] = (xb + 0.5) / size[axis];
            tf[axis] = (xf + 0.5) / size[axis];
            g[axis] = (sample_volume(tf) - sample_volume(tb)) / (span * u_spacing[axis]);
        }
    }
    return g;
}

#endif
