#version 330 core
// Flat-coloured triangles (thick lines, filled rectangles) and discs
// (keypoints), built on the CPU in image or window pixels.
layout(location = 0) in vec2 a_pos;
layout(location = 1) in vec4 a_color;   // straight rgba
layout(location = 2) in vec3 a_disc;    // local disc coordinate (x, y), and 1 for a disc, 0 otherwise
uniform mat3 u_to_ndc;
out vec4 v_color;
out vec3 v_disc;
void main() {
  vec3 ndc = u_to_ndc * vec3(a_pos, 1.0);
  gl_Position = vec4(ndc.xy, 0.0, 1.0);
  v_color = a_color;
  v_disc = a_disc;
}
