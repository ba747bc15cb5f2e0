// Mode iso: surfaces where the field crosses one of the [[iso]] values.
// Twin: glvol/reference/modes/iso.py:mode_step, iso_refine, secant_point.  See docs/iso.md.
//
// Consecutive samples (piece midpoints of the global grid) bracket a
// crossing of iso value k when (v >= iso_k) differs between them.  The
// bracket is refined in the shader (REFINE_METHOD, u_refine steps), the hit
// is shaded (lib/shading.glsl) with the normal -normalize(grad v), and
// composited front to back; an opaque surface ends the ray.  Several
// crossings between the same two samples are composited nearest first.
// With ADAPTIVE, a bracket in which the field could reach an iso value and
// come back (by a Lipschitz bound on the trilinear field) is sub-sampled.
// With ISO_OPAQUE (every surface opaque, no ADAPTIVE) the first bracket ends
// the ray: the march only detects it and mode_end refines and shades it, so
// the hot loop carries none of that work (a CPU rasterizer executes an
// in-loop branch at every sample, taken or not).  With ISO_DEFERRED (the
// other cases) the whole pieces' loop likewise only detects a bracket (with
// ADAPTIVE: or a pair that needs sub-sampling) and stops; mode_resume does
// the work the in-loop path does there and the march goes on.  Cut pieces
// (outside that loop) keep the in-loop path.

#include "lib/gradient.glsl"
#include "lib/shading.glsl"

uniform float u_iso_value[ISO_COUNT];   // texel units
uniform vec3 u_iso_color[ISO_COUNT];
uniform float u_iso_opacity[ISO_COUNT];
uniform int u_refine;
#if ADAPTIVE
uniform vec3 u_lipschitz;               // max |dv/dx|, |dv/dy|, |dv/dz| (texel units per world unit)
uniform float u_adaptive_min_step;      // world units
#endif

struct ModeState {
    vec3 color;           // premultiplied
    float transmittance;
    float s_prev;         // the previous sample
    float v_prev;
    bool has_prev;
    float depth;          // t of the first hit
    bool has_depth;
    vec3 normal;          // n at the first hit (0: degenerate)
#if ISO_OPAQUE || ISO_DEFERRED
    bool bracketed;       // (s_prev, v_prev) .. (s_next, v_next) holds the first crossing
    float s_next;
    float v_next;
#endif
};

void mode_begin(out ModeState state) {
    state.color = vec3(0.0);
    state.transmittance = 1.0;
    state.s_prev = 0.0;
    state.v_prev = 0.0;
    state.has_prev = false;
    state.depth = 0.0;
    state.has_depth = false;
    state.normal = vec3(0.0);
#if ISO_OPAQUE || ISO_DEFERRED
    state.bracketed = false;
    state.s_next = 0.0;
    state.v_next = 0.0;
#endif
}

float iso_sample(Ray ray, float s) {
    return sample_volume(to_texcoord(ray.origin + s * ray.dir));
}

// Where the chord through (a, fa), (b, fb) crosses zero, kept inside [a, b].
float secant_point(float a, float fa, float b, float fb) {
    float d = fb - fa;
    return d != 0.0 ? clamp(a - fa * (b - a) / d, min(a, b), max(a, b)) : 0.5 * (a + b);
}

