#version 450 core
// Several volumes in one ray cast (scenes with [[volume]] entries; docs/volumes.md).
// Twin: glvol/reference/volumes.py:render_layers.
//
// Layer i is sampled in its own texture space and counts only inside its own
// box: the slab test runs in the layer's box coordinates (M_i^-1 applied to
// the ray keeps its parameter s).  The ray is marched over the union of the
// boxes with one grid (grid + n * u_step, anchored at the union's entry);
// the boxes' entries and exits cut it into segments with a constant set of
// layers, each marched like one volume's interval (end pieces cut).
//
// BLEND_MIX (dvr): extinctions add, emission is extinction-weighted:
// tau = sum tau_i, c = sum tau_i c_i / tau, opacity 1 - exp(-tau).
// BLEND_ADDITIVE / BLEND_MAX: each layer's own image (dvr: its own
// emission-absorption; mip: its maximum through its TF), summed / maximum.
//
// The table image (TF_IMAGE_UNIT) has three rows per layer: 3i rgba (alpha
// opacity-corrected for a full step, raw in mip), 3i + 1 the full step's
// optical depth in .r, 3i + 2 the kept labels of the layer's mask (1 or 0).

#if VOLUME_COUNT < 1
#error "volumes.frag: VOLUME_COUNT must be at least 1"
#endif

#include "lib/common.glsl"
#include "lib/camera.glsl"
#include "lib/clipping.glsl"
#if JITTER
#include "lib/hash.glsl"
uniform uint u_jitter_pass;
#endif

layout(binding = LAYER_UNIT) uniform sampler3D u_layers[VOLUME_COUNT];
layout(rgba32f, binding = TF_IMAGE_UNIT) readonly uniform image2D u_layer_tf;
uniform mat4 u_world_to_box[VOLUME_COUNT];    // world -> the layer's centred box
uniform vec4 u_layer_half[VOLUME_COUNT];      // E_i / 2 in .xyz
uniform vec4 u_layer_inv_extent[VOLUME_COUNT];  // 1 / E_i in .xyz
// (texel -> table index scale, offset, last index, visible): labels: texel * scale + offset is the label
uniform vec4 u_layer_table[VOLUME_COUNT];
#if MASK_LAYERS != 0
uniform vec4 u_layer_mask[VOLUME_COUNT];      // .x: index of the label layer masking layer i
#endif
#if SKIPPING != SKIPPING_NONE
// SKIPPING_PROXY: per layer the box of its occupied bricks (glvol.layers.occupied_box),
// in its box coordinates; .w = 1 if it has any.  Outside it the layer adds nothing.
uniform vec4 u_occupied_lo[VOLUME_COUNT];
uniform vec4 u_occupied_hi[VOLUME_COUNT];
#endif
uniform float u_step;
uniform float u_inv_step;
#if TERMINATION
uniform float u_min_transmittance;
#endif
#if BACKGROUND
uniform vec3 u_background;
#endif

layout(location = 0) out vec4 out_color;
#if AOV_STEPS
layout(location = LOC_STEPS) out float out_steps;
#endif

#if LABEL_LAYERS != 0 || MASK_LAYERS != 0
bool is_label(int i) {
    return ((LABEL_LAYERS >> i) & 1) != 0;
}

int label_entry(int i, float texel) {
    vec4 t = u_layer_table[i];
    return clamp(int(floor(texel * t.x + t.y + 0.5)), 0, int(t.z));
}
#endif

