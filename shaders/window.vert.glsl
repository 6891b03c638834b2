#version 330 core
// A link's template window. Vertices are in template coordinates (u, v), mm,
// and the link's homography H (w ~ H [u v 1], image pixels) places them.
// Writing H's homogeneous coordinate into gl_Position.w makes the rasteriser
// interpolate (u, v) perspective-correctly, so the template texture lands
// exactly where the tracker's deformation puts each texel.
layout(location = 0) in vec2 a_uv;
uniform mat3 u_H;
uniform mat3 u_image_to_ndc;   // affine (last row 0 0 1), so it commutes with the w scaling
out vec2 v_uv;
void main() {
  vec3 h = u_H * vec3(a_uv, 1.0);
  vec3 ndc_w = u_image_to_ndc * h;
  gl_Position = vec4(ndc_w.xy, 0.0, ndc_w.z);
  v_uv = a_uv;
}
