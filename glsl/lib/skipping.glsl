#ifndef GLVOL_LIB_SKIPPING
#define GLVOL_LIB_SKIPPING
// Empty-space skipping: march_skipping() marches only the grid pieces that
// overlap occupied bricks.  Included by raycast.frag after march_pieces().
// Twin: glvol/skipping.py (where the occupancy and its structures come from).
//
// The three kinds only differ in how they find the occupied intervals
// [a, b] along the ray (in increasing order): proxy (one interval per pixel
// from rasterized faces), hierarchy (a walk through the pyramid in the ray
// loop), segments (per-pixel lists from rasterized boxes).  Each interval
// becomes a range of *piece indices* of the ray's global grid; touching or
// overlapping ranges merge, so no piece is marched twice and every marched
// piece is exactly the piece "none" marches: same midpoint, same length,
// same partial flag.  Skipping changes speed, never the image.
//
// A skipped piece lies wholly outside the occupied intervals, so its
// midpoint lies in an empty brick (the bricks' one-voxel apron leaves half a
// voxel of slack for float error), where the sample cannot change the
// result (glvol/skipping.py explains why, per mode).

#if MODE == MODE_ISO
// Iso detects a crossing between consecutive samples: keep one more piece on
// each side of an interval so the sample pair around every crossing is the
// one "none" sees.
const int SKIP_PAD = 1;
#else
const int SKIP_PAD = 0;
#endif

// A pending range of piece indices lo..hi, marched when a gap follows it
// (or when run_flush asks); pieces up to done are marched already.
struct Run {
    int lo;
    int hi;
    bool open;
    int done;
};

void run_begin(out Run run) {
    run.lo = 0;
    run.hi = -1;
    run.open = false;
    run.done = -2147483647;
}

// Add the occupied interval [a, b] (not before the previous one); true if
// the mode asked to stop.  s_begin, s_end: the ray's whole interval.
bool run_add(inout Run run, float a, float b, Ray ray, float s_begin, float s_end, float grid,
             inout ModeState state, inout int steps) {
    a = max(a, s_begin);
    b = min(b, s_end);
    if (b < a) {
        return false;
    }
    int lo = int(floor((a - grid) * u_inv_step)) - SKIP_PAD;
    int hi = max(int(ceil((b - grid) * u_inv_step)) - 1, lo + SKIP_PAD) + SKIP_PAD;
    lo = max(lo, run.done + 1);
    if (hi < lo) {
        return false;
    }
    if (run.open && lo <= run.hi + 1) {
        run.hi = max(run.hi, hi);
        return false;
    }
    bool stop = run.open && march_pieces(ray, s_begin, s_end, grid, run.lo, run.hi, state, steps);
    run.lo = lo;
    run.hi = hi;
    run.open = true;
    return stop;
}

// March the pending range now (the mode state then counts its samples);
// true if the mode asked to stop.
bool run_flush(inout Run run, Ray ray, float s_begin, float s_end, float grid, inout ModeState state,
               inout int steps) {
    if (!run.open) {
        return false;
    }
    run.open = false;
    run.done = run.hi;
    return march_pieces(ray, s_begin, s_end, grid, run.lo, run.hi, state, steps);
}

bool run_end(Run run, Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
    return run.open && march_pieces(ray, s_begin, s_end, grid, run.lo, run.hi, state, steps);
}

#if VALUE_SKIPPING
// MIP / MinIP by value in the proxy and segment lists (glvol/skipping.py:
// value_floor, value_occupancy).  u_value_floor: a value no sample of the
// volume is below (mip), exactly; -inf (MinIP: +inf) where there is none.
// The bricks whose every sample equals it are left out of the occupancy,
// and the running extreme of a ray that has a sample starts there, as if it
// had sampled them: the maximum of the rest is the maximum of all.  Depth
// output is not compiled with it (the first sample reaching the maximum may
// lie in a skipped brick).
uniform float u_value_floor;

#if MODE == MODE_MIP
#define VALUE_EXTREME(a, b) max((a), (b))
#else
#define VALUE_EXTREME(a, b) min((a), (b))
#endif

