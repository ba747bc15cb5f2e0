#ifndef GLVOL_LIB_VOLUME
#define GLVOL_LIB_VOLUME
// Reconstruction of the scalar field at a texture coordinate.
// Twin: glvol/reference/lib/volume.py:sample_volume.  Values are texel units; the transfer
// function lookup maps them to data units.

layout(binding = VOLUME_UNIT) uniform sampler3D u_volume;
uniform ivec3 u_volume_size;     // (nx, ny, nz)
uniform vec3 u_inv_extent;       // 1 / E

vec3 to_texcoord(vec3 p) {
    return p * u_inv_extent + 0.5;
}

#if BRICKS == BRICKS_MARCH
// Bricked rendering (lib/bricks.glsl): u_volume is one brick's texture, its
// first texel at voxel u_brick_texel_origin (core origin - apron), padded to
// a power of two P per axis.  The brick texture coordinate is
// (tc * size - origin) / P: tc * size is the voxel coordinate the single
// texture's sampler computes, subtracting an integer and dividing by a
// power of two are exact, so the filter picks the single texture's texels
// with the same weights (within the apron: glvol/bricks.py:apron_for).
// volume_lookup computes it as tc * (size / P) - origin / P, the same float32
// value (size / P and origin / P are exact, and scaling by a power of two
// commutes with rounding, fused or not).
uniform vec3 u_brick_texel_origin;
uniform vec3 u_brick_inv_texture;

// Set once per fragment by volume_begin(), before any loop: llvmpipe reads a
// uniform in a fragment shader by a bounds-checked per-lane gather, and a
// loop that calls the texture sampler re-reads it every iteration
// (docs/bricks.md, "The price of bricking").
vec3 brick_lookup_scale;   // size / P
vec3 brick_lookup_bias;    // origin / P
ivec3 brick_texel_origin;

// main() calls it first.
void volume_begin() {
    brick_lookup_scale = vec3(u_volume_size) * u_brick_inv_texture;
    brick_lookup_bias = u_brick_texel_origin * u_brick_inv_texture;
    brick_texel_origin = ivec3(u_brick_texel_origin);
}

vec3 volume_lookup(vec3 tc) {
    return tc * brick_lookup_scale - brick_lookup_bias;
}

ivec3 volume_texel(ivec3 i) {
    return i - brick_texel_origin;
}
#else
void volume_begin() {
}

vec3 volume_lookup(vec3 tc) {
    return tc;
}

ivec3 volume_texel(ivec3 i) {
    return i;
}
#endif

#if FILTER == FILTER_NEAREST || FILTER == FILTER_LINEAR
// The sampler's filter (GL_NEAREST or GL_LINEAR, clamp to edge) does the work.
float sample_volume(vec3 tc) {
    return texture(u_volume, volume_lookup(tc)).r;
}
#elif FILTER == FILTER_LINEAR_EXACT
// Trilinear from 8 texelFetch and float32 weights: GPUs filter with
// reduced-precision (often 8-bit) weights; this path does not.
float sample_volume(vec3 tc) {
    vec3 size = vec3(u_volume_size);
    vec3 x = clamp(tc * size - 0.5, vec3(0.0), size - 1.0);
    ivec3 i0 = clamp(ivec3(floor(x)), ivec3(0), max(u_volume_size - 2, ivec3(0)));
    ivec3 i1 = min(i0 + 1, u_volume_size - 1);
    vec3 f = x - vec3(i0);
    float c000 = texelFetch(u_volume, volume_texel(ivec3(i0.x, i0.y, i0.z)), 0).r;
    float c100 = texelFetch(u_volume, volume_texel(ivec3(i1.x, i0.y, i0.z)), 0).r;
    float c010 = texelFetch(u_volume, volume_texel(ivec3(i0.x, i1.y, i0.z)), 0).r;
    float c110 = texelFetch(u_volume, volume_texel(ivec3(i1.x, i1.y, i0.z)), 0).r;
    float c001 = texelFetch(u_volume, volume_texel(ivec3(i0.x, i0.y, i1.z)), 0).r;
    float c101 = texelFetch(u_volume, volume_texel(ivec3(i1.x, i0.y, i1.z)), 0).r;
    float c011 = texelFetch(u_volume, volume_texel(ivec3(i0.x, i1.y, i1.z)), 0).r;
    float c111 = texelFetch(u_volume, volume_texel(ivec3(i1.x, i1.y, i1.z)), 0).r;
    float c00 = mix(c000, c100, f.x);
    float c10 = mix(c010, c110, f.x);
    float c01 = mix(c001, c101, f.x);
    float c11 = mix(c011, c111, f.x);
    return mix(mix(c00, c10, f.y), mix(c01, c11, f.y), f.z);
}
#elif FILTER == FILTER_CUBIC || FILTER == FILTER_CATMULL_ROM || FILTER == FILTER_BSPLINE
#include "lib/cubic.glsl"
#else
#error "unknown FILTER"
#endif

#endif
