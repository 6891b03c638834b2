#version 330 core
// Inside a link's window: its captured LoG template as grey (semi-transparent,
// only the texels seen at capture) under the link's segmentation tint. Output
// is premultiplied (blend ONE, ONE_MINUS_SRC_ALPHA): tint over template over frame.
uniform sampler2D u_template;  // RG32F: LoG value, captured (1) or filled in (0)
uniform bool u_has_template;
uniform vec2 u_tpl_origin_uv;  // (u, v) of texel (0, 0)'s centre, mm
uniform float u_texel_mm;
uniform vec2 u_tpl_size;       // texels (cols, rows)
uniform float u_tpl_gain;      // LoG units -> grey around 0.5
uniform float u_tpl_alpha;
uniform vec4 u_tint;           // straight (not premultiplied) rgba
in vec2 v_uv;
out vec4 frag;
void main() {
  vec4 under = vec4(0.0);
  if (u_has_template) {
    vec2 tc = ((v_uv - u_tpl_origin_uv) / u_texel_mm + 0.5) / u_tpl_size;
    if (all(greaterThanEqual(tc, vec2(0.0))) && all(lessThanEqual(tc, vec2(1.0)))) {
      vec2 s = texture(u_template, tc).rg;
      float grey = clamp(0.5 + u_tpl_gain * s.r, 0.0, 1.0);
      float a = u_tpl_alpha * clamp(s.g, 0.0, 1.0);
      under = vec4(vec3(grey) * a, a);
    }
  }
  frag = vec4(u_tint.rgb * u_tint.a, u_tint.a) + (1.0 - u_tint.a) * under;
}