// The running extreme starts at the floor where "none" takes a sample: a
// ray of three pieces or more samples its whole piece n_first + 1; a shorter
// one, where one of its end pieces is thick enough (march_piece).  No march
// of its own for the short rays: llvmpipe would run its code for every block.
void value_floor_begin(inout ModeState state, float s_begin, float s_end, float grid) {
    int n_first = int(floor((s_begin - grid) * u_inv_step));
    int n_last = int(ceil((s_end - grid) * u_inv_step)) - 1;
    float sa;
    float sb;
    bool sampled = n_last - n_first >= 2 || partial_piece(n_first, s_begin, s_end, grid, sa, sb)
                   || partial_piece(n_last, s_begin, s_end, grid, sa, sb);
    state.value = sampled ? VALUE_EXTREME(state.value, u_value_floor) : state.value;
}

// The seeded march (glvol/skipping.py: value_brick_bounds).  Per brick the
// signed bound of its samples (mip: the largest value, minip: minus the
// smallest), -inf where the occupancy leaves the brick out; a brick whose
// bound is <= the signed running extreme cannot replace it.  The running
// extreme is only as large as what the ray has met, so the ray first marches
// the brick of the largest bound along it (real pieces of its grid: the
// extreme of those and of the rest is the extreme of all), then the bricks
// whose bound beats the extreme that left.  The image unit is the
// hierarchy's (never compiled together).
layout(r32f, binding = HIERARCHY_BOUND_IMAGE_UNIT) readonly uniform image3D u_brick_bound;
uniform ivec3 u_grid_size;         // bricks per axis of the bound image
uniform vec3 u_brick_scale;        // texture coordinate -> brick coordinate (n / B)
uniform float u_skip_epsilon;      // world units: nudge into the next brick
#if MODE == MODE_MIP
const float VALUE_SIGN = 1.0;
#else
const float VALUE_SIGN = -1.0;
#endif

// A walk through the bricks a ray crosses, from s to s_end.  The uniforms
// its steps need are copied in once: llvmpipe reads a uniform by a per-lane
// gather, and inside a loop it re-reads it every iteration (lib/volume.glsl:
// volume_begin).
struct BrickWalk {
    vec3 q0;       // brick coordinates at s = 0
    vec3 qd;       // per unit s
    vec3 inv_qd;
    vec3 upper;    // which face of a brick the ray leaves by
    float s;
    float s_end;
    float epsilon;    // u_skip_epsilon
    ivec3 last_cell;  // u_grid_size - 1
};

void brick_walk_begin(out BrickWalk walk, Ray ray, float a, float b) {
    walk.q0 = to_texcoord(ray.origin) * u_brick_scale;
    walk.qd = ray.dir * u_inv_extent * u_brick_scale;
    walk.inv_qd = vec3(walk.qd.x != 0.0 ? 1.0 / walk.qd.x : BIG, walk.qd.y != 0.0 ? 1.0 / walk.qd.y : BIG,
                       walk.qd.z != 0.0 ? 1.0 / walk.qd.z : BIG);
    walk.upper = step(0.0, walk.qd);
    walk.s = a;
    walk.s_end = b;
    walk.epsilon = u_skip_epsilon;
    walk.last_cell = u_grid_size - 1;
}

// The next brick: its interval [s_in, s_out] along the ray and its signed
// bound; false when the walk is past s_end.
bool brick_walk_next(inout BrickWalk walk, out float s_in, out float s_out, out float bound) {
    if (walk.s >= walk.s_end) {
        return false;
    }
    vec3 q = walk.q0 + (walk.s + walk.epsilon) * walk.qd;
    ivec3 cell = clamp(ivec3(floor(q)), ivec3(0), walk.last_cell);
    bound = imageLoad(u_brick_bound, cell).r;
    vec3 t = (vec3(cell) + walk.upper - walk.q0) * walk.inv_qd;
    s_in = walk.s;
    walk.s = max(min(min(t.x, t.y), t.z), walk.s + walk.epsilon);
    s_out = min(walk.s, walk.s_end);
    return true;
}

