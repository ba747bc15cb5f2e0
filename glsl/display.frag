#version 450 core
// The viewer's display pass: shows a rendered image (premultiplied linear
// RGBA) in the window, composited over black and encoded as sRGB, the same
// curve as glvol.io.linear_to_srgb.  The image is uploaded with its row 0
// (the top row) first, which GL puts at t = 0, the bottom: hence 1 - v.
uniform sampler2D u_image;
in vec2 v_uv;
out vec4 f_color;

vec3 linear_to_srgb(vec3 x) {
    x = clamp(x, 0.0, 1.0);
    vec3 lo = 12.92 * x;
    vec3 hi = 1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055;
    return mix(hi, lo, vec3(lessThanEqual(x, vec3(0.0031308))));
}

void main() {
    vec4 c = texture(u_image, vec2(v_uv.x, 1.0 - v_uv.y));
    f_color = vec4(linear_to_srgb(c.rgb), 1.0);
}
