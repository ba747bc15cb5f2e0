// Mode dvr: emission-absorption, front to back.
// Twin: glvol/reference/modes/dvr.py:mode_begin, mode_step, mode_end.
// The table's alpha is already corrected for a full step dt; a partial piece
// of length dti gets 1 - (1 - alpha)^(dti/dt), the same correction.
//
// PREINTEGRATED: `value` is sampled at the piece's back end (march); the
// front value is the previous piece's back, or is sampled at sa when the
// pieces are not contiguous (first piece, or a skipped/clipped gap).  The
// 2D table gives the piece's premultiplied colour and its opacity.
//
// ACCUMULATION_LOG: the tables hold optical depth tau instead of opacity;
// the ray sums tau and colour with Kahan compensation and derives
// T = exp(-tau), so steps whose opacity is below float32's resolution of
// T (~6e-8) still count.  Plain (the SPEC's form) is T -= T * alpha.
//
// SHADING: the TF colour is Blinn-Phong shaded (lib/shading.glsl) with the
// normal -normalize(grad v), blended in by w = min(1, |grad v| / u_shading_gradient)
// so that homogeneous regions (noise-dominated gradients) keep their TF colour.
// Shadows and ambient occlusion scale a sample's colour (lib/shadows.glsl,
// lib/occlusion.glsl); they exist only in programs of scenes that ask.
// With PREINTEGRATED they apply to the piece's premultiplied colour, with the
// gradient and the shadow at the piece's midpoint (the table's colour is the
// integral over the piece; shading it as a whole is the usual approximation).
//
// AOV_ERROR: a second front-to-back sum, the refined march of
// lib/error_refine.glsl (mode_refine), from the colour and optical depth of
// a full step that mode_step keeps.

#if PREINTEGRATED
#include "lib/preintegration.glsl"
#endif
#if SHADING
#include "lib/gradient.glsl"
#include "lib/shading.glsl"
uniform float u_shading_gradient;   // |grad v| (texel units per world unit) of full shading
#endif
#if SHADOWS
#include "lib/shadows.glsl"
#endif
#if OCCLUSION
#include "lib/occlusion.glsl"
#endif
#if TRANSFER_2D
// [transfer2d]: the sample's RGBA from value and |grad v|, the gradient
// computed as shading computes it (and shared with it).
#include "lib/gradient.glsl"
#include "lib/transfer2d.glsl"
#endif

struct ModeState {
    vec3 color;           // premultiplied
    float transmittance;  // T = 1 - A
    vec3 color_carry;     // Kahan compensation of color (COMPENSATION or log)
    float transmittance_carry;  // Kahan compensation of T (COMPENSATION)
    float depth;          // t where A first reaches 0.5
    bool has_depth;
#if ACCUMULATION == ACCUMULATION_LOG
    float tau;            // optical depth so far
    float tau_carry;      // Kahan compensation of tau
#endif
#if PREINTEGRATED
    float front;          // value at s_front
    float s_front;
    bool has_front;
#endif
#if AOV_ERROR
    vec3 sample_rgb;      // the last sample's colour (shaded)
    float sample_alpha;   // and its opacity over a full step dt
    // the refined march (mode_refine): it runs one piece behind the image
    vec3 fine_color;      // premultiplied
    float fine_transmittance;
    float fine_margin;    // what its sub-samples leave (largest channel)
    vec4 fine_last;       // its last sample or sub-sample: premultiplied rgba over a full step
    bool has_prev;        // the previous piece of the ray:
    bool prev_jump;       // it is re-sampled (refine_trigger with the one before),
    float prev_value;     // its sample's value,
    vec4 prev_premultiplied;  // premultiplied rgba over a full step,
    vec3 prev_rgb;        // colour,
    float prev_alpha;     // the piece's opacity,
    float prev_sa;        // and the piece [sa, sa + dt]
    float prev_dt;
#endif
};

