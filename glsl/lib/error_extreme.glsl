#ifndef GLVOL_LIB_ERROR_EXTREME
#define GLVOL_LIB_ERROR_EXTREME
// AOV "error", mip and minip with a filter on the voxels' own values
// (ERROR_EXTREME: nearest, linear, linear-exact; glvol/features.py): the
// limit of the sampled extreme as the step goes to 0 is the extreme of the
// reconstruction over the ray's interval, found exactly by walking the
// cells the interval crosses (docs/accuracy.md, "Per-pixel error estimate").
// Index coordinates x = tc * size - 0.5 put the voxel centres at integers;
// clamp-to-edge holds the field constant along an axis beyond its outer
// centres.  The walk's planes are x = j + WALK_PLANE_OFFSET for integer j in
// 0..size - 1 - 2 * WALK_PLANE_OFFSET: linear, the trilinear cells' faces
// (the outer two where clamping starts); nearest, the midplanes where the
// nearest voxel changes.  Between consecutive crossings the field along the
// ray is one cell's trilinear interpolant of coordinates affine in the ray
// parameter, a cubic, whose extreme is at an end or where its derivative (a
// quadratic) vanishes; nearest: one voxel.  Extremes are taken as maxima of
// EXTREME_SIGN * value.  Linear crosses one plane per iteration and keeps
// the face two cells share (moved_corners); the twin reads each cell's 8
// voxels, the same values.  Twin: glvol/reference/lib/error_extreme.py.

const float EXTREME_SIGN = MODE == MODE_MIP ? 1.0 : -1.0;
#if FILTER == FILTER_NEAREST
const float WALK_PLANE_OFFSET = 0.5;
#else
const float WALK_PLANE_OFFSET = 0.0;
#endif
const float WALK_NONE = uintBitsToFloat(0x7F800000u);  // +inf: no plane ahead on that axis

// Voxel i's value (texel units, what the TF lookup maps) times EXTREME_SIGN.
float signed_texel(ivec3 i) {
    return EXTREME_SIGN * texelFetch(u_volume, volume_texel(i), 0).r;
}

#if FILTER == FILTER_NEAREST
// The segment [xa, xb] (index coordinates) lies in one voxel's cell.
float segment_extreme(vec3 xa, vec3 xb, float best) {
    vec3 x = clamp(0.5 * (xa + xb), vec3(0.0), vec3(u_volume_size - 1));
    return max(best, signed_texel(min(ivec3(floor(x + 0.5)), u_volume_size - 1)));
}
#else
// The trilinear interpolant of a cell as c000 + A fx + B fy + C fz + D fx fy
// + E fx fz + F fy fz + G fx fy fz (signed values; f in [0, 1]^3).
struct Cell {
    float c000;
    vec3 linear;     // A, B, C
    vec3 bilinear;   // D (xy), E (xz), F (yz)
    float trilinear; // G
};

float cell_value(Cell cell, vec3 f) {
    return cell.c000 + dot(cell.linear, f) + dot(cell.bilinear, f.xxy * f.yzz) + cell.trilinear * f.x * f.y * f.z;
}

// The signed corners of a cell i0: z0 = (c000, c100, c010, c110), z1 =
// (c001, c101, c011, c111), c_b the voxel at min(i0 + b, size - 1).
struct Corners {
    vec4 z0;
    vec4 z1;
};

float corner_at(ivec3 i) {
    return signed_texel(min(i, u_volume_size - 1));
}

Corners cell_corners(ivec3 i0) {
    Corners c;
    c.z0 = vec4(corner_at(i0), corner_at(i0 + ivec3(1, 0, 0)), corner_at(i0 + ivec3(0, 1, 0)),
                corner_at(i0 + ivec3(1, 1, 0)));
    c.z1 = vec4(corner_at(i0 + ivec3(0, 0, 1)), corner_at(i0 + ivec3(1, 0, 1)), corner_at(i0 + ivec3(0, 1, 1)),
                corner_at(i0 + ivec3(1, 1, 1)));
    return c;
}