// Piece indices lo..hi of the grid that overlap [a, b] (run_add's);
// inv_step: u_inv_step, read once by the caller.
ivec2 value_pieces(float a, float b, float grid, float inv_step) {
    return ivec2(int(floor((a - grid) * inv_step)), int(ceil((b - grid) * inv_step)) - 1);
}

// Up to VALUE_RANGES ranges of whole pieces, in increasing order, to march
// in one flat loop (llvmpipe runs every branch of a loop body for all its
// lanes, so the loop body is one sample and a few selects).  A range that
// does not fit extends the last one over the gap: more pieces, never fewer.
const int VALUE_RANGES = 4;
struct ValueRanges {
    ivec4 lo;
    ivec4 hi;
    int count;
};

// v[i] and v with v[i] = x, as selects (a dynamic index into a vector
// became memory accesses per lane on llvmpipe).
int value_at(ivec4 v, int i) {
    return i == 0 ? v.x : (i == 1 ? v.y : (i == 2 ? v.z : v.w));
}

ivec4 value_with(ivec4 v, int i, int x) {
    return ivec4(i == 0 ? x : v.x, i == 1 ? x : v.y, i == 2 ? x : v.z, i == 3 ? x : v.w);
}

void value_range_add(inout ValueRanges r, int lo, int hi) {
    if (lo > hi) {
        return;
    }
    int last = max(r.count - 1, 0);
    int last_hi = value_at(r.hi, last);
    if (r.count > 0 && (lo <= last_hi + 1 || r.count == VALUE_RANGES)) {
        r.hi = value_with(r.hi, last, max(last_hi, hi));
    } else {
        r.lo = value_with(r.lo, r.count, lo);
        r.hi = value_with(r.hi, r.count, hi);
        ++r.count;
    }
}

#if VALUE_LISTS
// The seeded march by per-tile lists (glvol/tile_lists.py), read from one
// rgba32ui image of VALUE_LIST_WIDTH texels a row, texel k at (k % width,
// k / width): texel t (t = the tile, VALUE_TILE² pixels, row-major from the
// bottom-left) holds the tile's first and end texel of entries; an entry is
// the brick's cell (x | y << b | z << 2b, b = VALUE_CELL_BITS), its bound's
// bits and the offsets below it of its halves' bounds along x, y and z
// (tile_lists.half_offsets).  A tile's entries are the bricks whose box its
// rays may cross, in decreasing order of bound; a tile whose list would be
// longer than VALUE_LIST_LIMIT has one entry,
// VALUE_LIST_ALL: every piece.  An image, not a storage buffer: llvmpipe
// gathers an image's texels for all lanes at once, a buffer's lane by lane
// (docs/skipping.md: what that saves).
layout(rgba32ui, binding = VALUE_LISTS_IMAGE_UNIT) readonly uniform uimage2D u_value_lists;
uniform int u_tiles_x;  // tiles per image row

uvec4 value_list_texel(int k) {
    const uint width = uint(VALUE_LIST_WIDTH);  // a power of two: a mask and a shift
    return imageLoad(u_value_lists, ivec2(uint(k) % width, uint(k) / width));
}

// Up to VALUE_RANGES ranges of whole pieces lo..hi of one round, a queue
// the flat loop reads from its front: pushed at the front, each taken from
// there (the last pushed first: their order does not change what a round
// marches); no dynamic index, which costs selects on every switch.
#if LONG_RAYS
struct ListRanges {  // a ray may take more pieces than 16 bits count: the ends as they are
    ivec4 lo;
    ivec4 hi;
};

ListRanges list_ranges_empty() {
    return ListRanges(ivec4(0), ivec4(0));
}

void list_ranges_push(inout ListRanges r, int lo, int hi, int n_first) {
    r.lo = ivec4(lo, r.lo.xyz);
    r.hi = ivec4(hi, r.hi.xyz);
}

ivec2 list_ranges_front(ListRanges r, int n_first) {
    return ivec2(r.lo.x, r.hi.x);
}

void list_ranges_pop(inout ListRanges r) {
    r.lo = r.lo.yzww;
    r.hi = r.hi.yzww;
}
#else
// A ray takes fewer than 2^16 pieces (glvol/limits.py: else LONG_RAYS), so
// a range's ends are offsets from its first piece, one word: four registers
// fewer in the flat loop (docs/skipping.md: what that saves).
struct ListRanges {
    ivec4 ends;  // (lo - n_first) | (hi - n_first) << 16
};

