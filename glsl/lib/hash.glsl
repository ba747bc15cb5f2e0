#ifndef GLVOL_LIB_HASH
#define GLVOL_LIB_HASH
// Deterministic per-pixel jitter.  Twin: glvol/reference/lib/hash.py:pcg_hash, pixel_jitter.

uint pcg_hash(uint v) {
    uint state = v * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// A fraction in (0, 1] for pixel (px, py), row 0 at the top, in pass k of
// [render] samples (pass 0 is the single-pass jitter); 1 means "no shift".
float pixel_jitter(vec2 frag, vec2 viewport, uint pass_index) {
    uint px = uint(frag.x);
    uint py = uint(viewport.y) - 1u - uint(frag.y);
    uint pixels = uint(viewport.x) * uint(viewport.y);
    uint h = pcg_hash(py * uint(viewport.x) + px + pass_index * pixels);
    return (float(h >> 8u) + 1.0) / 16777216.0;
}

#endif
