#version 330 core
// HUD text: one quad per glyph from the glyph atlas, in window pixels.
layout(location = 0) in vec2 a_pos;
layout(location = 1) in vec2 a_tex;     // atlas texel coordinates
layout(location = 2) in vec4 a_color;
uniform mat3 u_to_ndc;
uniform vec2 u_atlas_size;
out vec2 v_tex;
out vec4 v_color;
void main() {
  vec3 ndc = u_to_ndc * vec3(a_pos, 1.0);
  gl_Position = vec4(ndc.xy, 0.0, 1.0);
  v_tex = a_tex / u_atlas_size;
  v_color = a_color;
}