void mode_begin(out ModeState state) {
    state.color = vec3(0.0);
    state.transmittance = 1.0;
    state.color_carry = vec3(0.0);
    state.transmittance_carry = 0.0;
    state.depth = 0.0;
    state.has_depth = false;
#if ACCUMULATION == ACCUMULATION_LOG
    state.tau = 0.0;
    state.tau_carry = 0.0;
#endif
#if PREINTEGRATED
    state.front = 0.0;
    state.s_front = 0.0;
    state.has_front = false;
#endif
#if AOV_ERROR
    state.sample_rgb = vec3(0.0);
    state.sample_alpha = 0.0;
    state.fine_color = vec3(0.0);
    state.fine_transmittance = 1.0;
    state.fine_margin = 0.0;
    state.fine_last = vec4(0.0);
    state.has_prev = false;
    state.prev_jump = false;
    state.prev_value = 0.0;
    state.prev_premultiplied = vec4(0.0);
    state.prev_rgb = vec3(0.0);
    state.prev_alpha = 0.0;
    state.prev_sa = 0.0;
    state.prev_dt = 0.0;
#endif
}

#if ACCUMULATION == ACCUMULATION_LOG || LERP_OPTICAL_DEPTH
// 1 - exp(-tau) without cancellation for small tau (relative error < 1e-7).
float opacity_of(float tau) {
    return tau < 1.0e-2 ? tau * (1.0 - 0.5 * tau * (1.0 - tau * (1.0 / 3.0))) : 1.0 - exp(-tau);
}
#endif

bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
#if PREINTEGRATED
    if (!state.has_front || abs(sa - state.s_front) > 1.0e-3 * dt) {
        state.front = sample_volume(to_texcoord(ray.origin + sa * ray.dir));
    }
    vec4 c = preint_lookup(state.front, value);  // rgb premultiplied
    state.front = value;
    state.s_front = sa + dt;
    state.has_front = true;
#if ACCUMULATION == ACCUMULATION_LOG
    float opacity = opacity_of(c.a);             // the table holds optical depth
#else
    float opacity = c.a;
#endif
#elif TRANSFER_2D
    vec3 g = vec3(0.0);
    vec4 c = vec4(0.0);                          // rgb not premultiplied
    if (tf2d_visible(value)) {
        g = volume_gradient(tc);
        c = tf2d_lookup(value, length(g));
    }
    float opacity = c.a;                         // (optical depth with ACCUMULATION_LOG: the same sign)
#else
    vec4 c = tf_lookup(value);                   // rgb not premultiplied
    float opacity = c.a;                         // (optical depth with ACCUMULATION_LOG: the same sign)
#endif
#if SHADING || SHADOWS || OCCLUSION
    vec3 p = ray.origin + (sa + 0.5 * dt) * ray.dir;  // the piece's midpoint
#endif
#if SHADING
    if (opacity > 0.0) {
        vec3 view = -ray.dir;
#if PREINTEGRATED
        vec3 g = volume_gradient(to_texcoord(p));
#elif !TRANSFER_2D
        vec3 g = volume_gradient(tc);
#endif
        float weight = min(1.0, length(g) / u_shading_gradient);
        vec3 n = surface_normal(g, view);
#if PREINTEGRATED
        // shade() is affine in the colour, A base + S: the premultiplied piece
        // colour alpha * base shades to A (alpha base) + alpha S.
        vec3 shaded = shade(c.rgb, p, n, view) - (1.0 - opacity) * shade(vec3(0.0), p, n, view);
#else
        vec3 shaded = shade(c.rgb, p, n, view);
#endif
        c.rgb = mix(c.rgb, shaded, weight);
    }
#endif
#if SHADOWS || OCCLUSION
    if (opacity > 0.0) {
#if SHADOWS
        if (EFFECT_ON(EFFECT_SHADOWS)) {
#if PREINTEGRATED
            c.rgb *= light_transmittance(p, to_texcoord(p));
#else
            c.rgb *= light_transmittance(p, tc);
#endif
        }
#endif
#if OCCLUSION
        if (EFFECT_ON(EFFECT_OCCLUSION)) {
            c.rgb *= ambient_occlusion(p);
        }
#endif
    }
