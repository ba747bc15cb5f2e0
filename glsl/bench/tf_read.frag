#version 450 core
// scripts/tf_read_cost.py: what one transfer-function table read costs per
// sample, next to the trilinear volume fetch that precedes it.  TF_READ
// picks how the 4-channel float32 table is read (the script prepends it);
// TF_READ_NONE is the volume fetch alone.  Every channel of the result feeds
// the output, so no read is optimised away.

#define TF_READ_NONE 0
#define TF_READ_TEXEL_FETCH 1        // 2 texelFetch + lerp (glvol before 2026-12)
#define TF_READ_IMAGE_LOAD 2         // 2 imageLoad + lerp (lib/transfer.glsl)
#define TF_READ_IMAGE_LOAD_NEAREST 3 // 1 imageLoad, no lerp
#define TF_READ_FILTERED 4           // 1 texture() with GL_LINEAR
#define TF_READ_STORAGE_BUFFER 5     // 2 reads of a std430 vec4 array + lerp
#define TF_READ_GATHER 6             // 2 textureGather of a 4-row R32F table (rows a, r, g, b) + lerp

uniform sampler3D u_volume;
uniform int u_steps;
uniform vec2 u_viewport;
uniform int u_tf_last;               // table entries - 1

#if TF_READ == TF_READ_TEXEL_FETCH || TF_READ == TF_READ_FILTERED
uniform sampler2D u_tf;
#elif TF_READ == TF_READ_IMAGE_LOAD || TF_READ == TF_READ_IMAGE_LOAD_NEAREST
layout(rgba32f, binding = 1) readonly uniform image2D u_tf;
#elif TF_READ == TF_READ_GATHER
uniform sampler2D u_tf_rows;
#elif TF_READ == TF_READ_STORAGE_BUFFER
layout(std430, binding = 1) readonly buffer TransferTable {
    vec4 u_tf[];
};
#endif

out vec4 out_color;

vec4 tf_read(float value) {
    float x = clamp(value * float(u_tf_last), 0.0, float(u_tf_last));
    int i = min(int(x), u_tf_last - 1);
    float f = x - float(i);
#if TF_READ == TF_READ_NONE
    return vec4(value);
#elif TF_READ == TF_READ_TEXEL_FETCH
    return mix(texelFetch(u_tf, ivec2(i, 0), 0), texelFetch(u_tf, ivec2(i + 1, 0), 0), f);
#elif TF_READ == TF_READ_IMAGE_LOAD
    return mix(imageLoad(u_tf, ivec2(i, 0)), imageLoad(u_tf, ivec2(i + 1, 0)), f);
#elif TF_READ == TF_READ_IMAGE_LOAD_NEAREST
    return imageLoad(u_tf, ivec2(int(x + 0.5), 0));
#elif TF_READ == TF_READ_FILTERED
    return texture(u_tf, vec2((x + 0.5) / float(u_tf_last + 1), 0.5));
#elif TF_READ == TF_READ_STORAGE_BUFFER
    return mix(u_tf[i], u_tf[i + 1], f);
#elif TF_READ == TF_READ_GATHER
    float u = float(i + 1) / float(u_tf_last + 1);
    vec4 ar = textureGather(u_tf_rows, vec2(u, 0.25));   // (i,r) (i+1,r) (i+1,a) (i,a)
    vec4 gb = textureGather(u_tf_rows, vec2(u, 0.75));   // (i,b) (i+1,b) (i+1,g) (i,g)
    return mix(vec4(ar.x, gb.w, gb.x, ar.w), vec4(ar.y, gb.z, gb.y, ar.z), f);
#endif
}

void main() {
    vec2 uv = gl_FragCoord.xy / u_viewport;
    vec3 color = vec3(0.0);
    float transmittance = 1.0;
    for (int n = 0; n < u_steps; ++n) {
        float value = texture(u_volume, vec3(uv, (float(n) + 0.5) / float(u_steps))).r;
        vec4 c = tf_read(value);
        float w = transmittance * c.a * 0.01;
        color += w * c.rgb;
        transmittance -= w;
    }
    out_color = vec4(color, transmittance);
}
