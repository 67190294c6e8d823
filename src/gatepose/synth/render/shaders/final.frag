#version 330
uniform sampler2D col_tex;
uniform sampler2D id_tex;
uniform sampler2D depth_tex;
uniform sampler2D map_tex;
uniform sampler2D noise_tex;
uniform float lod;
uniform vec2 pin_size;
uniform float ss;
uniform vec2 near_far;
uniform float gain;
uniform float inv_gamma;
uniform vec2 noise_rs;      // (read_noise^2, shot_noise)
uniform ivec2 noise_off;    // (dx, dy) into the bank
uniform int noise_flip;     // 1: rows reversed
uniform int noise_on;
uniform int out_h;
layout(location = 0) out vec4 o_bgra;
layout(location = 1) out float o_depth;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec2 m = texelFetch(map_tex, p, 0).xy;
    vec3 c = textureLod(col_tex, (m + 0.5) / pin_size, lod).rgb * gain;
    ivec2 q = clamp(ivec2(floor((m + 0.5) * ss)), ivec2(0), textureSize(col_tex, 0) - 1);
    float id = texelFetch(id_tex, q, 0).a;
    float d = texelFetch(depth_tex, q, 0).r * 2.0 - 1.0;
    float n = near_far.x, f = near_far.y;
    if (noise_on == 1) {
        int row = noise_flip == 1 ? out_h - 1 - p.y : p.y;
        vec3 z = texelFetch(noise_tex, ivec2(p.x, row) + noise_off, 0).rgb;
        c += sqrt(noise_rs.x + noise_rs.y * max(c, 0.0)) * z;
    }
    c = pow(clamp(c, 0.0, 1.0), vec3(inv_gamma));
    o_bgra = vec4(c.b, c.g, c.r, id / 255.0);
    o_depth = 2.0 * f * n / ((f + n) - d * (f - n));
}
