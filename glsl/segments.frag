#version 450 core
// Segment-list pass of empty-space skipping (SparseLeap): every face of the
// occupancy boxes appends (s, entry?) to its pixel's linked list, in shader
// storage buffers with an atomic counter.  The ray caster sorts each list and
// marches only inside the boxes (lib/segments.glsl).  No colour output.

#include "lib/common.glsl"
#include "lib/camera.glsl"
#include "lib/faces.glsl"

layout(std430, binding = SEGMENT_HEADS_BUFFER) buffer SegmentHeads { uint heads[]; };
layout(std430, binding = SEGMENT_NODES_BUFFER) buffer SegmentNodes { uvec4 nodes[]; };   // (float bits of s, entry, next, 0)
layout(std430, binding = SEGMENT_COUNTER_BUFFER) buffer SegmentCounter { uint node_count; uint node_capacity; };

void main() {
    Ray ray = camera_ray(gl_FragCoord.xy);
    float s;
    bool entry;
    if (!face_crossing(ray, s, entry)) {
        return;
    }
    // Past the capacity the count still grows: the renderer reads it back,
    // grows the buffer and runs this pass again.
    uint index = atomicAdd(node_count, 1u);
    if (index < node_capacity) {
        uint pixel = uint(gl_FragCoord.y) * uint(u_viewport.x) + uint(gl_FragCoord.x);
        uint next = atomicExchange(heads[pixel], index);
        nodes[index] = uvec4(floatBitsToUint(s), entry ? 1u : 0u, next, 0u);
    }
}
