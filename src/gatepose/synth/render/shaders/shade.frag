#version 330
uniform sampler2DArray tex;
in vec3 v_e;
in vec2 v_uv;
flat in vec3 v_col;
flat in vec4 v_misc;
layout(location = 0) out vec4 f_col;
void main() {
    vec3 t = texture(tex, vec3(v_uv, v_misc.x)).rgb;  // layer 0 is plain white
    // alpha: packed gate index and part (small integers, exact in half float)
    f_col = vec4(v_col * (t * t) * v_e, v_misc.z * 4.0 + v_misc.w);
}
