#ifndef GLVOL_LIB_ERROR_REFINE
#define GLVOL_LIB_ERROR_REFINE
// AOV "error", dvr: beside the image, the march computes a better answer
// where the image depends on where its samples fall, from REFINE_SUBSAMPLES
// sub-samples of the pieces next to a jump, and reports image - refined
// (docs/accuracy.md, "Per-pixel error estimate").  The mode holds the
// refined march (modes/dvr.glsl: mode_refine, mode_refine_end); this file
// has what does not depend on the mode.
// Twin: glvol/reference/lib/error_refine.py.

// The largest of the four channels of |x|.
float largest_channel(vec4 x) {
    vec4 a = abs(x);
    return max(max(a.r, a.g), max(a.b, a.a));
}

// Ray parameter of sub-sample i of [s_from, s_to]: the midpoint of its i-th of REFINE_SUBSAMPLES parts.
float refine_position(float s_from, float s_to, int i) {
    return s_from + (float(i) + 0.5) * ((s_to - s_from) * (1.0 / float(REFINE_SUBSAMPLES)));
}

// The volume's value at ray parameter s.
float refine_sample(Ray ray, float s) {
    return sample_volume(to_texcoord(ray.origin + s * ray.dir));
}

// How much the TF (premultiplied rgba over a full step, largest channel) can change between
// values lo <= hi: its total variation over the table entries their lookups read (row 2 of
// the TF table holds its prefix sums, glvol/transfer.py: variation_sums).
float tf_variation(float lo, float hi) {
    int first = int(clamp(lo * tf_map.x + tf_map.y, 0.0, tf_last));
    int last = min(int(clamp(hi * tf_map.x + tf_map.y, 0.0, tf_last)) + 1, tf_last_entry + 1);
    return largest_channel(imageLoad(u_tf, ivec2(last, 2)) - imageLoad(u_tf, ivec2(first, 2)));
}

#endif
