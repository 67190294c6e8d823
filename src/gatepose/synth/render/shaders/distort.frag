#version 330
uniform sampler2D col_tex;
uniform sampler2D id_tex;
uniform sampler2D depth_tex;
uniform sampler2D map_tex;
uniform float lod;
uniform vec2 pin_size;
uniform float ss;
uniform vec2 near_far;
layout(location = 0) out vec4 o_col;
layout(location = 1) out float o_depth;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec2 m = texelFetch(map_tex, p, 0).xy;  // pinhole pixel (OpenCV centres)
    vec3 c = textureLod(col_tex, (m + 0.5) / pin_size, lod).rgb;
    ivec2 q = clamp(ivec2(floor((m + 0.5) * ss)), ivec2(0), textureSize(col_tex, 0) - 1);
    float id = texelFetch(id_tex, q, 0).a;  // nearest super-sample: never a blend of objects
    float d = texelFetch(depth_tex, q, 0).r * 2.0 - 1.0;
    float n = near_far.x, f = near_far.y;
    o_col = vec4(c, id);
    o_depth = 2.0 * f * n / ((f + n) - d * (f - n));
}
