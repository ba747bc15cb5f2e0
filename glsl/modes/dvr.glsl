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
// Shadows and ambient occlusion scale a sample's colour (lib/shadows.glsl,
// lib/occlusion.glsl); they exist only in programs of scenes that ask.
#if SHADOWS
#include "lib/shadows.glsl"
#endif
#if OCCLUSION
#include "lib/occlusion.glsl"
#endif

struct ModeState {
    vec3 color;           // premultiplied
    float transmittance;  // T = 1 - A
    float depth;          // t where A first reaches 0.5
    bool has_depth;
};

void mode_begin(out ModeState state) {
    state.color = vec3(0.0);
    state.transmittance = 1.0;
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
    if (partial && alpha < 1.0) {
        alpha = 1.0 - pow(1.0 - alpha, dt * u_inv_step);
    }
#endif
#if SHADOWS || OCCLUSION
    if (alpha > 0.0) {
        vec3 p = ray.origin + (sa + 0.5 * dt) * ray.dir;
#if SHADOWS
        if (EFFECT_ON(EFFECT_SHADOWS)) {
            c.rgb *= light_transmittance(p, tc);
        }
#endif
#if OCCLUSION
        if (EFFECT_ON(EFFECT_OCCLUSION)) {
            c.rgb *= ambient_occlusion(p);
        }
#endif
    }
#endif
    float w = state.transmittance * alpha;
    state.color += w * c.rgb;
    float next = state.transmittance - w;
#if DEPTH_OUTPUT
    if (!state.has_depth && next <= 0.5) {
        // Within the piece T falls as (1 - alpha)^(x/dt): solve T(x) = 0.5.
        float x = alpha >= 1.0 ? 0.0 : dt * log(0.5 / state.transmittance) / log(1.0 - alpha);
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