// The ray's interval in layer i's box (the slab test of lib/camera.glsl in
// box coordinates), cut to the ray's start; false if empty.
bool layer_interval(Ray ray, int i, out float s_near, out float s_far) {
    vec3 o = (u_world_to_box[i] * vec4(ray.origin, 1.0)).xyz;
    vec3 d = mat3(u_world_to_box[i]) * ray.dir;
    vec3 h = u_layer_half[i].xyz;
    s_near = -BIG;
    s_far = BIG;
    for (int axis = 0; axis < 3; ++axis) {
        if (d[axis] > 0.0) {
            s_near = max(s_near, (-h[axis] - o[axis]) / d[axis]);
            s_far = min(s_far, (h[axis] - o[axis]) / d[axis]);
        } else if (d[axis] < 0.0) {
            s_near = max(s_near, (h[axis] - o[axis]) / d[axis]);
            s_far = min(s_far, (-h[axis] - o[axis]) / d[axis]);
        } else if (abs(o[axis]) > h[axis]) {
            return false;
        }
    }
    s_near = max(s_near, -ray.t_offset);
    return s_far > s_near;
}

#if SKIPPING != SKIPPING_NONE
// The ray's interval in layer i's occupied box (the slab test on [lo, hi]); false if empty.
bool occupied_interval(Ray ray, int i, out float s_near, out float s_far) {
    s_near = BIG;
    s_far = -BIG;
    if (u_occupied_lo[i].w < 0.5) {
        return false;
    }
    vec3 o = (u_world_to_box[i] * vec4(ray.origin, 1.0)).xyz;
    vec3 d = mat3(u_world_to_box[i]) * ray.dir;
    vec3 lo = u_occupied_lo[i].xyz;
    vec3 hi = u_occupied_hi[i].xyz;
    s_near = -BIG;
    s_far = BIG;
    for (int axis = 0; axis < 3; ++axis) {
        if (d[axis] > 0.0) {
            s_near = max(s_near, (lo[axis] - o[axis]) / d[axis]);
            s_far = min(s_far, (hi[axis] - o[axis]) / d[axis]);
        } else if (d[axis] < 0.0) {
            s_near = max(s_near, (hi[axis] - o[axis]) / d[axis]);
            s_far = min(s_far, (lo[axis] - o[axis]) / d[axis]);
        } else if (o[axis] < lo[axis] || o[axis] > hi[axis]) {
            return false;
        }
    }
    return s_far > s_near;
}
#endif

// Layer i's texture coordinate along the ray: tc(s) = first + s * per_s (one
// multiply-add per sample instead of a matrix: glvol/reference/volumes.py
// maps each point exactly; the two differ by float32 rounding).
struct LayerRay {
    vec3 first;   // at s = 0
    vec3 per_s;   // per unit of s
};

LayerRay layer_ray(Ray ray, int i) {
    LayerRay lr;
    lr.first = (u_world_to_box[i] * vec4(ray.origin, 1.0)).xyz * u_layer_inv_extent[i].xyz + 0.5;
    lr.per_s = (mat3(u_world_to_box[i]) * ray.dir) * u_layer_inv_extent[i].xyz;
    return lr;
}

// Layer i's straight colour (.rgb) and full-step optical depth (.a) at a texel value.
vec4 classify(int i, float texel) {
#if LABEL_LAYERS != 0
    if (is_label(i)) {
        ivec2 at = ivec2(label_entry(i, texel), 3 * i);
        return vec4(imageLoad(u_layer_tf, at).rgb, imageLoad(u_layer_tf, at + ivec2(0, 1)).r);
    }
#endif
    vec4 t = u_layer_table[i];
    float x = clamp(texel * t.x + t.y, 0.0, t.z);
    int k = min(int(x), int(t.z) - 1);
    float f = x - float(k);
    vec3 rgb = mix(imageLoad(u_layer_tf, ivec2(k, 3 * i)).rgb, imageLoad(u_layer_tf, ivec2(k + 1, 3 * i)).rgb, f);
    float tau = mix(imageLoad(u_layer_tf, ivec2(k, 3 * i + 1)).r, imageLoad(u_layer_tf, ivec2(k + 1, 3 * i + 1)).r, f);
    return vec4(rgb, tau);
}

