#version 330
flat in vec4 v_misc;
layout(location = 0) out vec4 f_id;
void main() { f_id = vec4(0.0, 0.0, 0.0, v_misc.z * 4.0 + v_misc.w); }