#endif
    float r = dt * u_inv_step;                   // 1 for a full piece
#if AOV_ERROR
    state.sample_rgb = c.rgb;
#if ACCUMULATION == ACCUMULATION_LOG
    state.sample_alpha = opacity_of(c.a);
#elif LERP_OPTICAL_DEPTH
    state.sample_alpha = opacity_of(tf_step_optical_depth(value));
#else
    state.sample_alpha = c.a;
#endif
#endif
#if ACCUMULATION == ACCUMULATION_LOG
    float tau = c.a;
#if OPACITY_CORRECTION
    if (partial) {
        tau *= r;
    }
#endif
    float alpha = opacity_of(tau);
#elif LERP_OPTICAL_DEPTH
    // The step is so much longer than reference_step that the corrected
    // alpha bends within one table entry; the optical depth does not
    // (features.py, ALPHA_LERP_TOLERANCE).  r scales it for a partial piece.
    float tau_step = tf_step_optical_depth(value);
    float alpha = opacity_of(partial ? tau_step * r : tau_step);
#else
    float alpha = c.a;
#if OPACITY_CORRECTION
    if (partial) {
        // 1 - (1 - alpha)^r.  Near alpha = 1, 1 - alpha has lost its precision
        // in float32 (it is 0 once alpha > 1 - 6e-8, e.g. a = 1 - 1e-7 at step
        // 2): there (NEAR_OPAQUE TFs, features.py) the optical depth comes
        // from the table's float64 row; elsewhere -log(1 - alpha) is good to
        // 4e-6.  (Pre-integrated tables: NEAR_OPAQUE is off.)
        float tau_piece = -log(1.0 - alpha);
#if NEAR_OPAQUE
        if (alpha > NEAR_OPAQUE_ALPHA) {
            tau_piece = tf_step_optical_depth(value);
        }
#endif
        alpha = 1.0 - exp(-tau_piece * r);
    }
#endif
#endif
#if PREINTEGRATED
    vec3 rgb = c.rgb;
#if OPACITY_CORRECTION
    if (partial) {
        // the table's colour is for a full step: scale with the opacity
#if ACCUMULATION == ACCUMULATION_LOG
        float full = opacity_of(c.a);
#else
        float full = c.a;
#endif
        rgb *= full > 0.0 ? alpha / full : r;
    }
#endif
#endif
    float t_before = state.transmittance;
#if ACCUMULATION == ACCUMULATION_LOG
    float tau_before = state.tau;
#if PREINTEGRATED
    precise vec3 y = t_before * rgb - state.color_carry;
#else
    precise vec3 y = (t_before * alpha) * c.rgb - state.color_carry;
#endif
    precise vec3 sum = state.color + y;
    state.color_carry = (sum - state.color) - y;
    state.color = sum;
    precise float yt = tau - state.tau_carry;
    precise float tsum = state.tau + yt;
    state.tau_carry = (tsum - state.tau) - yt;
    state.tau = tsum;
    float next = exp(-state.tau);
#else
    float w = t_before * alpha;
#if PREINTEGRATED
    vec3 addend = t_before * rgb;
#else
    vec3 addend = w * c.rgb;
#endif
#if COMPENSATION
    // Compensated (Kahan) sums, compiled in when a ray can have > 1024 pieces
    // (features.py): with tiny steps every addend is a few ulps of the sum
    // and round-to-nearest errs the same way each step, so plain float32
    // sums drift by ~n * 2^-25 (1e-4 at 4e4 steps).  `precise` keeps the
    // compiler from folding the compensation away.
    precise vec3 add = addend - state.color_carry;
    precise vec3 sum = state.color + add;
    precise vec3 color_carry = (sum - state.color) - add;
    state.color = sum;
    state.color_carry = color_carry;
    precise float minus = -w - state.transmittance_carry;
    precise float next = t_before + minus;
    precise float transmittance_carry = (next - t_before) - minus;
    state.transmittance_carry = transmittance_carry;
    next = max(next, 0.0);  // the carry may push an opaque piece's T to -1 ulp
