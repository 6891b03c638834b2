#version 330 core
in vec4 v_color;
in vec3 v_disc;
out vec4 frag;
void main() {
  float a = v_color.a;
  if (v_disc.z > 0.5) {
    // Anti-aliased disc of radius 1 in local coordinates.
    float r = length(v_disc.xy);
    float edge = fwidth(r);
    a *= 1.0 - smoothstep(1.0 - edge, 1.0, r);
    if (a <= 0.0) discard;
  }
  frag = vec4(v_color.rgb * a, a);  // premultiplied
}
