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
// piece for itself, as the h rule does.  Each pixel marches four rules, one
// per component of a vec4: step 2h phases 0 and 1, and step 4h phases
// coarse_pair and coarse_pair + 2, the pair alternating from pixel to pixel
// (coarse_pair_of); the two step-4h pairs give the observed order
// (glvol/error_estimate.py).  Twin: glvol/reference/lib/coarse.py.

int coarse_n_first;
int coarse_n_last;
float coarse_dt_first;  // length of piece n_first (cut to the interval)
float coarse_dt_last;
int coarse_pair;        // this pixel's step-4h rules: phases coarse_pair and coarse_pair + 2
ivec4 coarse_periods;   // (2, 2, 4, 4)
ivec4 coarse_phases;    // (0, 1, coarse_pair, coarse_pair + 2)
bvec4 coarse_none;      // the rule has no sample on this ray

// The step-4h pair of a pixel: 0 or 1 in a checkerboard, counted from the lower left (GL's window coordinates).
int coarse_pair_of(vec2 frag) {
    ivec2 pixel = ivec2(frag);
    return (pixel.x + pixel.y) & 1;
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
    coarse_pair = coarse_pair_of(gl_FragCoord.xy);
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
    coarse_periods = ivec4(2, 2, 4, 4);
    coarse_phases = ivec4(0, 1, coarse_pair, coarse_pair + 2);
    ivec4 first = ivec4(n_first) + ((coarse_phases - ivec4(n_first)) & (coarse_periods - 1));
    coarse_none = greaterThan(first, ivec4(n_last));
}

// The rules piece n samples.
bvec4 coarse_members(int n) {
    return equal(ivec4(n) & (coarse_periods - 1), coarse_phases);
}

// The cells of piece n (of length dt) in the four rules, in steps, 0 where
// it is no sample of the rule.  A sample's cell reaches P/2 - 1/2 pieces to
// either side, or, within P pieces of an end, every piece up to that end
// (the end piece cut to the interval).
vec4 coarse_cells(int n, float dt) {
    vec4 period = vec4(coarse_periods);
    vec4 half_reach = 0.5 * period - 0.5;
    float before = float(n - coarse_n_first);  // pieces before n
    float after = float(coarse_n_last - n);
    vec4 left = mix(half_reach, vec4(max(before - 1.0 + coarse_dt_first * u_inv_step, 0.0)),
                    lessThan(vec4(before), period));
    vec4 right = mix(half_reach, vec4(max(after - 1.0 + coarse_dt_last * u_inv_step, 0.0)),
                     lessThan(vec4(after), period));
    float own = dt * u_inv_step;
    vec4 cells = mix(vec4(0.0), left + own + right, coarse_members(n));
    return mix(cells, vec4(own), coarse_none);
}

// Which component holds rule `rule` (0, 1: step 2h phases 0, 1; 2..5: step
// 4h phases 0..3), or -1 for a step-4h rule this pixel does not march.
int coarse_slot(int rule) {
    if (rule < 2) {
        return rule;
    }
    int phase = rule - 2;
    return phase == coarse_pair ? 2 : (phase == coarse_pair + 2 ? 3 : -1);
}

#endif
