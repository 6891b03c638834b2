#version 330 core
// Frame pixels as the source delivers them, converted here rather than on the
// CPU: BGR (uploaded as GL_BGR), grey, YUYV 4:2:2 (one RGBA texel = Y0 U Y1 V
// for two pixels) or NV12 (Y plane + interleaved half-size UV plane); YUV is
// BT.601 limited range, as OpenCV's cvtColor. With a calibrated camera the
// frame is undistorted on the fly, so the view shows the pinhole image the
// tracker works on and the overlays, drawn with the pinhole camera, line up.
const int kBgr = 0;
const int kGrey = 1;
const int kYuyv = 2;
const int kNv12 = 3;
uniform int u_format;
uniform sampler2D u_plane0;    // BGR / grey / YUYV / NV12 Y
uniform sampler2D u_plane1;    // NV12 UV
uniform vec2 u_frame_size;     // raw frame, pixels
uniform bool u_undistort;
uniform vec4 u_fxfycxcy;
uniform vec4 u_k1k2p1p2;
uniform float u_k3;
uniform float u_brightness;    // 1 = as captured; < 1 dims (frozen frame during initialisation)
in vec2 v_px;
out vec4 frag;

// OpenCV's radial-tangential model: pinhole pixel -> raw (distorted) pixel.
vec2 distortPx(vec2 px) {
  vec2 n = (px - u_fxfycxcy.zw) / u_fxfycxcy.xy;
  float r2 = dot(n, n);
  float radial = 1.0 + r2 * (u_k1k2p1p2.x + r2 * (u_k1k2p1p2.y + r2 * u_k3));
  float p1 = u_k1k2p1p2.z, p2 = u_k1k2p1p2.w;
  vec2 d = n * radial + vec2(2.0 * p1 * n.x * n.y + p2 * (r2 + 2.0 * n.x * n.x),
                             p1 * (r2 + 2.0 * n.y * n.y) + 2.0 * p2 * n.x * n.y);
  return d * u_fxfycxcy.xy + u_fxfycxcy.zw;
}

vec3 yuvToRgb(float y, float u, float v) {
  float c = 1.164383 * (y - 16.0 / 255.0);
  float d = u - 128.0 / 255.0;
  float e = v - 128.0 / 255.0;
  return clamp(vec3(c + 1.596027 * e, c - 0.391762 * d - 0.812968 * e, c + 2.017232 * d), 0.0, 1.0);
}

void main() {
  vec2 src = u_undistort ? distortPx(v_px) : v_px;
  if (any(lessThan(src, vec2(-0.5))) || any(greaterThan(src, u_frame_size - 0.5))) {
    frag = vec4(0.0, 0.0, 0.0, 1.0);
    return;
  }
  vec3 rgb;
  if (u_format == kBgr || u_format == kGrey) {
    vec3 t = texture(u_plane0, (src + 0.5) / u_frame_size).rgb;
    rgb = u_format == kGrey ? t.rrr : t;
  } else {
    ivec2 p = ivec2(floor(src + 0.5));
    if (u_format == kYuyv) {
      vec4 t = texelFetch(u_plane0, ivec2(p.x >> 1, p.y), 0);  // Y0 U Y1 V
      rgb = yuvToRgb((p.x & 1) == 0 ? t.r : t.b, t.g, t.a);
    } else {
      float y = texelFetch(u_plane0, p, 0).r;
      vec2 uv = texelFetch(u_plane1, p >> 1, 0).rg;
      rgb = yuvToRgb(y, uv.x, uv.y);
    }
  }
  frag = vec4(rgb * u_brightness, 1.0);
}