ListRanges list_ranges_empty() {
    return ListRanges(ivec4(0));  // pieces n_first..n_first, never read while count is 0
}

void list_ranges_push(inout ListRanges r, int lo, int hi, int n_first) {
    r.ends = ivec4((lo - n_first) | ((hi - n_first) << 16), r.ends.xyz);
}

ivec2 list_ranges_front(ListRanges r, int n_first) {
    return ivec2(n_first + (r.ends.x & 0xFFFF), n_first + int(uint(r.ends.x) >> 16u));
}

void list_ranges_pop(inout ListRanges r) {
    r.ends = r.ends.yzww;
}
#endif

// x's bits as an int, monotonic in its value (tile_lists.ordered_bits).
int ordered_bits(float x) {
    int i = floatBitsToInt(x);
    return i >= 0 ? i : i ^ 0x7FFFFFFF;
}

// Cut [s_in, s_out) (a brick's part of the ray) where it crosses the brick's
// mid-plane across one axis, at `crossing`: the half the ray meets first, or
// last, goes if its offset below the brick's bound (tile_lists.half_offsets)
// is at least `beaten`, the offset at which a half can no longer beat the
// extreme.  `up`: the ray meets the lower half first, or runs parallel to the
// plane; its crossing then lies beyond the part on the side of the half the
// ray lies in.
void split_cut(float crossing, bool up, int lower, int upper, int beaten, inout float s_in, inout float s_out) {
    float at = min(max(crossing, s_in), s_out);
    float cut_in = (up ? lower : upper) >= beaten ? at : s_in;
    s_out = (up ? upper : lower) >= beaten ? at : s_out;
    s_in = cut_in;
}