#else
    state.color += addend;
    float next = t_before - w;
#endif
#endif
#if DEPTH_OUTPUT
    if (!state.has_depth && next <= 0.5) {
        // Within the piece T falls as (1 - alpha)^(x/dt): solve T(x) = 0.5.
#if ACCUMULATION == ACCUMULATION_LOG
        float x = tau >= TAU_OPAQUE ? 0.0 : dt * (0.69314718 - tau_before) / tau;
#else
        // T falls as exp(-tau x / dt) in the piece; tau of this piece.
#if LERP_OPTICAL_DEPTH
        float tau_piece = partial ? tau_step * r : tau_step;
#else
        float tau_piece = -log(1.0 - alpha);
#endif
#if NEAR_OPAQUE
        if (alpha > NEAR_OPAQUE_ALPHA) {
            tau_piece = tf_step_optical_depth(value) * r;
        }
#endif
        float x = tau_piece > 0.0 ? dt * log(t_before / 0.5) / tau_piece : 0.0;
#endif
        state.depth = ray.t_offset + sa + x;
        state.has_depth = true;
    }
#endif
    state.transmittance = next;
#if TERMINATION
    return next <= min_transmittance;
#else
    return false;
#endif
}

vec4 mode_end(ModeState state, Ray ray, out float depth, out bool has_depth) {
    depth = state.depth;
    has_depth = state.has_depth;
    return vec4(state.color, 1.0 - state.transmittance);
}

#if AOV_ERROR
// Optical depth of a full step dt of a sample of opacity alpha (over dt).
float refine_tau(float value, float alpha) {
#if ACCUMULATION == ACCUMULATION_LOG
    return tf_lookup(value).a;
#elif LERP_OPTICAL_DEPTH
    return tf_step_optical_depth(value);
#else
    float tau = -log(max(1.0 - alpha, 1.0e-30));
#if NEAR_OPAQUE
    if (alpha > NEAR_OPAQUE_ALPHA) {
        tau = tf_step_optical_depth(value);
    }
#endif
    return tau;
#endif
}

// Optical depth of a full step of the TF at value (a sub-sample's).
float refine_sample_tau(float value) {
#if ACCUMULATION == ACCUMULATION_LOG || LERP_OPTICAL_DEPTH
    return refine_tau(value, 0.0);
#else
    return refine_tau(value, tf_lookup(value).a);
#endif
}

// Colour rgb at opacity alpha, into the refined march.
void fine_add(inout ModeState state, vec3 rgb, float alpha) {
    float w = state.fine_transmittance * alpha;
    state.fine_color += w * rgb;
    state.fine_transmittance -= w;
}

// 1 - exp(-x) without cancellation for small x.
float refine_opacity(float x) {
    return x < 1.0e-2 ? x * (1.0 - 0.5 * x * (1.0 - x * (1.0 / 3.0))) : 1.0 - exp(-x);
}