// Layer i's TF at a texel value as rgba (alpha: the table's row 0), for mip.
vec4 layer_rgba(int i, float texel) {
#if LABEL_LAYERS != 0
    if (is_label(i)) {
        return imageLoad(u_layer_tf, ivec2(label_entry(i, texel), 3 * i));
    }
#endif
    vec4 t = u_layer_table[i];
    float x = clamp(texel * t.x + t.y, 0.0, t.z);
    int k = min(int(x), int(t.z) - 1);
    return mix(imageLoad(u_layer_tf, ivec2(k, 3 * i)), imageLoad(u_layer_tf, ivec2(k + 1, 3 * i)), x - float(k));
}

#if SMOOTH_LABELS != 0
uniform vec4 u_layer_size[VOLUME_COUNT];  // voxels (nx, ny, nz)

// Label layer i with its labels' indicators interpolated trilinearly
// (label_boundaries = "smooth"): the 8 neighbours' labels mixed as media by
// their weights, so only labels present there appear.  (rgb, tau) as classify.
vec4 smooth_label(int i, vec3 tc) {
    vec3 size = u_layer_size[i].xyz;
    ivec3 last = ivec3(size) - 1;
    vec3 x = clamp(tc * size - 0.5, vec3(0.0), size - 1.0);
    ivec3 i0 = clamp(ivec3(floor(x)), ivec3(0), max(last - 1, ivec3(0)));
    ivec3 i1 = min(i0 + 1, last);
    vec3 f = x - vec3(i0);
    float tau = 0.0;
    vec3 emitted = vec3(0.0);
    for (int corner = 0; corner < 8; ++corner) {
        bvec3 upper = bvec3((corner & 1) != 0, (corner & 2) != 0, (corner & 4) != 0);
        vec3 w3 = mix(1.0 - f, f, upper);
        float w = w3.x * w3.y * w3.z;
        int entry = label_entry(i, texelFetch(u_layers[i], mix(i0, i1, upper), 0).r);
        float t = w * imageLoad(u_layer_tf, ivec2(entry, 3 * i + 1)).r;
        tau += t;
        emitted += t * imageLoad(u_layer_tf, ivec2(entry, 3 * i)).rgb;
    }
    return vec4(tau > 0.0 ? emitted / tau : vec3(0.0), tau);
}
#endif

// Layer i's medium at the sample: classify of its texel, or a smooth label layer's mixture at s.
vec4 medium(int i, float texel, LayerRay lr, float s) {
#if SMOOTH_LABELS != 0
    if (((SMOOTH_LABELS >> i) & 1) != 0) {
        return smooth_label(i, lr.first + s * lr.per_s);
    }
#endif
    return classify(i, texel);
}

float opacity_of(float tau) {
    return tau < 1.0e-2 ? tau * (1.0 - 0.5 * tau * (1.0 - tau * (1.0 / 3.0))) : 1.0 - exp(-tau);
}

struct LayersState {
#if MODE == MODE_MIP
    float extreme[VOLUME_COUNT];
#elif BLEND == BLEND_MIX
    vec3 color;
    float transmittance;
#else
    vec3 color[VOLUME_COUNT];
    float transmittance[VOLUME_COUNT];
#endif
};

void volumes_begin(out LayersState state) {
#if MODE == MODE_MIP
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        state.extreme[i] = uintBitsToFloat(0xFF800000u);  // -inf
    }
#elif BLEND == BLEND_MIX
    state.color = vec3(0.0);
    state.transmittance = 1.0;
#else
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        state.color[i] = vec3(0.0);
        state.transmittance[i] = 1.0;
    }
#endif
}

// Which of the present layers count at p: visible, and (MASK_LAYERS) where
// their mask's label layer is present and holds a kept label.
int counting_layers(int present, float values[VOLUME_COUNT]) {
    int counting = 0;
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        bool on = ((present >> i) & 1) != 0 && u_layer_table[i].w > 0.5;
#if MASK_LAYERS != 0
        if (on && ((MASK_LAYERS >> i) & 1) != 0) {
            int j = int(u_layer_mask[i].x);
            on = ((present >> j) & 1) != 0
                 && imageLoad(u_layer_tf, ivec2(label_entry(j, values[j]), 3 * i + 2)).r > 0.5;
        }
#endif
        if (on) {
            counting |= 1 << i;
        }
    }
    return counting;
}

