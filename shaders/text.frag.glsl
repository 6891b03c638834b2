#version 330 core
uniform sampler2D u_atlas;  // R8 glyph coverage
in vec2 v_tex;
in vec4 v_color;
out vec4 frag;
void main() {
  float a = v_color.a * texture(u_atlas, v_tex).r;
  frag = vec4(v_color.rgb * a, a);  // premultiplied
}
