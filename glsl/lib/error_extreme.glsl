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
// EXTREME_SIGN * value.  Twin: glvol/reference/lib/error_extreme.py.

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

// The segment [xa, xb] (index coordinates) lies in one cell; the largest
// signed value on it, or best if that is larger.
float segment_extreme(vec3 xa, vec3 xb, float best) {
    vec3 hi = vec3(u_volume_size - 1);
    vec3 xm = clamp(0.5 * (xa + xb), vec3(0.0), hi);
    ivec3 i0 = clamp(ivec3(floor(xm)), ivec3(0), max(u_volume_size - 2, ivec3(0)));
    ivec3 i1 = min(i0 + 1, u_volume_size - 1);
    float c000 = signed_texel(ivec3(i0.x, i0.y, i0.z));
    float c100 = signed_texel(ivec3(i1.x, i0.y, i0.z));
    float c010 = signed_texel(ivec3(i0.x, i1.y, i0.z));
    float c110 = signed_texel(ivec3(i1.x, i1.y, i0.z));
    float c001 = signed_texel(ivec3(i0.x, i0.y, i1.z));
    float c101 = signed_texel(ivec3(i1.x, i0.y, i1.z));
    float c011 = signed_texel(ivec3(i0.x, i1.y, i1.z));
    float c111 = signed_texel(ivec3(i1.x, i1.y, i1.z));
    // the interpolant is a convex combination of the corners
    float corners = max(max(max(c000, c100), max(c010, c110)), max(max(c001, c101), max(c011, c111)));
    if (corners <= best) {
        return best;
    }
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
// not exceed it is not evaluated).  It takes at most one iteration per
// plane crossed and one more: nx + ny + nz + 1 (6145 for 2048^3, within the
// driver's loop limit: lib/common.glsl).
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
    int budget = u_volume_size.x + u_volume_size.y + u_volume_size.z + 1;
    for (int k = 0; k < budget && t < span; ++k) {
        float t_b = min(min(min(t_next.x, t_next.y), t_next.z), span);
        if (t_b > t) {  // several planes crossed at one point leave no segment between them
            best = segment_extreme(x_begin + t * dx, x_begin + t_b * dx, best);
        }
        bvec3 crossed = lessThanEqual(t_next, vec3(t_b));
        next = mix(next, next + toward, crossed);
        vec3 t_after = mix((next - y) * inv_dx, vec3(WALK_NONE),
                           bvec3(uvec3(lessThan(next, vec3(0.0))) | uvec3(greaterThan(next, plane_last))));
        t_next = mix(t_next, t_after, crossed);
        t = t_b;
    }
    return EXTREME_SIGN * best;
}

#endif