// The corners of cell i0, one cell along `axis` from the cell of c (`side`:
// towards +) or the same cell (!moved): the face they share is kept, the other
// 4 voxels are read (the reads are what the walk costs; written without
// branches, which a CPU rasterizer would run for every pixel of a group).
Corners moved_corners(Corners c, ivec3 i0, int axis, bool side, bool moved) {
    ivec3 e_a = ivec3(equal(ivec3(axis), ivec3(0, 1, 2)));
    ivec3 e_u = axis == 0 ? ivec3(0, 1, 0) : ivec3(1, 0, 0);
    ivec3 e_v = axis == 2 ? ivec3(0, 1, 0) : ivec3(0, 0, 1);
    ivec3 base = i0 + (side ? e_a : ivec3(0));
    vec4 f = vec4(corner_at(base), corner_at(base + e_u), corner_at(base + e_v), corner_at(base + e_u + e_v));
    vec4 z0 = c.z0;
    vec4 z1 = c.z1;
    Corners x;
    x.z0 = side ? vec4(z0.y, f.x, z0.w, f.y) : vec4(f.x, z0.x, f.y, z0.z);
    x.z1 = side ? vec4(z1.y, f.z, z1.w, f.w) : vec4(f.z, z1.x, f.w, z1.z);
    Corners y;
    y.z0 = side ? vec4(z0.z, z0.w, f.x, f.y) : vec4(f.x, f.y, z0.x, z0.y);
    y.z1 = side ? vec4(z1.z, z1.w, f.z, f.w) : vec4(f.z, f.w, z1.x, z1.y);
    Corners out_c;
    out_c.z0 = !moved ? z0 : (axis == 0 ? x.z0 : (axis == 1 ? y.z0 : (side ? z1 : f)));
    out_c.z1 = !moved ? z1 : (axis == 0 ? x.z1 : (axis == 1 ? y.z1 : (side ? f : z0)));
    return out_c;
}

// The segment [xa, xb] (index coordinates) lies in cell i0 (corners c); the
// largest signed value on it, or best if that is larger.
float segment_extreme(vec3 xa, vec3 xb, float best, ivec3 i0, Corners c) {
    // the interpolant is a convex combination of the corners
    vec4 larger = max(c.z0, c.z1);
    if (max(max(larger.x, larger.y), max(larger.z, larger.w)) <= best) {
        return best;
    }
    vec3 hi = vec3(u_volume_size - 1);
    float c000 = c.z0.x;
    float c100 = c.z0.y;
    float c010 = c.z0.z;
    float c110 = c.z0.w;
    float c001 = c.z1.x;
    float c101 = c.z1.y;
    float c011 = c.z1.z;
    float c111 = c.z1.w;
    Cell cell;
    cell.c000 = c000;
    cell.linear = vec3(c100 - c000, c010 - c000, c001 - c000);
    cell.bilinear = vec3(c110 - c100 - c010 + c000, c101 - c100 - c001 + c000, c011 - c010 - c001 + c000);
    cell.trilinear = c111 - c110 - c101 - c011 + c100 + c010 + c001 - c000;
    // f(u) = p + u q, u in [0, 1]; the interpolant along it is a3 u^3 + a2 u^2 + a1 u + a0
    vec3 p = clamp(clamp(xa, vec3(0.0), hi) - vec3(i0), vec3(0.0), vec3(1.0));
    vec3 q = clamp(clamp(xb, vec3(0.0), hi) - vec3(i0), vec3(0.0), vec3(1.0)) - p;
    vec3 d = cell.bilinear;
    float g = cell.trilinear;
    float a3 = g * q.x * q.y * q.z;
    float a2 = d.x * q.x * q.y + d.y * q.x * q.z + d.z * q.y * q.z
             + g * (p.x * q.y * q.z + q.x * p.y * q.z + q.x * q.y * p.z);
    float a1 = dot(cell.linear, q) + d.x * (p.x * q.y + q.x * p.y) + d.y * (p.x * q.z + q.x * p.z)
             + d.z * (p.y * q.z + q.y * p.z) + g * (q.x * p.y * p.z + p.x * q.y * p.z + p.x * p.y * q.z);
    best = max(best, max(cell_value(cell, p), cell_value(cell, p + q)));
    // the derivative 3 a3 u^2 + 2 a2 u + a1: its roots in (0, 1), by the
    // quadratic formula that does not cancel; the value is the interpolant's
    // own at the root, so a root off by rounding costs only its square
    float qa = 3.0 * a3;
    float qb = 2.0 * a2;
    float disc = qb * qb - 4.0 * qa * a1;
    vec2 roots = vec2(-1.0);
    if (qa != 0.0 && disc >= 0.0) {
        float r = -0.5 * (qb + (qb >= 0.0 ? sqrt(disc) : -sqrt(disc)));
        roots = vec2(r / qa, r != 0.0 ? a1 / r : -1.0);
    } else if (qa == 0.0 && qb != 0.0) {
        roots.x = -a1 / qb;
    }
    for (int k = 0; k < 2; ++k) {
        if (roots[k] > 0.0 && roots[k] < 1.0) {
            best = max(best, cell_value(cell, p + roots[k] * q));
        }
    }
    return best;
}
#endif

