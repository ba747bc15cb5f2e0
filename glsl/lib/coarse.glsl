#ifndef GLVOL_LIB_COARSE
#define GLVOL_LIB_COARSE
// AOV "error": coarser rules marched alongside the step-h one, from the same
// samples (docs/accuracy.md, "Per-pixel error estimate").  The h pieces of a
// ray are n_first..n_last.  A rule of period P (2: step 2h, 4: step 4h) and
// phase r samples the pieces n with n % P == r; each sample counts for a
// cell: itself, the pieces nearer to it than to the rule's next sample on
// either side, half of a piece halfway between, and every piece beyond the
// rule's first (last) sample.  So each rule covers the interval once.  A
// rule with no sample on a ray (a ray of fewer than P pieces) counts each
// piece for itself, as the h rule does.  The rules marched: step 2h phases
// 0 and 1 on every pixel, step 4h phases 0..3 (their differences give the
// observed order, glvol/error_estimate.py) on the pixels of one
// ERROR_ORDER_TILE-square tile in four (coarse_order_pixel), which keeps
// the branch the same within a tile.  Twin: glvol/reference/lib/coarse.py.

int coarse_n_first;
int coarse_n_last;
float coarse_dt_first;  // length of piece n_first (cut to the interval)
float coarse_dt_last;
bool coarse_order_pixel;  // this pixel marches the step-4h rules

// One ERROR_ORDER_TILE-square tile in four, counted from the lower left (GL's window coordinates).
bool coarse_order_tile(vec2 frag) {
    ivec2 tile = ivec2(frag) / ERROR_ORDER_TILE;
    return ((tile.x | tile.y) & 1) == 0;
}

// Length of piece n cut to [s_begin, s_end] (march_piece's expressions, so its float32 length).
float coarse_cut_length(int n, float s_begin, float s_end, float grid) {
    float a = grid + float(n) * u_step;
    return min(a + u_step, s_end) - max(a, s_begin);
}

// The ray's pieces n_first..n_last of the grid, cut to [s_begin, s_end].  An
// end piece that march_piece drops (PIECE_EPSILON) is no piece of the
// coarser rules either; then the ray's end pieces are one further in.
void coarse_begin(int n_first, int n_last, float s_begin, float s_end, float grid) {
    coarse_order_pixel = coarse_order_tile(gl_FragCoord.xy);
    if (n_first < n_last && coarse_cut_length(n_first, s_begin, s_end, grid) <= PIECE_EPSILON * u_step) {
        ++n_first;
    }
    if (n_first < n_last && coarse_cut_length(n_last, s_begin, s_end, grid) <= PIECE_EPSILON * u_step) {
        --n_last;
    }
    coarse_n_first = n_first;
    coarse_n_last = n_last;
    coarse_dt_first = coarse_cut_length(n_first, s_begin, s_end, grid);
    coarse_dt_last = coarse_cut_length(n_last, s_begin, s_end, grid);
}

// Total length of pieces a..b (within n_first..n_last), world units.
float coarse_range(int a, int b) {
    if (a > b) {
        return 0.0;
    }
    float length = float(b - a + 1) * u_step;
    if (a == coarse_n_first) {
        length -= u_step - coarse_dt_first;
    }
    if (b == coarse_n_last && b != coarse_n_first) {
        length -= u_step - coarse_dt_last;
    }
    return length;
}

// Cell of the rule of period P sampled at piece n, world units.
float coarse_cell(int n, int period) {
    int half_period = period / 2;
    float cell = coarse_range(n, n);
    if (n - period < coarse_n_first) {
        cell += coarse_range(coarse_n_first, n - 1);
    } else {
        cell += coarse_range(n - half_period + 1, n - 1) + 0.5 * coarse_range(n - half_period, n - half_period);
    }
    if (n + period > coarse_n_last) {
        cell += coarse_range(n + 1, coarse_n_last);
    } else {
        cell += coarse_range(n + 1, n + half_period - 1) + 0.5 * coarse_range(n + half_period, n + half_period);
    }
    return cell;
}

// Piece n (of length dt) in the rule of period P, phase r: its cell in steps
// dt, 0 if it is not a sample of the rule.
float coarse_member(int n, float dt, int period, int r) {
    int first = coarse_n_first + ((r - coarse_n_first) & (period - 1));
    if (first > coarse_n_last) {
        return dt * u_inv_step;
    }
    return (n & (period - 1)) == r ? coarse_cell(n, period) * u_inv_step : 0.0;
}

// Whether piece n is 4 or more pieces from either end of the ray: then it
// is whole, a sample of the rules of phases n % 2 and n % 4 only, with
// cells of exactly 2 and 4 steps, and every rule has samples.
bool coarse_interior(int n) {
    return n - coarse_n_first >= 4 && coarse_n_last - n >= 4;
}

// The cells of piece n in the rules of step 2h (phases 0, 1) and of step 4h (phases 0..3).
void coarse_rules(int n, float dt, out vec2 cells2, out vec4 cells4) {
    cells2 = vec2(coarse_member(n, dt, 2, 0), coarse_member(n, dt, 2, 1));
    cells4 = vec4(coarse_member(n, dt, 4, 0), coarse_member(n, dt, 4, 1), coarse_member(n, dt, 4, 2),
                  coarse_member(n, dt, 4, 3));
}

#endif
