#version 330 core
// The frame as one quad over the image. Pixel centres are at integer image
// coordinates (as in core), so the quad runs from -0.5 to size - 0.5.
uniform vec2 u_image_size;     // the displayed (pinhole) image, pixels
uniform mat3 u_image_to_ndc;   // affine: image pixels -> normalised device coordinates
out vec2 v_px;
void main() {
  vec2 corner = vec2(float(gl_VertexID & 1), float(gl_VertexID >> 1));  // triangle strip of 4
  v_px = corner * u_image_size - 0.5;
  vec3 ndc = u_image_to_ndc * vec3(v_px, 1.0);
  gl_Position = vec4(ndc.xy, 0.0, 1.0);
}