// One piece of length dt sampled at ray parameter s, the layers `present`; true if the ray may stop.
bool layers_step(inout LayersState state, LayerRay rays[VOLUME_COUNT], float s, int present, float dt) {
    float values[VOLUME_COUNT];
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        values[i] = ((present >> i) & 1) != 0 ? texture(u_layers[i], rays[i].first + s * rays[i].per_s).r : 0.0;
    }
    int counting = counting_layers(present, values);
#if MODE == MODE_MIP
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        if (((counting >> i) & 1) != 0) {
            state.extreme[i] = max(state.extreme[i], values[i]);
        }
    }
    return false;
#else
    float r = dt * u_inv_step;
#if TERMINATION
    float min_t = u_min_transmittance;
#else
    float min_t = 0.0;
#endif
#if BLEND == BLEND_MIX
    float tau = 0.0;
    vec3 emitted = vec3(0.0);
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        if (((counting >> i) & 1) != 0) {
            vec4 c = medium(i, values[i], rays[i], s);
            float tau_i = c.a * r;
            tau += tau_i;
            emitted += tau_i * c.rgb;
        }
    }
    if (tau > 0.0) {
        float alpha = opacity_of(tau);
        state.color += (state.transmittance * alpha) * (emitted / tau);  // emitted / tau: a colour in [0, 1]
        state.transmittance -= state.transmittance * alpha;
    }
    return state.transmittance <= min_t;
#else
    bool all_done = true;
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        if (((counting >> i) & 1) != 0 && state.transmittance[i] > min_t) {
            vec4 c = medium(i, values[i], rays[i], s);
            float alpha = opacity_of(c.a * r);
            state.color[i] += (state.transmittance[i] * alpha) * c.rgb;
            state.transmittance[i] -= state.transmittance[i] * alpha;
        }
        all_done = all_done && state.transmittance[i] <= min_t;
    }
    return all_done;
#endif
#endif
}

vec4 volumes_end(LayersState state) {
#if MODE == MODE_MIP
    vec4 out_rgba = vec4(0.0);
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        vec4 c = vec4(0.0);
        if (state.extreme[i] != uintBitsToFloat(0xFF800000u)) {
            c = layer_rgba(i, state.extreme[i]);
            c.rgb *= c.a;
        }
#if BLEND == BLEND_ADDITIVE
        out_rgba += c;
#else
        out_rgba = max(out_rgba, c);
#endif
    }
    return out_rgba;
#elif BLEND == BLEND_MIX
    return vec4(state.color, 1.0 - state.transmittance);
#else
    vec4 out_rgba = vec4(0.0);
    float product = 1.0;
    for (int i = 0; i < VOLUME_COUNT; ++i) {
#if BLEND == BLEND_ADDITIVE
        out_rgba.rgb += state.color[i];
        product *= state.transmittance[i];
#else
        out_rgba = max(out_rgba, vec4(state.color[i], 1.0 - state.transmittance[i]));
#endif
    }
#if BLEND == BLEND_ADDITIVE
    out_rgba.a = 1.0 - product;
#endif
    return out_rgba;
#endif
}

// March the grid pieces of [s_begin, s_end] (the layers `present` throughout)
// that overlap [s_lo, s_hi], each cut to the segment, sampled at its
// midpoint; true if the ray may stop.  Skipping narrows [s_lo, s_hi] to the
// present layers' occupied boxes: the pieces left out add nothing, the
// others are the same pieces as without skipping.
bool march_segment(LayerRay rays[VOLUME_COUNT], float s_begin, float s_end, float s_lo, float s_hi, float grid,
                   int present, inout LayersState state, inout int steps) {
    int n = max(int(floor((s_begin - grid) * u_inv_step)), int(floor((s_lo - grid) * u_inv_step)));
    int n_last = min(int(ceil((s_end - grid) * u_inv_step)), int(ceil((s_hi - grid) * u_inv_step))) - 1;
    bool stop = false;
    // glvol.layers.check_loop_iterations keeps the loops within llvmpipe's limit (lib/common.glsl)
    while (n <= n_last && !stop) {
        float sa = grid + float(n) * u_step;
        float sb = min(sa + u_step, s_end);
        sa = max(sa, s_begin);
        if (sb - sa > PIECE_EPSILON * u_step) {
            stop = layers_step(state, rays, 0.5 * (sa + sb), present, sb - sa);
            steps += 1;
        }
        ++n;
    }
    return stop;
}

