#ifndef GLVOL_LIB_ATLAS
#define GLVOL_LIB_ATLAS
// A brick pool: design (b) of docs/bricks.md, for the benchmark prototype
// glsl/bench/brick_atlas.frag (glvol/bench/atlas.py builds the textures).
// The volume is cut into bricks of u_atlas_brick core voxels per axis (the
// grid of glvol/bricks.py:BrickGrid); each resident brick's core and its
// apron of u_atlas_apron voxels (edge voxels repeated beyond the volume)
// lie in one slot of the atlas texture, a slot of u_atlas_slot texels per
// axis.  The page table has one texel per brick: the atlas texel where its
// slot starts (xyz) and w = 1 if it is resident, 0 if it is empty.
//
// u is a voxel coordinate: tc * (nx, ny, nz), what the single texture's
// sampler computes from the same sample point.

uniform sampler3D u_atlas;        // texture units: glvol/bench/atlas.py
uniform usampler3D u_page_table;
uniform vec3 u_atlas_inv_size;   // 1 / atlas texels per axis
uniform ivec3 u_atlas_count;     // bricks per axis
uniform float u_atlas_brick;     // core voxels per brick axis
uniform float u_atlas_inv_brick; // 1 / u_atlas_brick
uniform float u_atlas_apron;     // voxels of apron on each side
uniform vec3 u_atlas_slot;       // texels per slot axis (x, y, z)

// The brick whose core holds u (glsl/lib/bricks.glsl: in_brick's rule, with
// a reciprocal: at a core's face either brick may be picked; the apron holds
// the texels both read).
ivec3 atlas_brick(vec3 u) {
    return clamp(ivec3(floor(u * u_atlas_inv_brick)), ivec3(0), u_atlas_count - 1);
}

uvec4 atlas_page(ivec3 brick) {
    return texelFetch(u_page_table, brick, 0);
}

// The slot of brick `brick` when every brick is resident in grid order (no table).
vec3 atlas_identity_slot(ivec3 brick) {
    return vec3(brick) * u_atlas_slot;
}

// Brick `brick`'s first texel (core origin - apron), a voxel coordinate.
vec3 atlas_texel_origin(ivec3 brick) {
    return vec3(brick) * u_atlas_brick - u_atlas_apron;
}

#if FILTER == FILTER_LINEAR_EXACT
// lib/volume.glsl's linear-exact filter, its texels fetched from the slot:
// the same indices (clamped to the volume, not to the brick), the same
// float32 weights, so the same value.
float atlas_value(vec3 u, ivec3 brick, vec3 slot) {
    vec3 size = vec3(u_volume_size);
    vec3 x = clamp(u - 0.5, vec3(0.0), size - 1.0);
    ivec3 i0 = clamp(ivec3(floor(x)), ivec3(0), max(u_volume_size - 2, ivec3(0)));
    ivec3 i1 = min(i0 + 1, u_volume_size - 1);
    vec3 f = x - vec3(i0);
    ivec3 shift = ivec3(slot - atlas_texel_origin(brick));
    float c000 = texelFetch(u_atlas, ivec3(i0.x, i0.y, i0.z) + shift, 0).r;
    float c100 = texelFetch(u_atlas, ivec3(i1.x, i0.y, i0.z) + shift, 0).r;
    float c010 = texelFetch(u_atlas, ivec3(i0.x, i1.y, i0.z) + shift, 0).r;
    float c110 = texelFetch(u_atlas, ivec3(i1.x, i1.y, i0.z) + shift, 0).r;
    float c001 = texelFetch(u_atlas, ivec3(i0.x, i0.y, i1.z) + shift, 0).r;
    float c101 = texelFetch(u_atlas, ivec3(i1.x, i0.y, i1.z) + shift, 0).r;
    float c011 = texelFetch(u_atlas, ivec3(i0.x, i1.y, i1.z) + shift, 0).r;
    float c111 = texelFetch(u_atlas, ivec3(i1.x, i1.y, i1.z) + shift, 0).r;
    float c00 = mix(c000, c100, f.x);
    float c10 = mix(c010, c110, f.x);
    float c01 = mix(c001, c101, f.x);
    float c11 = mix(c011, c111, f.x);
    return mix(mix(c00, c10, f.y), mix(c01, c11, f.y), f.z);
}
#else
// The sampler's filter at the slot's copy of u.  u - texel origin is exact
// (an integer off a float below 2^23); adding the slot's origin rounds to
// the atlas coordinate's ulp, and dividing by an atlas size that is not a
// power of two rounds again (docs/bricks.md, "Design (b) measured").
float atlas_value(vec3 u, ivec3 brick, vec3 slot) {
    return texture(u_atlas, ((u - atlas_texel_origin(brick)) + slot) * u_atlas_inv_size).r;
}
#endif

// Where the ray leaves brick `brick`'s core, in the ray parameter s
// (lib/camera.glsl); at most s_limit.
float atlas_brick_exit(Ray ray, ivec3 brick, float s_limit) {
    vec3 size = vec3(u_volume_size);
    vec3 lo = vec3(brick) * u_atlas_brick;
    vec3 hi = min(lo + u_atlas_brick, size);
    vec3 u0 = to_texcoord(ray.origin) * size;
    vec3 du = ray.dir * u_inv_extent * size;
    float s_exit = s_limit;
    for (int axis = 0; axis < 3; ++axis) {
        if (du[axis] > 0.0) {
            s_exit = min(s_exit, (hi[axis] - u0[axis]) / du[axis]);
        } else if (du[axis] < 0.0) {
            s_exit = min(s_exit, (lo[axis] - u0[axis]) / du[axis]);
        }
    }
    return s_exit;
}

#endif
