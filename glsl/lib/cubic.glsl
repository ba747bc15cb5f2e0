#ifndef GLVOL_LIB_CUBIC
#define GLVOL_LIB_CUBIC
#if FILTER == FILTER_CUBIC || FILTER == FILTER_BSPLINE
// Tricubic B-spline from 8 trilinear fetches (Sigg & Hadwiger, GPU Gems 2,
// ch. 20).  FILTER_CUBIC: u_volume holds B-spline *coefficients* (float32,
// prefiltered at upload by glvol/cubic.py) so the spline interpolates the
// voxels.  FILTER_BSPLINE: u_volume is the volume itself, the spline
// approximates (smooths) the voxels.  Along
// each axis the 4 weights w0..w3 of coefficients i-1..i+2 become two linear
// fetches: g0 = w0 + w1 at i - 1 + w1/g0, g1 = w2 + w3 at i + 1 + w3/g1.
// CLAMP_TO_EDGE repeats the edge coefficient, the convention of the
// prefilter.  Twin: glvol/cubic.py:sample_bspline.  Included by
// lib/volume.glsl with u_volume, u_volume_size in scope.

float sample_volume(vec3 tc) {
    vec3 size = vec3(u_volume_size);
    vec3 x = clamp(tc * size - 0.5, vec3(0.0), size - 1.0);  // index coordinates
    vec3 i = floor(x);
    vec3 f = x - i;
    vec3 g = 1.0 - f;
    vec3 w0 = g * g * g * (1.0 / 6.0);
    vec3 w1 = (4.0 - 6.0 * f * f + 3.0 * f * f * f) * (1.0 / 6.0);
    vec3 w2 = (1.0 + 3.0 * f + 3.0 * f * f - 3.0 * f * f * f) * (1.0 / 6.0);
    vec3 w3 = f * f * f * (1.0 / 6.0);
    vec3 g0 = w0 + w1;
    vec3 g1 = w2 + w3;
    // texture coordinates of the two fetches per axis (texel centres at k + 0.5)
    vec3 inv = 1.0 / size;
    vec3 t0 = (i - 0.5 + w1 / g0) * inv;
    vec3 t1 = (i + 1.5 + w3 / g1) * inv;
    float c000 = texture(u_volume, volume_lookup(vec3(t0.x, t0.y, t0.z))).r;
    float c100 = texture(u_volume, volume_lookup(vec3(t1.x, t0.y, t0.z))).r;
    float c010 = texture(u_volume, volume_lookup(vec3(t0.x, t1.y, t0.z))).r;
    float c110 = texture(u_volume, volume_lookup(vec3(t1.x, t1.y, t0.z))).r;
    float c001 = texture(u_volume, volume_lookup(vec3(t0.x, t0.y, t1.z))).r;
    float c101 = texture(u_volume, volume_lookup(vec3(t1.x, t0.y, t1.z))).r;
    float c011 = texture(u_volume, volume_lookup(vec3(t0.x, t1.y, t1.z))).r;
    float c111 = texture(u_volume, volume_lookup(vec3(t1.x, t1.y, t1.z))).r;
    float z0 = g0.y * (g0.x * c000 + g1.x * c100) + g1.y * (g0.x * c010 + g1.x * c110);
    float z1 = g0.y * (g0.x * c001 + g1.x * c101) + g1.y * (g0.x * c011 + g1.x * c111);
    return g0.z * z0 + g1.z * z1;
}

#elif FILTER == FILTER_CATMULL_ROM
// Tricubic Catmull-Rom on the raw voxels (it interpolates without a
// prefilter; its outer weights are negative, so it can overshoot).  Per axis
// the weights of i-1 and i+2 are negative and fetched at texel centres; the
// two middle ones (both >= 0) share one linear fetch at i + w2/(w1+w2):
// 3 fetches per axis, 27 in all.  CLAMP_TO_EDGE repeats the edge voxel.
// Twin: glvol/cubic.py:sample_cubic, catmull_rom_weights.

float sample_volume(vec3 tc) {
    vec3 size = vec3(u_volume_size);
    vec3 x = clamp(tc * size - 0.5, vec3(0.0), size - 1.0);
    vec3 i = floor(x);
    vec3 f = x - i;
    vec3 w0 = f * (-0.5 + f * (1.0 - 0.5 * f));
    vec3 w1 = 1.0 + f * f * (-2.5 + 1.5 * f);
    vec3 w2 = f * (0.5 + f * (2.0 - 1.5 * f));
    vec3 w3 = f * f * (-0.5 + 0.5 * f);
    vec3 w12 = w1 + w2;
    vec3 inv = 1.0 / size;
    vec3 t[3] = vec3[3]((i - 0.5) * inv, (i + 0.5 + w2 / w12) * inv, (i + 2.5) * inv);
    vec3 w[3] = vec3[3](w0, w12, w3);
    float sum = 0.0;
    for (int c = 0; c < 3; ++c) {
        float zsum = 0.0;
        for (int b = 0; b < 3; ++b) {
            float ysum = 0.0;
            for (int a = 0; a < 3; ++a) {
                ysum += w[a].x * texture(u_volume, volume_lookup(vec3(t[a].x, t[b].y, t[c].z))).r;
            }
            zsum += w[b].y * ysum;
        }
        sum += w[c].z * zsum;
    }
    return sum;
}
#endif

#endif
