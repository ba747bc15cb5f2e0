// Mode dvr: emission-absorption, front to back.  Twin: reference.py (dvr_step).
// The table's alpha is already corrected for a full step dt; a partial piece
// of length dti gets 1 - (1 - alpha)^(dti/dt), the same correction.
// SHADING: the TF colour is Blinn-Phong shaded (lib/shading.glsl) with the
// normal -normalize(grad v), blended in by w = min(1, |grad v| / u_shading_gradient)
// so that homogeneous regions (noise-dominated gradients) keep their TF colour.

#if SHADING
#include "lib/gradient.glsl"
#include "lib/shading.glsl"
uniform float u_shading_gradient;   // |grad v| (texel units per world unit) of full shading
#endif

struct ModeState {
    vec3 color;           // premultiplied
    float transmittance;  // T = 1 - A
    vec3 color_carry;     // Kahan compensation of the two running sums
    float transmittance_carry;  // (COMPENSATION only)
    float depth;          // t where A first reaches 0.5
    bool has_depth;
};

void mode_begin(out ModeState state) {
    state.color = vec3(0.0);
    state.transmittance = 1.0;
    state.color_carry = vec3(0.0);
    state.transmittance_carry = 0.0;
    state.depth = 0.0;
    state.has_depth = false;
}

bool mode_step(inout ModeState state, float value, vec3 tc, Ray ray, float sa, float dt, bool partial) {
    vec4 c = tf_lookup(value);
    float alpha = c.a;
#if SHADING
    if (alpha > 0.0) {
        vec3 view = -ray.dir;
        vec3 g = volume_gradient(tc);
        float weight = min(1.0, length(g) / u_shading_gradient);
        vec3 p = ray.origin + (sa + 0.5 * dt) * ray.dir;
        c.rgb = mix(c.rgb, shade(c.rgb, p, surface_normal(g, view), view), weight);
    }
#endif
#if OPACITY_CORRECTION
    if (partial) {
        // 1 - (1 - alpha)^(dt_i/dt).  Near alpha = 1, 1 - alpha has lost its
        // precision in float32 (it is 0 once alpha > 1 - 6e-8, e.g. a = 1 - 1e-7
        // at step 2): there (NEAR_OPAQUE TFs, features.py) the optical depth
        // comes from the table's float64 row; elsewhere -log(1 - alpha) is good
        // to 4e-6.
        float tau = -log(1.0 - alpha);
#if NEAR_OPAQUE
        if (alpha > 0.984375) {
            tau = tf_step_optical_depth(value);
        }
#endif
        alpha = 1.0 - exp(-tau * (dt * u_inv_step));
    }
#endif
    float w = state.transmittance * alpha;
#if COMPENSATION
    // Compensated (Kahan) sums, compiled in when a ray can have > 1024 pieces
    // (features.py): with tiny steps every addend is a few ulps of the sum
    // and round-to-nearest errs the same way each step, so plain float32
    // sums drift by ~n * 2^-25 (1e-4 at 4e4 steps).  `precise` keeps the
    // compiler from folding the compensation away.
    precise vec3 add = w * c.rgb - state.color_carry;
    precise vec3 sum = state.color + add;
    precise vec3 color_carry = (sum - state.color) - add;
    state.color = sum;
    state.color_carry = color_carry;
    precise float minus = -w - state.transmittance_carry;
    precise float next = state.transmittance + minus;
    precise float transmittance_carry = (next - state.transmittance) - minus;
    state.transmittance_carry = transmittance_carry;
    next = max(next, 0.0);  // the carry may push an opaque piece's T to -1 ulp
#else
    state.color += w * c.rgb;
    float next = state.transmittance - w;
#endif
#if DEPTH_OUTPUT
    if (!state.has_depth && next <= 0.5) {
        // Within the piece T falls as exp(-tau * x/dt): solve T(x) = 0.5.
        float tau = -log(1.0 - alpha);  // of this piece
#if NEAR_OPAQUE
        if (alpha > 0.984375) {
            tau = tf_step_optical_depth(value) * (dt * u_inv_step);
        }
#endif
        float x = tau > 0.0 ? dt * log(state.transmittance / 0.5) / tau : 0.0;
        state.depth = ray.t_offset + sa + x;
        state.has_depth = true;
    }
#endif
    state.transmittance = next;
#if TERMINATION
    return next <= u_min_transmittance;
#else
    return false;
#endif
}

vec4 mode_end(ModeState state, Ray ray, out float depth, out bool has_depth) {
    depth = state.depth;
    has_depth = state.has_depth;
    return vec4(state.color, 1.0 - state.transmittance);
}