// The exact extreme (texel units) of the reconstruction over [s_begin,
// s_end] of the ray, at least as extreme as `sampled` (the march's, a point
// of the same field, which bounds the walk's cells: a cell whose corners do
// not exceed it is not evaluated).  It takes one iteration per plane
// crossed and one more: at most nx + ny + nz + 1 (6145 for 2048^3, within
// the driver's loop limit: lib/common.glsl).
float ray_extreme(Ray ray, float s_begin, float s_end, float sampled) {
    vec3 size = vec3(u_volume_size);
    vec3 x_begin = to_texcoord(ray.origin + s_begin * ray.dir) * size - 0.5;
    vec3 dx = ray.dir * u_inv_extent * size;  // index units per world unit
    vec3 plane_last = size - 1.0 - 2.0 * WALK_PLANE_OFFSET;
    vec3 y = x_begin - WALK_PLANE_OFFSET;
    vec3 toward = sign(dx);
    // the first plane strictly ahead of the interval's start, per axis
    vec3 next = mix(min(ceil(y) - 1.0, plane_last), max(floor(y) + 1.0, vec3(0.0)), greaterThan(dx, vec3(0.0)));
    bvec3 none = bvec3(dx.x == 0.0, dx.y == 0.0, dx.z == 0.0);
    vec3 inv_dx = 1.0 / mix(dx, vec3(1.0), none);
    vec3 t_next = (next - y) * inv_dx;
    t_next = mix(t_next, vec3(WALK_NONE), bvec3(uvec3(none) | uvec3(lessThan(next, vec3(0.0)))
                                                     | uvec3(greaterThan(next, plane_last))));
    float span = s_end - s_begin;
    float best = EXTREME_SIGN * sampled;
    float t = 0.0;
#if FILTER != FILTER_NEAREST
    // the cell of the first segment (its midpoint), then one cell per plane crossed inside
    ivec3 cell_last = max(u_volume_size - 2, ivec3(0));
    float t_first = min(min(min(t_next.x, t_next.y), t_next.z), span);
    vec3 x_first = clamp(x_begin + (0.5 * t_first) * dx, vec3(0.0), plane_last);
    ivec3 cell = clamp(ivec3(floor(x_first)), ivec3(0), cell_last);
    Corners corners = cell_corners(cell);
#endif
    int budget = u_volume_size.x + u_volume_size.y + u_volume_size.z + 1;
    for (int k = 0; k < budget && t < span; ++k) {
        float t_min = min(min(t_next.x, t_next.y), t_next.z);
        float t_b = min(t_min, span);
        if (t_b > t) {  // planes crossed at one point leave no segment between them
#if FILTER == FILTER_NEAREST
            best = segment_extreme(x_begin + t * dx, x_begin + t_b * dx, best);
#else
            best = segment_extreme(x_begin + t * dx, x_begin + t_b * dx, best, cell, corners);
#endif
        }
        // cross one plane: the first axis whose crossing comes first
        int axis = t_next.x == t_min ? 0 : (t_next.y == t_min ? 1 : 2);
        bvec3 crossed = equal(ivec3(axis), ivec3(0, 1, 2));
#if FILTER != FILTER_NEAREST
        // beyond plane j (cells' faces at integers): cell j going +, j - 1 going -; the outer
        // planes leave the clamped cell as it is
        bool forward = dot(toward, vec3(crossed)) > 0.0;
        int plane = int(dot(next, vec3(crossed)));
        ivec3 after = clamp(cell + ivec3(crossed) * (plane - (forward ? 0 : 1) - cell), ivec3(0), cell_last);
        bool moved = after != cell;
        if (t_b < span) {
            corners = moved_corners(corners, after, axis, forward, moved);
            cell = after;
        }
#endif
        next = mix(next, next + toward, crossed);
        vec3 t_after = mix((next - y) * inv_dx, vec3(WALK_NONE),
                           bvec3(uvec3(lessThan(next, vec3(0.0))) | uvec3(greaterThan(next, plane_last))));
        t_next = mix(t_next, t_after, crossed);
        t = t_b;
    }
    return EXTREME_SIGN * best;
}

#endif