// The piece [s_from, s_to] from REFINE_SUBSAMPLES sub-samples into the
// refined march (`count`: REFINE_SUBSAMPLES, or 0 for none: a loop of
// data-dependent length ends when no pixel of a CPU rasterizer's SIMD group
// runs it, where an `if` around a loop of constant length runs it for all:
// 9x a plain frame on llvmpipe with nothing refined), each classified by the
// TF (with shading, shadows or occlusion its colour is the piece's sample's,
// rgb: those effects vary slowly beside the TF's jumps and are not
// re-evaluated).  The margin gains what the sub-samples leave: a jump at a
// uniformly random place between two errs by 1/4 of a part's steps times
// its size on average (at most 1/2).  The changes between consecutive
// sub-samples (premultiplied, over a full step; the first against the
// refined march's last sample, so that a jump at the piece's end counts)
// tell a jump from a smooth change: a jump stands out from the others, a
// smooth change makes them alike (and the midpoint sub-samples' error is
// of second order there), so the largest change less the smallest is taken
// for the jump.
void fine_refine(inout ModeState state, Ray ray, float s_from, float s_to, vec3 rgb, int count) {
    float steps = (s_to - s_from) * u_inv_step * (1.0 / float(REFINE_SUBSAMPLES));
    float t_from = state.fine_transmittance;
    float largest = 0.0;
    float smallest = 1.0e30;
    vec4 last = state.fine_last;
    for (int i = 0; i < count; ++i) {
        float value = refine_sample(ray, refine_position(s_from, s_to, i));
#if SHADING || SHADOWS || OCCLUSION
        vec3 color = rgb;
#else
        vec3 color = tf_lookup(value).rgb;
#endif
        float tau = refine_sample_tau(value);
        float full = refine_opacity(tau);
        vec4 premultiplied = vec4(color * full, full);
        float change = largest_channel(premultiplied - last);
        largest = max(largest, change);
        smallest = min(smallest, change);
        last = premultiplied;
        fine_add(state, color, refine_opacity(tau * steps));
    }
    state.fine_margin += t_from * max(largest - smallest, 0.0) * steps * 0.25;
    state.fine_last = last;
}

// The previous piece into the refined march: re-sampled where it and a
// neighbour trigger it (`jump`: with this one; refine_trigger), elsewhere as
// the image has it.
void refine_previous(inout ModeState state, Ray ray, bool jump) {
    bool refine = jump || state.prev_jump;
    fine_refine(state, ray, state.prev_sa, state.prev_sa + state.prev_dt, state.prev_rgb,
                refine ? REFINE_SUBSAMPLES : 0);
    if (!refine) {
        fine_add(state, state.prev_rgb, state.prev_alpha);
        state.fine_last = state.prev_premultiplied;
    }
}

// Whether the two pieces beside a pair of consecutive samples are re-sampled:
// where the samples' premultiplied rgba (over a full step) differ by more
// than REFINE_THRESHOLD in a channel, or where the TF can change by more
// than that between the values of the two samples and of the point between
// them (`between`: the later piece's start) — a feature of the TF, or of
// the data, narrower than the step that neither sample shows.
bool refine_trigger(ModeState state, vec4 premultiplied, float value, float between) {
    float lo = min(min(state.prev_value, value), between);
    float hi = max(max(state.prev_value, value), between);
    return largest_channel(premultiplied - state.prev_premultiplied) > REFINE_THRESHOLD ||
           tf_variation(lo, hi) > REFINE_THRESHOLD;
}

// The last sample (mode_step's, of the piece [sa, sa + dt], after the image
// took it): the previous piece goes into the refined march, and this one
// waits for its next neighbour.
void mode_refine(inout ModeState state, float value, Ray ray, float sa, float dt, bool partial) {
    float a = state.sample_alpha;
    vec4 premultiplied = vec4(state.sample_rgb * a, a);
    float alpha = a;
    if (partial) {
        alpha = refine_opacity(refine_tau(value, a) * dt * u_inv_step);
    }
    bool jump = false;
    if (state.has_prev) {
        jump = refine_trigger(state, premultiplied, value, refine_sample(ray, sa));
        refine_previous(state, ray, jump);
    }
    state.has_prev = true;
    state.prev_jump = jump;
    state.prev_value = value;
    state.prev_premultiplied = premultiplied;
    state.prev_rgb = state.sample_rgb;
    state.prev_alpha = alpha;
    state.prev_sa = sa;
    state.prev_dt = dt;
}

// After the march: the last piece into the refined march.
void mode_refine_end(inout ModeState state, Ray ray) {
    if (state.has_prev) {
        refine_previous(state, ray, false);
        state.has_prev = false;
    }
}

// The refined march's premultiplied rgb and opacity.
vec4 mode_refined(ModeState state) {
    return vec4(state.fine_color, 1.0 - state.fine_transmittance);
}

float mode_refine_margin(ModeState state) {
    return state.fine_margin;
}
#endif