// The union of the layers' intervals, cut by the clip planes, marched segment by segment.
void march_layers(Ray ray, inout LayersState state, inout int steps) {
    float near[VOLUME_COUNT];
    float far[VOLUME_COUNT];
    bool hit[VOLUME_COUNT];
    float s_begin = BIG;
    float s_end = -BIG;
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        hit[i] = layer_interval(ray, i, near[i], far[i]);
        if (hit[i]) {
            s_begin = min(s_begin, near[i]);
            s_end = max(s_end, far[i]);
        }
    }
    if (!(s_end > s_begin)) {
        return;
    }
#if JITTER
    float jitter = pixel_jitter(gl_FragCoord.xy, u_viewport, u_jitter_pass);
#else
    const float jitter = 1.0;
#endif
    float grid = s_begin - (1.0 - jitter) * u_step;
    if (!clip_ray(ray, s_begin, s_end)) {
        return;
    }
#if SKIPPING != SKIPPING_NONE
    float occupied_near[VOLUME_COUNT];
    float occupied_far[VOLUME_COUNT];
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        occupied_interval(ray, i, occupied_near[i], occupied_far[i]);
    }
#endif
    LayerRay rays[VOLUME_COUNT];
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        rays[i] = layer_ray(ray, i);
    }
    float events[2 * VOLUME_COUNT];
    for (int i = 0; i < VOLUME_COUNT; ++i) {
        events[2 * i] = hit[i] ? clamp(near[i], s_begin, s_end) : s_begin;
        events[2 * i + 1] = hit[i] ? clamp(far[i], s_begin, s_end) : s_begin;
    }
    for (int a = 1; a < 2 * VOLUME_COUNT; ++a) {  // insertion sort
        float x = events[a];
        int b = a - 1;
        while (b >= 0 && events[b] > x) {
            events[b + 1] = events[b];
            --b;
        }
        events[b + 1] = x;
    }
    for (int k = 0; k + 1 < 2 * VOLUME_COUNT; ++k) {
        float a = events[k];
        float b = events[k + 1];
        float mid = 0.5 * (a + b);
        int present = 0;
        for (int i = 0; i < VOLUME_COUNT; ++i) {
            if (hit[i] && near[i] <= mid && mid <= far[i]) {
                present |= 1 << i;
            }
        }
#if SKIPPING != SKIPPING_NONE
        float s_lo = BIG;
        float s_hi = -BIG;
        for (int i = 0; i < VOLUME_COUNT; ++i) {
            if (((present >> i) & 1) != 0) {
                s_lo = min(s_lo, occupied_near[i]);
                s_hi = max(s_hi, occupied_far[i]);
            }
        }
#else
        float s_lo = a;
        float s_hi = b;
#endif
        if (b > a && present != 0 && s_hi > s_lo
            && march_segment(rays, a, b, s_lo, s_hi, grid, present, state, steps)) {
            return;
        }
    }
}

void main() {
    Ray ray = camera_ray(gl_FragCoord.xy);
    LayersState state;
    volumes_begin(state);
    int steps = 0;
    march_layers(ray, state, steps);
    vec4 color = volumes_end(state);
#if BACKGROUND
    color.rgb += (1.0 - color.a) * u_background;
    color.a = 1.0;
#endif
    out_color = color;
#if AOV_STEPS
    out_steps = float(steps);
#endif
}