// Refine the bracket [a, b] of `iso` ((va >= iso) != (vb >= iso)); returns s of the hit.
float iso_refine(Ray ray, float a, float va, float b, float vb, float iso) {
#if REFINE_METHOD == REFINE_METHOD_BISECTION
    // u_refine halvings; the hit is the midpoint of the last bracket.
    bool above_a = va >= iso;
    for (int i = 0; i < u_refine; ++i) {
        float m = 0.5 * (a + b);
        if ((iso_sample(ray, m) >= iso) == above_a) {
            a = m;
        } else {
            b = m;
        }
    }
    return 0.5 * (a + b);
#elif REFINE_METHOD == REFINE_METHOD_SECANT
    // Regula falsi, Illinois variant: u_refine samples at the chord's zero,
    // keeping a bracket; an end kept twice in a row has its value halved.
    // The hit is the chord's zero of the last bracket.
    float fa = va - iso;
    float fb = vb - iso;
    bool above_a = fa >= 0.0;
    int side = 0;
    for (int i = 0; i < u_refine; ++i) {
        float m = secant_point(a, fa, b, fb);
        float fm = iso_sample(ray, m) - iso;
        if ((fm >= 0.0) == above_a) {
            a = m;
            fa = fm;
            if (side == -1) {
                fb *= 0.5;
            }
            side = -1;
        } else {
            b = m;
            fb = fm;
            if (side == 1) {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    return secant_point(a, fa, b, fb);
#else
#error "unknown REFINE_METHOD"
#endif
}

// Shade and composite the hit of iso k at s; true if the ray ends here.
bool iso_hit(inout ModeState state, Ray ray, float s, int k) {
    vec3 p = ray.origin + s * ray.dir;
    vec3 view = -ray.dir;
    vec3 g = volume_gradient(to_texcoord(p));
    vec3 n = surface_normal(g, view);
    if (!state.has_depth) {
        state.depth = ray.t_offset + s;
        state.has_depth = true;
        state.normal = length(g) > u_gradient_epsilon ? n : vec3(0.0);
    }
    float a = u_iso_opacity[k];
    float w = state.transmittance * a;
    state.color += w * shade(u_iso_color[k], p, n, view);
    state.transmittance -= w;
    if (a >= 1.0) {
        return true;
    }
#if TERMINATION
    return state.transmittance <= min_transmittance;
#else
    return false;
#endif
}

// Every crossing between the samples (s0, v0) and (s1, v1), nearest first
// (ties: lower index first); true if the ray ends.
bool iso_segment(inout ModeState state, Ray ray, float s0, float v0, float s1, float v1) {
    float hit_s[ISO_COUNT];
    bool pending[ISO_COUNT];
    for (int k = 0; k < ISO_COUNT; ++k) {
        float iso = u_iso_value[k];
        pending[k] = (v0 >= iso) != (v1 >= iso);
        hit_s[k] = pending[k] ? iso_refine(ray, s0, v0, s1, v1, iso) : BIG;
    }
#if ISO_COUNT > 1
    for (int n = 0; n < ISO_COUNT; ++n) {
        int best = -1;
        float best_s = BIG;
        for (int k = 0; k < ISO_COUNT; ++k) {
            if (pending[k] && hit_s[k] < best_s) {
                best = k;
                best_s = hit_s[k];
            }
        }
        if (best < 0) {
            return false;
        }
        pending[best] = false;
        if (iso_hit(state, ray, best_s, best)) {
            return true;
        }
    }
    return false;
#else
    return pending[0] && iso_hit(state, ray, hit_s[0], 0);
#endif
}

#if ADAPTIVE
float iso_distance(float v) {
    float d = BIG;
    for (int k = 0; k < ISO_COUNT; ++k) {
        d = min(d, abs(v - u_iso_value[k]));
    }
    return d;
}

// Along the ray |dv/ds| <= L = dot(|dir|, u_lipschitz).  If d0 + d1 > L (s1 - s0)
// (d = distance to the nearest iso value) the field cannot reach an iso value
// between the samples and come back: the bracket is taken as it is.  Else
// it is sub-sampled with steps max(d / L, u_adaptive_min_step): a step d / L
// cannot pass an iso value, so only excursions shorter than the minimum
// step can still be missed.
bool iso_adaptive(inout ModeState state, Ray ray, float s0, float v0, float s1, float v1) {
    float lipschitz = dot(abs(ray.dir), u_lipschitz);
    bool sub = lipschitz > 0.0 && iso_distance(v0) + iso_distance(v1) <= lipschitz * (s1 - s0);
    float a = s0;
    float va = v0;
    // One call site of iso_segment (it is inlined): without sub-sampling the
    // loop runs once over [s0, s1].
    while (true) {
        float b = s1;
        float vb = v1;
        if (sub) {
            b = min(a + max(iso_distance(va) / lipschitz, u_adaptive_min_step), s1);
            if (b < s1) {
                vb = iso_sample(ray, b);
            }
        }
        if (iso_segment(state, ray, a, va, b, vb)) {
            return true;
        }
        if (!(b < s1)) {
            return false;
        }
        a = b;
        va = vb;
    }
    return false;
}
#endif

#if ISO_OPAQUE || ISO_DEFERRED
// Whether some iso value is crossed between two samples.
bool iso_bracketed(float v0, float v1) {
    bool crossed = false;
    for (int k = 0; k < ISO_COUNT; ++k) {
        crossed = crossed || ((v0 >= u_iso_value[k]) != (v1 >= u_iso_value[k]));
    }
    return crossed;
}

// The sample (s, value) either closes a pair that needs work (`pending`:
// kept as the pair's second sample, the march stops: true) or becomes the
// previous sample (false).
bool iso_hold(inout ModeState state, float s, float value, bool pending) {
    if (pending) {
        state.bracketed = true;
        state.s_next = s;
        state.v_next = value;
        return true;
    }
    state.s_prev = s;
    state.v_prev = value;
    state.has_prev = true;
    return false;
}
#endif

#if ISO_DEFERRED
// A whole piece's sample: true (the march stops) when the pair it makes
// with the previous sample needs work, i.e. where the in-loop path's
// iso_segment (iso_adaptive) would do any: a crossing, or with ADAPTIVE
// sub-sampling (iso_adaptive's test, the same expression).  Elsewhere that
// path changes nothing but the previous sample.
bool iso_defer(inout ModeState state, Ray ray, float s, float value) {
    bool work = state.has_prev && iso_bracketed(state.v_prev, value);
#if ADAPTIVE
    float lipschitz = dot(abs(ray.dir), u_lipschitz);
    work = work || (state.has_prev && lipschitz > 0.0
                    && iso_distance(state.v_prev) + iso_distance(value) <= lipschitz * (s - state.s_prev));
#endif
    return iso_hold(state, s, value, work);
}

// After the loop stopped: the pending pair's work, as the in-loop path does
// it; true if the ray ends (also when it stopped for another reason).
bool mode_resume(inout ModeState state, Ray ray) {
    if (!state.bracketed) {
        return true;
    }
    state.bracketed = false;
#if ADAPTIVE
    bool stop = iso_adaptive(state, ray, state.s_prev, state.v_prev, state.s_next, state.v_next);
#else
    bool stop = iso_segment(state, ray, state.s_prev, state.v_prev, state.s_next, state.v_next);
#endif
    state.s_prev = state.s_next;
    state.v_prev = state.v_next;
    return stop;
}
#endif

// Hand one sample to the bracket test against the previous one.
bool iso_next(inout ModeState state, Ray ray, float s, float value) {
#if ISO_OPAQUE
    return iso_hold(state, s, value, state.has_prev && iso_bracketed(state.v_prev, value));
#else
    bool stop = false;
    if (state.has_prev) {
#if ADAPTIVE
        stop = iso_adaptive(state, ray, state.s_prev, state.v_prev, s, value);
#else
        stop = iso_segment(state, ray, state.s_prev, state.v_prev, s, value);
#endif
    }
    state.s_prev = s;
    state.v_prev = value;
    state.has_prev = true;
    return stop;
#endif
}

// Samples: every piece's midpoint, and on a partial piece (the first and
// the last of an interval) also its cut ends -- the entry before the first
// midpoint, the end after the midpoint -- so that the whole interval
// [s_begin, s_end] lies between samples.
bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
#if ISO_DEFERRED
    if (!partial) {
        return iso_defer(state, ray, sa + 0.5 * dt, value);
    }
#endif
    if (partial && !state.has_prev && iso_next(state, ray, sa, iso_sample(ray, sa))) {
        return true;
    }
    if (iso_next(state, ray, sa + 0.5 * dt, value)) {
        return true;
    }
    return partial && iso_next(state, ray, sa + dt, iso_sample(ray, sa + dt));
}

vec4 mode_end(inout ModeState state, Ray ray, out float depth, out bool has_depth) {
#if ISO_OPAQUE
    if (state.bracketed) {
        iso_segment(state, ray, state.s_prev, state.v_prev, state.s_next, state.v_next);
    }
#endif
    depth = state.depth;
    has_depth = state.has_depth;
    return vec4(state.color, 1.0 - state.transmittance);
}

// AOV "normal": n = -normalize(grad v) at the first hit, 0 where none.
vec3 mode_normal(ModeState state) {
    return state.normal;
}