// The pieces of [a, b] (a ray whose whole interval is [s_begin, s_end])
// that could replace the running extreme, by lists.  In rounds: collect up to
// VALUE_RANGES of the next bricks of the pixel's list that the ray crosses
// (the pieces whose midpoint lies in its slab interval: each piece in one
// brick's), less the halves that cannot beat the extreme, march them in one
// flat loop, and stop at the first bound that does not beat it: the bounds
// decrease along the list.  The two end pieces (partial) go by the bound of
// the listed brick whose interval holds their sample point (none before the
// stop: then no brick that could), in a round of their own once the list is
// done.  llvmpipe runs every statement for every block of lanes that reaches
// it, masked or not, but leaves a loop once no lane goes on: so the end
// pieces are no code of their own but a last round that only the blocks
// needing them run.  [a, b] lies within [s_begin, s_end].
bool value_march_lists(Ray ray, float a, float b, float s_begin, float s_end, float grid, inout ModeState state,
                       inout int steps) {
    vec3 q0 = to_texcoord(ray.origin) * u_brick_scale;  // brick coordinates at s = 0
    vec3 qd = ray.dir * u_inv_extent * u_brick_scale;
    vec3 inv_qd = vec3(qd.x != 0.0 ? 1.0 / qd.x : BIG, qd.y != 0.0 ? 1.0 / qd.y : BIG,
                       qd.z != 0.0 ? 1.0 / qd.z : BIG);
    vec3 to_mid = 0.5 * inv_qd;  // from a brick's lower face to its mid-plane
    bvec3 up = greaterThan(inv_qd, vec3(0.0));
    float inv_step = u_inv_step;
    int n_first = int(floor((s_begin - grid) * inv_step));
    int n_last = int(ceil((s_end - grid) * inv_step)) - 1;
    vec3 tc_first = to_texcoord(ray.origin + (grid + 0.5 * u_step) * ray.dir);  // march_pieces' expressions
    vec3 tc_step = ray.dir * (u_step * u_inv_extent);
    // the end pieces as march_piece takes them: their ends, whether they are
    // sampled, their sample points; and the bound of the brick whose interval
    // holds each (-inf until the list meets it)
    float sa_first, sb_first, sa_last, sb_last;
    bool sampled_first = partial_piece(n_first, s_begin, s_end, grid, sa_first, sb_first);
    bool sampled_last = partial_piece(n_last, s_begin, s_end, grid, sa_last, sb_last) && n_last != n_first;
    float mid_first = 0.5 * (sa_first + sb_first);
    float mid_last = 0.5 * (sa_last + sb_last);
    vec3 tc_end_first = to_texcoord(ray.origin + mid_first * ray.dir);
    vec3 tc_end_last = to_texcoord(ray.origin + mid_last * ray.dir);
    const float NO_BOUND = uintBitsToFloat(0xFF800000u);  // -inf: below every running extreme
    float bound_first = NO_BOUND;
    float bound_last = NO_BOUND;
    ivec2 tile = ivec2(gl_FragCoord.xy) / VALUE_TILE;
    uvec4 span = value_list_texel(tile.y * u_tiles_x + tile.x);
    int i = int(span.x);
    int end = int(span.y);
    float running = VALUE_SIGN * state.value;
    int running_bits = ordered_bits(running);
    // A ray without a floor (running -inf) marches the largest bound alone
    // first, whose extreme then skips most of the rest; from a floor, rounds
    // of VALUE_RANGES from the start are faster (docs/skipping.md).
    int round_ranges = running == NO_BOUND ? 1 : VALUE_RANGES;
    bool ends = false;  // this round marches the end pieces (the list is done)
    bool ends_done = false;
    bool end_first = false;
    bool end_last = false;
    while (i < end || ends) {
        ListRanges ranges = list_ranges_empty();
        int count = 0;
        if (ends) {
            if (end_first) {
                list_ranges_push(ranges, n_first, n_first, n_first);
                ++count;
            }
            if (end_last) {
                list_ranges_push(ranges, n_last, n_last, n_first);
                ++count;
            }
            ends = false;
            ends_done = true;
        }
        while (i < end && count < round_ranges) {
            uvec4 entry = value_list_texel(i);
            float bound = uintBitsToFloat(entry.y);
            ++i;
            if (bound <= running) {
                i = end;  // and every later bound
                break;
            }
            float s_in = a;
            float s_out = b;
            if (entry.x != VALUE_LIST_ALL) {
                const uint bits = uint(VALUE_CELL_BITS);
                vec3 cell = vec3(ivec3(uvec3(entry.x, entry.x >> bits, entry.x >> 2u * bits) & ((1u << bits) - 1u)));
                vec3 t0 = (cell - q0) * inv_qd;
                vec3 t1 = (cell + 1.0 - q0) * inv_qd;
                vec3 enter = min(t0, t1);
                vec3 leave = max(t0, t1);
                // within [a, b]: a missed brick's ends may lie anywhere (a ray parallel to
                // an axis: +-3e38), beyond what the pieces' int conversion holds; in [a, b]
                // they stay in the wrong order, and the cuts keep them so
                s_in = min(max(max(enter.x, enter.y), max(enter.z, a)), b);
                s_out = max(min(min(leave.x, leave.y), min(leave.z, b)), a);
                // a half goes where its offset reaches the bits between the bound and
                // the extreme, in steps of 2^HALF_OFFSET_SHIFT rounded up (in uint: the
                // difference may exceed 2^31; bound > running, so it is >= 1), or where
                // it is at most the floor (the largest offset)
                uint above = uint(ordered_bits(bound)) - uint(running_bits);
                int beaten = int(((above - 1u) >> uint(HALF_OFFSET_SHIFT)) + 1u);
                beaten = min(beaten, (1 << HALF_OFFSET_BITS) - 1);
                const uint mask = (1u << uint(HALF_OFFSET_BITS)) - 1u;
                const uint b1 = uint(HALF_OFFSET_BITS);
                const uint b2 = 2u * uint(HALF_OFFSET_BITS);
                split_cut(t0.x + to_mid.x, up.x, int(entry.z & mask), int((entry.z >> b1) & mask), beaten, s_in, s_out);
                split_cut(t0.y + to_mid.y, up.y, int(entry.z >> b2), int(entry.w & mask), beaten, s_in, s_out);
                split_cut(t0.z + to_mid.z, up.z, int((entry.w >> b1) & mask), int(entry.w >> b2), beaten, s_in, s_out);
            }
            bound_first = s_in <= mid_first && mid_first < s_out ? bound : bound_first;
            bound_last = s_in <= mid_last && mid_last < s_out ? bound : bound_last;
            // the pieces whose midpoint lies in [s_in, s_out): two bricks that share a face
            // compute its crossing by the same expression, so each piece goes to one brick
            int n_lo = max(int(ceil((s_in - grid) * inv_step - 0.5)), n_first + 1);
            int n_hi = min(int(ceil((s_out - grid) * inv_step - 0.5)) - 1, n_last - 1);
            if (n_lo <= n_hi) {
                list_ranges_push(ranges, n_lo, n_hi, n_first);
                ++count;
            }
        }
        int k = 0;
        ivec2 range = list_ranges_front(ranges, n_first);
        int n = range.x;
        int n_hi = range.y;
        // a whole piece as march_whole_piece samples it, an end piece as march_piece
        MARCH_LOOP(k < count,
                   bool at_first = n == n_first;
                   bool at_last = n == n_last;
                   vec3 tc = at_first ? tc_end_first : (at_last ? tc_end_last : tc_first + float(n) * tc_step);
                   float sa = at_first ? sa_first : (at_last ? sa_last : grid + float(n) * u_step);
                   float dt = at_first ? sb_first - sa_first : (at_last ? sb_last - sa_last : u_step);
                   float value = sample_volume(tc);
                   steps += 1;
                   mode_step(state, value, tc, ray, sa, dt, at_first || at_last);
                   ++n;
                   if (n > n_hi) {
                       ++k;
                       list_ranges_pop(ranges);
                       range = list_ranges_front(ranges, n_first);
                       n = range.x;
                       n_hi = range.y;
                   })
        running = VALUE_SIGN * state.value;
        running_bits = ordered_bits(running);
        round_ranges = VALUE_RANGES;
        end_first = sampled_first && bound_first > running;
        end_last = sampled_last && bound_last > running;
        ends = i >= end && !ends_done && (end_first || end_last);
    }
    return false;
}
#else
// The pieces of [a, b] (the occupied interval of a ray whose whole
// interval is [s_begin, s_end]) that could replace the running extreme, by
// walks: the seed brick's first, then every piece of a brick whose bound beats the
// extreme the seed left, each piece once.  [a, b] lies within [s_begin, s_end].
bool value_march_walks(Ray ray, float a, float b, float s_begin, float s_end, float grid, inout ModeState state,
                       inout int steps) {
    BrickWalk walk;
    brick_walk_begin(walk, ray, a, b);
    const float NO_BOUND = uintBitsToFloat(0xFF800000u);  // -inf
    float best = NO_BOUND;
    float seed_a = a;
    float seed_b = a;
    float s_in;
    float s_out;
    float bound;
    float second = NO_BOUND;  // the largest bound of the other bricks
    float start = VALUE_SIGN * state.value;
    float hull_a = b;  // the bricks that could replace the extreme lie in [hull_a, hull_b]
    float hull_b = a;
    while (brick_walk_next(walk, s_in, s_out, bound)) {
        second = max(second, min(bound, best));
        if (bound > best) {
            best = bound;
            seed_a = s_in;
            seed_b = s_out;
        }
        if (bound > start) {
            hull_a = min(hull_a, s_in);
            hull_b = s_out;
        }
    }
    if (best <= VALUE_SIGN * state.value || best == NO_BOUND) {
        return false;  // no brick along the ray can replace the extreme
    }
    float inv_step = u_inv_step;
    ivec2 seed = value_pieces(seed_a, seed_b, grid, inv_step);
    march_pieces(ray, s_begin, s_end, grid, seed.x, seed.y, state, steps);
    float running = VALUE_SIGN * state.value;
    if (second <= running) {
        return false;  // no other brick can replace it
    }
    // The pieces left to march: whole ones in ranges, the two cut ones apart.
    int n_first = int(floor((s_begin - grid) * inv_step));
    int n_last = int(ceil((s_end - grid) * inv_step)) - 1;
    ValueRanges ranges;
    ranges.lo = ivec4(0);
    ranges.hi = ivec4(-1);
    ranges.count = 0;
    bool first_piece = false;
    bool last_piece = false;
    brick_walk_begin(walk, ray, hull_a, hull_b);
    while (brick_walk_next(walk, s_in, s_out, bound)) {
        if (bound > running) {
            ivec2 p = value_pieces(s_in, s_out, grid, inv_step);
            first_piece = first_piece || (p.x <= n_first && n_first < seed.x);
            last_piece = last_piece || (p.y >= n_last && n_last > seed.y);
            // Walk steps are disjoint intervals, so a brick's pieces lie before the
            // seed's or after them (sharing at most one piece with them).
            bool after = p.x >= seed.x;
            value_range_add(ranges, after ? max(p.x, seed.y + 1) : max(p.x, n_first + 1),
                            after ? min(p.y, n_last - 1) : min(p.y, seed.x - 1));
        }
    }
    if (first_piece) {
        march_piece(ray, n_first, s_begin, s_end, grid, true, state, steps);
    }
    vec3 tc_first = to_texcoord(ray.origin + (grid + 0.5 * u_step) * ray.dir);  // march_pieces' expressions
    vec3 tc_step = ray.dir * (u_step * u_inv_extent);
    int k = 0;
    int n = ranges.lo.x;
    int n_hi = ranges.hi.x;
    MARCH_LOOP(k < ranges.count,
               march_whole_piece(ray, n, grid, tc_first, tc_step, state, steps);
               ++n;
               if (n > n_hi) { ++k; n = value_at(ranges.lo, k); n_hi = value_at(ranges.hi, k); })
    if (last_piece) {
        march_piece(ray, n_last, s_begin, s_end, grid, true, state, steps);
    }
    return false;
}
#endif  // VALUE_LISTS

