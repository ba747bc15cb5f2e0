#ifndef GLVOL_LIB_LIGHT_PATH
#define GLVOL_LIB_LIGHT_PATH
// Transmittance along a short secondary ray p + s * dir, s in [s0, s1]
// (shadow rays, occlusion rays): the pieces of a grid s = n * piece anchored
// at p, each sampled at its midpoint, their opacities multiplied.  The TF
// table's alpha is for a full camera step; a piece of another length gets
// the same opacity correction as dvr.
// Twin: glvol/reference/lib/light_path.py:light_path_transmittance.

// Opacity of piece n of that grid, cut to [s0, s1].
float light_piece_opacity(vec3 p, vec3 dir, float s0, float s1, float piece, int n, bool cut) {
    float sa = max(float(n) * piece, s0);
    float sb = min(float(n + 1) * piece, s1);
    float dt = sb - sa;
    if (dt <= PIECE_EPSILON * piece) {
        return 0.0;
    }
    float alpha = tf_lookup(sample_volume(to_texcoord(p + (0.5 * (sa + sb)) * dir))).a;
#if OPACITY_CORRECTION
    bool full_step = piece == u_step && !cut;
    if (!full_step && alpha < 1.0) {
        alpha = 1.0 - pow(1.0 - alpha, dt * u_inv_step);
    }
#endif
    return alpha;
}

// T -= T * alpha with Kahan compensation: a long ray's pieces take ~3 ulps
// each off T near 1, and plain float32 rounds them the same way every time
// (T *= 1 - alpha as well: 2.5 % of the optical depth at 160 000 pieces).
void light_piece_composite(inout float transmittance, inout float carry, float alpha) {
    precise float y = -(transmittance * alpha) - carry;
    precise float t = transmittance + y;
    carry = (t - transmittance) - y;
    transmittance = t;
}

// MARCH_LOOP: lib/common.glsl.
float light_path_transmittance(vec3 p, vec3 dir, float s0, float s1, float piece) {
    float transmittance = 1.0;
    float carry = 0.0;
    int n_first = int(floor(s0 / piece));
    int n_last = int(ceil(s1 / piece)) - 1;
    int n = n_first;
    MARCH_LOOP(n <= n_last,
               light_piece_composite(transmittance, carry,
                                     light_piece_opacity(p, dir, s0, s1, piece, n, n == n_first || n == n_last)); ++n)
    return max(transmittance, 0.0);
}

#endif
