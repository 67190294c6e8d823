#version 330
uniform mat4 P;
uniform vec3 light_pos[%d];
uniform vec3 light_rgb[%d];
uniform vec3 ambient;
in vec3 in_pos;
in vec3 in_nrm;
in vec3 in_col;
in vec2 in_uv;
in vec4 in_misc;
out vec3 v_e;
out vec2 v_uv;
flat out vec3 v_col;
flat out vec4 v_misc;
void main() {
    vec3 n = in_nrm;
    if (dot(n, in_pos) > 0.0) n = -n;  // two-sided: the side facing the camera
    vec3 e = ambient;
    for (int i = 0; i < %d; i++) {
        vec3 L = light_pos[i] - in_pos;
        float d2 = max(dot(L, L), 1e-4);
        e += light_rgb[i] * max(dot(n, L) * inversesqrt(d2), 0.0) / d2;
    }
    v_e = in_misc.y > 0.5 ? vec3(1.0) : e;
    v_uv = in_uv; v_col = in_col; v_misc = in_misc;
    gl_Position = P * vec4(in_pos, 1.0);
}