// March the pieces of [a, b] within [s_begin, s_end] that could replace the
// running extreme: by the pixel's tile list (VALUE_LISTS) or by brick walks.
bool value_march(Ray ray, float a, float b, float s_begin, float s_end, float grid, inout ModeState state,
                 inout int steps) {
    a = max(a, s_begin);
    b = min(b, s_end);
    if (b < a) {
        return false;
    }
#if VALUE_LISTS
    return value_march_lists(ray, a, b, s_begin, s_end, grid, state, steps);
#else
    return value_march_walks(ray, a, b, s_begin, s_end, grid, state, steps);
#endif
}
#endif

#if SKIPPING == SKIPPING_PROXY
// Per pixel (first entry, first exit, -last exit) of the occupied set's
// boundary faces, BIG where none (proxy.frag).  An exit before any entry
// means the ray starts inside the occupied set.  The faces are grown against
// tie rules, so near an edge between two occupied bricks a grown entry can
// come first although the ray starts inside: u_start_occupied (1 where the
// eye lies in, or within the growth of, an occupied brick) says so instead.
layout(binding = PROXY_UNIT) uniform sampler2D u_proxy;
uniform int u_start_occupied;

bool march_skipping(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
#if VALUE_SKIPPING
    value_floor_begin(state, s_begin, s_end, grid);
#endif
    vec4 c = texelFetch(u_proxy, ivec2(gl_FragCoord.xy), 0);
    const float NONE = 0.5 * BIG;
    if (c.r >= NONE && c.g >= NONE) {
        return false;
    }
    float a = (c.g < c.r || u_start_occupied != 0) ? s_begin : c.r;
    float b = c.b >= NONE ? s_end : -c.b;
#if VALUE_SKIPPING
    return value_march(ray, a, b, s_begin, s_end, grid, state, steps);
#endif
    Run run;
    run_begin(run);
    if (run_add(run, a, b, ray, s_begin, s_end, grid, state, steps)) {
        return true;
    }
    return run_end(run, ray, s_begin, s_end, grid, state, steps);
}
#elif SKIPPING == SKIPPING_HIERARCHY
#include "lib/hierarchy.glsl"
#elif SKIPPING == SKIPPING_SEGMENTS
#include "lib/segments.glsl"
#else
#error "unknown SKIPPING"
#endif

#endif
