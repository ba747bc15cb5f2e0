#ifndef GLVOL_LIB_SEGMENTS
#define GLVOL_LIB_SEGMENTS
// SparseLeap-style ray segments: each pixel's linked list of box-face
// crossings (segments.frag, this frame) is sorted by s and swept with a
// depth counter; the ray marches only where it is inside some box.  No
// hierarchy in the ray loop.  Boxes containing the ray's start show only
// their exits (the entry is behind the start): the count starts at
// exits - entries.  A list longer than SEGMENT_MAX marches the whole ray
// (exact, only slower); an unmatched entry marches to the end.

// The lists as integer textures (the renderer copies the storage buffers
// segments.frag wrote: on llvmpipe a storage-buffer read in this shader costs
// more than the whole march of a sparse scene).  Heads: one per pixel; nodes:
// (float bits of s, entry, next, 0), SEGMENT_ROW per texture row.
layout(binding = SEGMENT_HEADS_UNIT) uniform usampler2D u_segment_heads;
layout(binding = SEGMENT_NODES_UNIT) uniform usampler2D u_segment_nodes;

const int SEGMENT_MAX = 64;

bool march_skipping(Ray ray, float s_begin, float s_end, float grid, inout ModeState state, inout int steps) {
#if VALUE_SKIPPING
    value_floor_begin(state, s_begin, s_end, grid);
#endif
    float keys[SEGMENT_MAX];
    bool entry[SEGMENT_MAX];
    int count = 0;
    int inside = 0;
    uint node = texelFetch(u_segment_heads, ivec2(gl_FragCoord.xy), 0).r;
    while (node != SEGMENT_END) {
        if (count == SEGMENT_MAX) {
            return march(ray, s_begin, s_end, grid, state, steps);
        }
        uvec4 e = texelFetch(u_segment_nodes, ivec2(node % SEGMENT_ROW, node / SEGMENT_ROW), 0);
        keys[count] = uintBitsToFloat(e.x);
        entry[count] = e.y != 0u;
        inside += e.y != 0u ? -1 : 1;
        ++count;
        node = e.z;
    }
    for (int i = 1; i < count; ++i) {   // insertion sort by s
        float key = keys[i];
        bool en = entry[i];
        int j = i - 1;
        while (j >= 0 && keys[j] > key) {
            keys[j + 1] = keys[j];
            entry[j + 1] = entry[j];
            --j;
        }
        keys[j + 1] = key;
        entry[j + 1] = en;
    }
    // Sweep with a depth counter into intervals [a, b]; the march runs after,
    // in a loop of its own.  At most count/2 + 1 intervals: each needs an
    // entry and an exit, except one begun inside and one left open.
    float seg_a[SEGMENT_MAX / 2 + 1];
    float seg_b[SEGMENT_MAX / 2 + 1];
    int depth = max(inside, 0);
    float open_at = s_begin;
    int intervals = 0;
    for (int i = 0; i < count; ++i) {
        if (entry[i]) {
            if (depth == 0) {
                open_at = keys[i];
            }
            ++depth;
        } else if (depth > 0) {
            --depth;
            if (depth == 0) {
                seg_a[intervals] = open_at;
                seg_b[intervals] = keys[i];
                ++intervals;
            }
        }
    }
    if (depth > 0) {  // an entry without its exit (a ray grazing an edge): march to the end
        seg_a[intervals] = open_at;
        seg_b[intervals] = s_end;
        ++intervals;
    }
#if VALUE_SKIPPING
    // by value the brick bounds skip the gaps (unoccupied bricks have none):
    // the seeded march takes the lists' hull
    return intervals > 0 && value_march(ray, seg_a[0], seg_b[intervals - 1], s_begin, s_end, grid, state, steps);
#endif
    Run run;
    run_begin(run);
    for (int k = 0; k < intervals; ++k) {
        if (run_add(run, seg_a[k], seg_b[k], ray, s_begin, s_end, grid, state, steps)) {
            return true;
        }
    }
    return run_end(run, ray, s_begin, s_end, grid, state, steps);
}

#endif
