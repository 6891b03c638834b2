#include "core/synth/render.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "core/error.hpp"
#include "core/kinematics.hpp"

namespace digiteyes {

namespace {

using V3 = Eigen::Vector3f;
using V2 = Eigen::Vector2f;
using M3 = Eigen::Matrix3f;

constexpr int kForearm = -2;  // label of the forearm stub: a solid, but not a link
constexpr int kNoLabelFilter = -1000;
constexpr float kInf = std::numeric_limits<float>::infinity();

// ---------------------------------------------------------------------------
// Procedural noise: hashed value noise on the integer lattice, smooth
// interpolation. Deterministic for a seed and identical on every platform
// (integer hashing, no std:: random distributions).

inline uint32_t hash32(uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352dU;
  x ^= x >> 15;
  x *= 0x846ca68bU;
  x ^= x >> 16;
  return x;
}

inline float lattice(int ix, int iy, int iz, uint32_t seed) {
  uint32_t h =
      hash32(static_cast<uint32_t>(ix) * 0x8da6b343U ^ static_cast<uint32_t>(iy) * 0xd8163841U ^
             static_cast<uint32_t>(iz) * 0xcb1ab31fU ^ hash32(seed));
  return static_cast<float>(h >> 8) * (1.0f / 16777216.0f);
}

inline float fade(float t) { return t * t * (3.0f - 2.0f * t); }

// Value noise in [0, 1).
float vnoise(const V3& p, uint32_t seed) {
  const float fx = std::floor(p.x()), fy = std::floor(p.y()), fz = std::floor(p.z());
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy), iz = static_cast<int>(fz);
  const float ux = fade(p.x() - fx), uy = fade(p.y() - fy), uz = fade(p.z() - fz);
  auto lerp = [](float a, float b, float t) { return a + (b - a) * t; };
  const float c000 = lattice(ix, iy, iz, seed), c100 = lattice(ix + 1, iy, iz, seed);
  const float c010 = lattice(ix, iy + 1, iz, seed), c110 = lattice(ix + 1, iy + 1, iz, seed);
  const float c001 = lattice(ix, iy, iz + 1, seed), c101 = lattice(ix + 1, iy, iz + 1, seed);
  const float c011 = lattice(ix, iy + 1, iz + 1, seed),
              c111 = lattice(ix + 1, iy + 1, iz + 1, seed);
  return lerp(lerp(lerp(c000, c100, ux), lerp(c010, c110, ux), uy),
              lerp(lerp(c001, c101, ux), lerp(c011, c111, ux), uy), uz);
}

inline float smoothstepf(float a, float b, float x) {
  float t = std::clamp((x - a) / (b - a), 0.0f, 1.0f);
  return t * t * (3.0f - 2.0f * t);
}

// Distance from p to a polyline.
float polylineDistance(const std::vector<V2>& pts, const V2& p) {
  float best = kInf;
  for (size_t i = 0; i + 1 < pts.size(); ++i) {
    V2 e = pts[i + 1] - pts[i], w = p - pts[i];
    float t = std::clamp(w.dot(e) / e.squaredNorm(), 0.0f, 1.0f);
    best = std::min(best, (w - e * t).squaredNorm());
  }
  return std::sqrt(best);
}

std::vector<V2> bezier(const V2& a, const V2& b, const V2& c, int n = 12) {
  std::vector<V2> out;
  for (int i = 0; i <= n; ++i) {
    float t = static_cast<float>(i) / n;
    out.push_back((1 - t) * (1 - t) * a + 2 * (1 - t) * t * b + t * t * c);
  }
  return out;
}

// The principal palm creases in palm coordinates (x toward the thumb, y toward
// the fingers, mm): heart, head and life lines, a faint fate line, and two wrist
// creases. Fixed anatomy, so the texture is the same for every seed.
struct PalmLine {
  std::vector<V2> pts;
  float width_mm, depth;
  V2 lo, hi;  // bounding box grown by 3 widths
};

const std::vector<PalmLine>& palmLines() {
  static const std::vector<PalmLine> lines = [] {
    std::vector<PalmLine> l;
    auto add = [&](std::vector<V2> pts, float w, float d) {
      PalmLine pl{std::move(pts), w, d, V2(kInf, kInf), V2(-kInf, -kInf)};
      for (const auto& p : pl.pts) {
        pl.lo = pl.lo.cwiseMin(p);
        pl.hi = pl.hi.cwiseMax(p);
      }
      pl.lo -= V2::Constant(3 * w + 1);
      pl.hi += V2::Constant(3 * w + 1);
      l.push_back(std::move(pl));
    };
    add(bezier({-38, 71}, {-8, 74}, {17, 85}), 0.8f, 0.55f);  // heart line
    add(bezier({37, 62}, {5, 60}, {-30, 47}), 0.8f, 0.55f);   // head line
    add(bezier({36, 61}, {6, 40}, {15, 5}), 0.85f, 0.6f);     // life line round the thenar
    add(bezier({1, 8}, {-1, 35}, {-4, 62}), 0.55f, 0.25f);    // fate line, faint
    add(bezier({-24, 4}, {0, 6}, {24, 4}), 0.6f, 0.35f);      // wrist creases
    add(bezier({-22, 9}, {0, 11}, {22, 9}), 0.5f, 0.25f);
    return l;
  }();
  return lines;
}

// What the texture needs to know of a link.
struct LinkLook {
  bool palm = false, leaf = false, forearm = false;
  float length = 0, wb = 0, wt = 0, sz = 1;  // length, widths, thickness/width
  float mirror = 1;                          // -1 for a left hand (x mirrored)
  uint32_t seed = 0;
};

// Skin albedo (BGR, 0..1) at a point of a link, in the link's own (unscaled)
// coordinates, mm: so the pattern moves with the link. Mottling at 2-10 mm,
// freckles, flexion creases on the palm side of every joint, wrinkles over the
// knuckles, palm lines, nails. `fp_mm` is the pixel footprint on the surface:
// features finer than about a pixel are prefiltered (lines widened and faded,
// fine noise faded) so one texture sample per pixel does not alias.
V3 skinAlbedo(const LinkLook& lk, const V3& pl, const V3& base, float fp_mm) {
  const uint32_t s = lk.seed;
  auto keep = [fp_mm](float scale_mm) { return smoothstepf(0.8f * fp_mm, 2.0f * fp_mm, scale_mm); };
  // A crease profile across a line at distance d: Gaussian of width w, blurred by the pixel.
  auto line = [fp_mm](float d, float w) {
    const float we2 = w * w + 0.25f * fp_mm * fp_mm;
    return std::sqrt(w * w / we2) * std::exp(-(d * d) / we2);
  };
  const float m1 =
      0.65f * vnoise(pl * (1 / 7.0f), s) + 0.35f * vnoise(pl * (1 / 3.3f), s + 5) - 0.5f;
  const float m2 = keep(1.9f) * (vnoise(pl * (1 / 1.9f), s + 11) - 0.5f);
  const float red = vnoise(pl * (1 / 12.0f), s + 23);
  V3 c = base * (1.0f + 0.2f * m1 + 0.12f * m2);
  c.x() *= 1.0f - 0.09f * red;  // redder patches: less blue and green
  c.y() *= 1.0f - 0.06f * red;
  const float kf = keep(1.3f);
  if (kf > 0) {
    const float spot = kf * smoothstepf(0.84f, 0.95f, vnoise(pl * (1 / 1.3f), s + 37));  // freckles
    c = c.cwiseProduct(V3(1 - 0.13f * spot, 1 - 0.11f * spot, 1 - 0.07f * spot));
  }

  float crease = 0, nail = 0, lunula = 0;
  if (lk.forearm) {
    // plain skin
  } else if (lk.palm) {
    const float palmar = smoothstepf(0.1f, 0.6f, pl.z() / 13.0f);
    if (palmar > 0) {
      const V2 p(pl.x() * lk.mirror, pl.y());
      const float wob = 0.9f * (vnoise(V3(p.x() * 0.3f, p.y() * 0.3f, 3.1f), s + 51) - 0.5f);
      for (const auto& pline : palmLines()) {
        if (p.x() < pline.lo.x() || p.y() < pline.lo.y() || p.x() > pline.hi.x() ||
            p.y() > pline.hi.y())
          continue;
        const float d = polylineDistance(pline.pts, p) + wob;
        const float depth =
            pline.depth * (0.7f + 0.6f * vnoise(V3(p.x() * 0.15f, p.y() * 0.15f, 7.3f), s + 57));
        crease = std::max(crease, depth * line(d, pline.width_mm));
      }
      // Minor creases: thin ridges of a low-frequency noise stretched across the
      // palm, so they run mostly sideways like real flexion wrinkles; in patches.
      const float patch =
          smoothstepf(0.45f, 0.7f, vnoise(V3(p.x() / 14.0f, p.y() / 14.0f, 4.1f), s + 63));
      if (patch > 0) {
        const float r =
            1.0f - std::abs(2.0f * vnoise(V3(p.x() / 9.0f, p.y() / 3.5f, 1.7f), s + 61) - 1.0f);
        crease = std::max(crease, 0.22f * patch * keep(0.8f) * smoothstepf(0.93f, 0.99f, r));
      }
      crease *= palmar;
    }
  } else {
    const float L = lk.length;
    const float t = std::clamp(pl.y() / L, 0.0f, 1.0f);
    const float rad = (lk.wb + (lk.wt - lk.wb) * t) * 0.5f;
    const float zn = pl.z() / std::max(rad * lk.sz, 1e-3f);
    const float palmar = smoothstepf(-0.35f, 0.35f, zn);
    const float dorsal = smoothstepf(-0.2f, -0.6f, zn);
    const float wob = 0.6f * (vnoise(V3(pl.x() * 0.35f, pl.z() * 0.35f, 0.5f), s + 71) - 0.5f);
    const float y = pl.y() + wob;
    if (palmar > 0 && y < 6) {
      // Flexion creases on the palm side of the joint at the base; their
      // strength varies across the finger and fades towards its sides.
      const float across = 1 - smoothstepf(0.5f, 0.95f, std::abs(pl.x()) / std::max(rad, 1e-3f));
      const float vary = 0.55f + 0.45f * vnoise(V3(pl.x() * 0.4f, pl.y() * 0.1f, 2.2f), s + 73);
      const float fc =
          std::max(line(y - 1.2f, 0.55f), (lk.leaf ? 0.5f : 0.85f) * line(y - 3.1f, 0.5f));
      crease = std::max(crease, 0.6f * palmar * fc * (0.35f + 0.65f * across) * vary);
    }
    // Wrinkles over the knuckle at the far end (dorsal side).
    if (!lk.leaf && dorsal > 0 && y > L - 8) {
      const float win = smoothstepf(L - 8, L - 4, y) * (1 - smoothstepf(L + 3, L + 6, y));
      const float ring = 0.5f + 0.5f * std::cos(2 * static_cast<float>(M_PI) * (y - L) / 1.8f);
      crease = std::max(crease, 0.35f * keep(0.9f) * dorsal * win * std::pow(ring, 6.0f));
    }
    // Nail on the distal phalanx, dorsal side.
    if (lk.leaf && dorsal > 0) {
      const float y0 = 0.42f * L, y1 = L + 0.5f * lk.wt;
      const float u = pl.x() / (0.78f * rad);
      const float v = (pl.y() - y0) / (y1 - y0);
      const float inside = (1 - smoothstepf(0.8f, 1.0f, std::abs(u))) *
                           smoothstepf(0.0f, 0.08f, v) *
                           (1 - smoothstepf(0.93f, 1.0f, v + 0.25f * u * u));
      nail = dorsal * inside;
      lunula = nail * (1 - smoothstepf(0.12f, 0.2f, v + 0.1f * u * u));
      // The nail fold: a dark rim just outside the nail.
      const float rim = dorsal * (1 - inside) * smoothstepf(1.3f, 0.95f, std::abs(u)) *
                        smoothstepf(-0.1f, 0.02f, v) *
                        (1 - smoothstepf(0.9f, 1.05f, v + 0.25f * u * u));
      crease = std::max(crease, 0.3f * rim);
    }
  }
  c = c.cwiseProduct(V3(1 - 0.55f * crease, 1 - 0.5f * crease, 1 - 0.38f * crease));
  if (nail > 0) {
    V3 nail_bgr(0.62f, 0.64f, 0.86f);
    nail_bgr *= 1.0f + 0.06f * m2;
    nail_bgr = nail_bgr * (1 - 0.6f * lunula) + V3(0.80f, 0.82f, 0.92f) * (0.6f * lunula);
    c = c * (1 - nail) + nail_bgr * nail;
  }
  return c;
}

// ---------------------------------------------------------------------------
// Solids.

// Keeps camera-frame points p with n.p + d <= 0.
struct ClipPlane {
  V3 n{0, 0, 0};
  float d = 0;
};

enum class Shape { RoundCone, Sphere, Slab };

// The palm: the model's boundary polygon, its corners smoothed (Chaikin),
// extruded to the palm thickness with rounded edges; ray marched on its signed
// distance. The 2D distance to the outline is tabulated once on a fine grid.
struct SlabGeometry {
  std::vector<V2> outline;  // smoothed boundary, closed
  float half_thickness = 13, rounding = 9;
  V2 lo, hi;  // outline bounding box
  // Signed distance to the outline (negative inside) on a grid of `cell` mm
  // from `grid_lo`, bilinear in between.
  std::vector<float> grid;
  int gw = 0, gh = 0;
  float cell = 0.25f;
  V2 grid_lo;
};

float polygonSdf(const std::vector<V2>& v, const V2& p) {
  float d = (p - v[0]).squaredNorm();
  float sign = 1;
  const size_t n = v.size();
  for (size_t i = 0, j = n - 1; i < n; j = i, ++i) {
    const V2 e = v[j] - v[i], w = p - v[i];
    const V2 b = w - e * std::clamp(w.dot(e) / e.squaredNorm(), 0.0f, 1.0f);
    d = std::min(d, b.squaredNorm());
    const bool c1 = p.y() >= v[i].y(), c2 = p.y()<v[j].y(), c3 = e.x() * w.y()> e.y() * w.x();
    if ((c1 && c2 && c3) || (!c1 && !c2 && !c3)) sign = -sign;
  }
  return sign * std::sqrt(d);
}

float outlineSdf(const SlabGeometry& g, const V2& p) {
  const float gx = (p.x() - g.grid_lo.x()) / g.cell, gy = (p.y() - g.grid_lo.y()) / g.cell;
  const float cx = std::clamp(gx, 0.0f, static_cast<float>(g.gw - 1) - 1e-3f);
  const float cy = std::clamp(gy, 0.0f, static_cast<float>(g.gh - 1) - 1e-3f);
  const int ix = static_cast<int>(cx), iy = static_cast<int>(cy);
  const float fx = cx - ix, fy = cy - iy;
  const float* r0 = &g.grid[static_cast<size_t>(iy) * g.gw + ix];
  const float* r1 = r0 + g.gw;
  const float v = (r0[0] * (1 - fx) + r0[1] * fx) * (1 - fy) + (r1[0] * (1 - fx) + r1[1] * fx) * fy;
  // Outside the grid: add the distance to it (a lower bound, fine for marching).
  return v + std::hypot(gx - cx, gy - cy) * g.cell;
}

float slabSdf(const SlabGeometry& g, const V3& p) {
  const float r = g.rounding;
  const float qx = outlineSdf(g, V2(p.x(), p.y())) + r;
  const float qy = std::abs(p.z()) - g.half_thickness + r;
  return std::min(std::max(qx, qy), 0.0f) + std::hypot(std::max(qx, 0.0f), std::max(qy, 0.0f)) - r;
}

struct Piece {
  Shape shape = Shape::RoundCone;
  int label = -1;  // link index, or kForearm
  int look = 0;    // index into the LinkLook table (the frame holding the texture)
  M3 M;            // local (scaled link frame) = M * camera + m0
  V3 m0;
  M3 normal_to_camera;  // local gradient -> camera-frame normal (R S^-1)
  M3 link_R_camera;     // texture frame coordinates = link_R_camera * p + link_t
  V3 link_t;
  V3 pa{0, 0, 0}, pb{0, 0, 0};  // round cone / sphere (pa) in local coordinates
  float ra = 0, rb = 0;
  const SlabGeometry* slab = nullptr;
  ClipPlane planes[2];
  int num_planes = 0;
  int x0 = 0, y0 = 0, x1 = -1, y1 = -1;  // pixel bounding box, inclusive
  bool capsule_bound = false;            // screen-space bound: within sr of segment sa-sb
  V2 sa, sb;
  float sr = 0;
};

struct Hit {
  float t = kInf;  // depth along the ray (dir has z = 1, so this is camera z, mm)
  int piece = -1;
  int plane = -1;  // clip plane the ray entered through, -1: the solid's surface
  V3 n_local{0, 0, 0};
  V3 p_local{0, 0, 0};
};

// Ray (origin ro, unit direction rd) against the convex hull of the spheres
// (pa, ra) and (pb, rb) (a "rounded cone"). Entry s_in with its normal; exit
// s_out when asked.
bool roundConeRay(const V3& ro, const V3& rd, const V3& pa, const V3& pb, float ra, float rb,
                  bool need_exit, float& s_in, V3& n_in, float& s_out) {
  const V3 ba = pb - pa, oa = ro - pa, ob = ro - pb;
  const float rr = ra - rb;
  const float m0 = ba.dot(ba), m1 = ba.dot(oa), m2 = ba.dot(rd), m3 = rd.dot(oa), m5 = oa.dot(oa);
  const float m6 = ob.dot(rd), m7 = ob.dot(ob);
  const float d2 = m0 - rr * rr;
  const float k2 = d2 - m2 * m2;
  const float k1 = d2 * m3 - m1 * m2 + m2 * rr * ra;
  const float k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0f - m0 * ra * ra;
  const float h = k1 * k1 - k0 * k2;
  if (h < 0) return false;
  const float sq = std::sqrt(h);
  const float h1 = m3 * m3 - m5 + ra * ra;
  const float h2 = m6 * m6 - m7 + rb * rb;
  bool body_in = false;
  if (std::abs(k2) > 1e-12f) {
    const float t = (-sq - k1) / k2;
    const float y = m1 - ra * rr + t * m2;
    if (y > 0 && y < d2) {
      s_in = t;
      n_in = (d2 * (oa + t * rd) - ba * y).normalized();
      body_in = true;
    }
  }
  if (!body_in) {
    if (std::max(h1, h2) < 0) return false;
    s_in = kInf;
    if (h1 > 0) {
      s_in = -m3 - std::sqrt(h1);
      n_in = (oa + s_in * rd) / ra;
    }
    if (h2 > 0) {
      const float t = -m6 - std::sqrt(h2);
      if (t < s_in) {
        s_in = t;
        n_in = (ob + t * rd) / rb;
      }
    }
  }
  if (need_exit) {
    bool body_out = false;
    if (std::abs(k2) > 1e-12f) {
      const float t = (sq - k1) / k2;
      const float y = m1 - ra * rr + t * m2;
      if (y > 0 && y < d2) {
        s_out = t;
        body_out = true;
      }
    }
    if (!body_out) {
      s_out = -kInf;
      if (h1 > 0) s_out = std::max(s_out, -m3 + std::sqrt(h1));
      if (h2 > 0) s_out = std::max(s_out, -m6 + std::sqrt(h2));
    }
  }
  return true;
}

bool sphereRay(const V3& ro, const V3& rd, const V3& c, float r, float& s_in, V3& n_in,
               float& s_out) {
  const V3 oc = ro - c;
  const float b = oc.dot(rd), cc = oc.dot(oc) - r * r;
  const float h = b * b - cc;
  if (h < 0) return false;
  const float sq = std::sqrt(h);
  s_in = -b - sq;
  s_out = -b + sq;
  n_in = (oc + s_in * rd) / r;
  return true;
}

bool slabRay(const SlabGeometry& g, const V3& ro, const V3& rd, float& s_in, V3& p_hit) {
  // Enter the bounding box, then sphere-trace the signed distance.
  const V3 lo(g.lo.x(), g.lo.y(), -g.half_thickness), hi(g.hi.x(), g.hi.y(), g.half_thickness);
  float t0 = 0, t1 = kInf;
  for (int a = 0; a < 3; ++a) {
    if (std::abs(rd[a]) < 1e-12f) {
      if (ro[a] < lo[a] || ro[a] > hi[a]) return false;
      continue;
    }
    const float inv = 1.0f / rd[a];
    float ta = (lo[a] - ro[a]) * inv, tb = (hi[a] - ro[a]) * inv;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return false;
  }
  float s = t0;
  for (int it = 0; it < 96; ++it) {
    const V3 p = ro + s * rd;
    const float d = slabSdf(g, p);
    if (d < 0.003f) {
      s_in = s;
      p_hit = p;
      return true;
    }
    s += d;
    if (s > t1) return false;
  }
  return false;
}

V3 slabNormal(const SlabGeometry& g, const V3& p) {
  const float e = 0.02f;
  V3 n(slabSdf(g, p + V3(e, 0, 0)) - slabSdf(g, p - V3(e, 0, 0)),
       slabSdf(g, p + V3(0, e, 0)) - slabSdf(g, p - V3(0, e, 0)),
       slabSdf(g, p + V3(0, 0, e)) - slabSdf(g, p - V3(0, 0, e)));
  float len = n.norm();
  return len > 0 ? V3(n / len) : V3(0, 0, 1);
}

// One ray from the camera centre, direction dir (z = 1), against one piece.
bool intersectPiece(const Piece& pc, const V3& dir, Hit& hit) {
  const V3 d = pc.M * dir;
  const float len = d.norm();
  const V3 rd = d / len;
  const V3& ro = pc.m0;
  float s_in = 0, s_out = kInf;
  V3 n_loc(0, 0, 0), p_loc(0, 0, 0);
  const bool need_exit = pc.num_planes > 0;
  // Quadrics are solved from a ray origin moved next to the solid (the point of
  // the ray nearest pa): from the camera centre the terms of the quadratic are
  // ~distance^2 and cancel badly in float at a few metres.
  const float s0 = (pc.pa - ro).dot(rd);
  const V3 ro_near = ro + s0 * rd;
  switch (pc.shape) {
    case Shape::RoundCone:
      if (!roundConeRay(ro_near, rd, pc.pa, pc.pb, pc.ra, pc.rb, need_exit, s_in, n_loc, s_out))
        return false;
      s_in += s0;
      s_out += s0;
      break;
    case Shape::Sphere:
      if (!sphereRay(ro_near, rd, pc.pa, pc.ra, s_in, n_loc, s_out)) return false;
      s_in += s0;
      s_out += s0;
      break;
    case Shape::Slab:
      if (!slabRay(*pc.slab, ro, rd, s_in, p_loc)) return false;
      break;
  }
  float lo = s_in / len, hi = s_out / len;
  int which = -1;
  for (int k = 0; k < pc.num_planes; ++k) {
    const ClipPlane& pl = pc.planes[k];
    const float nd = pl.n.dot(dir);
    if (std::abs(nd) < 1e-9f) {
      if (pl.d > 0) return false;
      continue;
    }
    const float tp = -pl.d / nd;
    if (nd > 0) {
      hi = std::min(hi, tp);
    } else if (tp > lo) {
      lo = tp;
      which = k;
    }
  }
  if (!(lo <= hi) || lo <= 0) return false;
  hit.t = lo;
  hit.plane = which;
  hit.n_local = n_loc;
  hit.p_local = pc.shape == Shape::Slab ? p_loc : V3(ro + (lo * len) * rd);
  return true;
}

V3 hitNormalCamera(const Piece& pc, const Hit& h) {
  if (h.plane >= 0) return pc.planes[h.plane].n;
  V3 nl = pc.shape == Shape::Slab ? slabNormal(*pc.slab, h.p_local) : h.n_local;
  return (pc.normal_to_camera * nl).normalized();
}

// ---------------------------------------------------------------------------
// Background: a textured plane. A desk mat (mottled, speckled, a faint printed
// grid; colour and grid from the seed), and for Clutter skin-coloured blobs and
// finger-like strips lying on it.

struct Blob {
  V2 c;
  float ax = 0, ay = 0, cs = 1, sn = 0;  // semi-axes, orientation
  bool capsule = false;                  // finger-like strip: capsule of radius ay, half-length ax
  float tone = 1;
};

LinkLook plainSkinLook(uint32_t seed) {
  LinkLook lk;
  lk.forearm = true;
  lk.seed = seed;
  return lk;
}

V3 backgroundAlbedoAt(const V2& uv, const V3& base, uint32_t seed, float grid_angle, float grid_mm,
                      const V2& grid_off, const std::vector<Blob>& blobs, const V3& skin) {
  const V3 p3(uv.x(), uv.y(), 0);
  const float lf = 0.6f * vnoise(p3 / 70.0f, seed) + 0.4f * vnoise(p3 / 23.0f, seed + 1) - 0.5f;
  const float mf = vnoise(p3 / 6.0f, seed + 2) - 0.5f;
  const float speck = smoothstepf(0.8f, 0.9f, vnoise(p3 / 2.2f, seed + 3));
  V3 c = base * (1 + 0.35f * lf + 0.12f * mf - 0.25f * speck);
  const float gc = std::cos(grid_angle), gs = std::sin(grid_angle);
  const V2 g((uv.x() * gc - uv.y() * gs) + grid_off.x(),
             (uv.x() * gs + uv.y() * gc) + grid_off.y());
  float line = 0;
  for (int a = 0; a < 2; ++a) {
    const float v = g[a] / grid_mm;
    const float dl = std::abs(v - std::round(v)) * grid_mm;
    const bool bold = static_cast<int>(std::lround(v)) % 5 == 0;
    line = std::max(line, (bold ? 0.4f : 0.2f) * std::exp(-dl * dl / (bold ? 1.2f : 0.5f)));
  }
  c *= 1 - line;
  for (const auto& b : blobs) {
    const V2 d = uv - b.c;
    const V2 l(d.x() * b.cs + d.y() * b.sn, -d.x() * b.sn + d.y() * b.cs);
    float inside;  // 1 on the centre line, 0 at the rim
    if (b.capsule) {
      const float lx = std::max(std::abs(l.x()) - b.ax, 0.0f);
      inside = 1 - std::hypot(lx, l.y()) / b.ay;
    } else {
      inside = 1 - std::hypot(l.x() / b.ax, l.y() / b.ay);
    }
    if (inside <= 0) continue;
    // A dome: darker towards the rim, like a rounded skin-coloured object.
    const float dome = std::sqrt(std::min(1.0f, inside * 2.0f));
    c = skinAlbedo(plainSkinLook(seed + 77), V3(uv.x(), uv.y(), b.tone * 10), skin, 0.5f) *
        (b.tone * (0.55f + 0.45f * dome));
  }
  return c;
}

// Per pixel and sample: the N x N stratified offsets inside a pixel.
inline double sampleOffset(int s, int N) { return (s + 0.5) / N - 0.5; }

cv::Mat makeBackground(const Camera& cam, const RenderSettings& st,
                       const std::vector<V3>& sample_dirs) {
  const BackgroundSpec& bg = st.background;
  cv::Mat alb(cam.height, cam.width, CV_32FC3);
  if (bg.kind == BackgroundKind::Flat) {
    alb.setTo(cv::Scalar(bg.flat_bgr[0], bg.flat_bgr[1], bg.flat_bgr[2]));
    return alb;
  }
  const uint32_t seed = hash32(static_cast<uint32_t>(st.seed) ^
                               hash32(static_cast<uint32_t>(st.seed >> 32) + 0x5bd1e995U));
  auto rnd = [&](uint32_t k) {
    return static_cast<float>(hash32(seed ^ (k * 0x9e3779b9U)) >> 8) / 16777216.0f;
  };
  static const V3 palettes[] = {V3(0.50f, 0.46f, 0.40f), V3(0.40f, 0.47f, 0.41f),
                                V3(0.47f, 0.47f, 0.47f), V3(0.46f, 0.42f, 0.32f),
                                V3(0.36f, 0.38f, 0.44f)};
  const V3 base = palettes[hash32(seed + 1) % 5];
  const float grid_angle = rnd(3) * 3.14159f;
  const float grid_mm = 20 + 15 * rnd(4);
  const V2 grid_off(rnd(5) * 100, rnd(6) * 100);
  const Eigen::Vector3d nrm = bg.normal_camera.normalized();
  const Eigen::Vector3d e1 = nrm.unitOrthogonal(), e2 = nrm.cross(e1);
  const Eigen::Vector3d origin = nrm * bg.offset_mm;
  std::vector<Blob> blobs;
  if (bg.kind == BackgroundKind::Clutter) {
    Eigen::Vector3d cc = bg.clutter_centre_camera;
    cc -= nrm * (nrm.dot(cc) - bg.offset_mm);  // onto the plane
    const V2 c0(static_cast<float>((cc - origin).dot(e1)),
                static_cast<float>((cc - origin).dot(e2)));
    // Sizes as seen on a plane ~0.85 m away: blobs 8-20 cm, finger-like strips
    // 10-18 cm long and 2.5-3.5 cm wide (at that distance they look finger-sized).
    for (uint32_t i = 0; i < 12; ++i) {
      Blob b;
      const float ang = rnd(100 + i) * 6.2832f;
      b.cs = std::cos(ang);
      b.sn = std::sin(ang);
      b.capsule = i % 2 == 0;
      b.c = c0 + V2((rnd(200 + i) - 0.5f) * 700, (rnd(300 + i) - 0.5f) * 520);
      b.ax = b.capsule ? 50 + 40 * rnd(400 + i) : 40 + 60 * rnd(400 + i);
      b.ay = b.capsule ? 13 + 5 * rnd(500 + i) : 30 + 40 * rnd(500 + i);
      b.tone = 0.85f + 0.25f * rnd(600 + i);
      blobs.push_back(b);
    }
  }
  const V3 skin(st.skin_bgr[0], st.skin_bgr[1], st.skin_bgr[2]);
  const int N = std::max(1, st.supersample);
  for (int y = 0; y < cam.height; ++y) {
    cv::Vec3f* row = alb.ptr<cv::Vec3f>(y);
    for (int x = 0; x < cam.width; ++x) {
      V3 acc(0, 0, 0);
      for (int sy = 0; sy < N; ++sy)
        for (int sx = 0; sx < N; ++sx) {
          Eigen::Vector3d dir;
          if (!sample_dirs.empty())
            dir = sample_dirs[(static_cast<size_t>(y) * N + sy) * cam.width * N +
                              static_cast<size_t>(x) * N + sx]
                      .cast<double>();
          else
            dir = Eigen::Vector3d((x + sampleOffset(sx, N) - cam.cx) / cam.fx,
                                  (y + sampleOffset(sy, N) - cam.cy) / cam.fy, 1);
          const double nd = nrm.dot(dir);
          if (std::abs(nd) < 1e-9 || bg.offset_mm / nd <= 0) {  // the ray never meets the plane
            acc += base * 0.5f;
            continue;
          }
          const Eigen::Vector3d q = dir * (bg.offset_mm / nd);
          const V2 uv(static_cast<float>((q - origin).dot(e1)),
                      static_cast<float>((q - origin).dot(e2)));
          acc += backgroundAlbedoAt(uv, base, seed, grid_angle, grid_mm, grid_off, blobs, skin);
        }
      acc /= static_cast<float>(N * N);
      row[x] = cv::Vec3f(acc.x(), acc.y(), acc.z());
    }
  }
  return alb;
}

std::vector<LinkLook> makeLooks(const HandModel& model) {
  std::vector<LinkLook> looks;
  const int n = static_cast<int>(model.links.size());
  std::vector<int> nchild(n, 0);
  for (const auto& l : model.links)
    if (l.parent >= 0) ++nchild[l.parent];
  for (int i = 0; i < n; ++i) {
    const Link& l = model.links[i];
    LinkLook lk;
    lk.palm = l.parent < 0;
    lk.leaf = nchild[i] == 0;
    lk.length = static_cast<float>(l.length_mm);
    lk.wb = static_cast<float>(l.width_base_mm);
    lk.wt = static_cast<float>(l.width_tip_mm);
    lk.sz = static_cast<float>(l.thickness_mm / std::max(l.width_base_mm, l.width_tip_mm));
    lk.mirror = model.side == Side::Right ? 1.0f : -1.0f;
    // The skin pattern does not depend on the sequence seed (the same hand in
    // every sequence); each link has its own pattern.
    lk.seed = 1013U * static_cast<uint32_t>(i + 1);
    looks.push_back(lk);
  }
  looks.push_back(plainSkinLook(99991U));  // the forearm
  return looks;
}

SlabGeometry makeSlab(const HandModel& model) {
  SlabGeometry g;
  const Link& palm = model.links[0];
  std::vector<V2> poly;
  for (const auto& p : palm.boundary)
    poly.emplace_back(static_cast<float>(p.x()), static_cast<float>(p.y()));
  // Chaikin corner cutting: a smooth outline inside the polygon's hull.
  for (int it = 0; it < 4; ++it) {
    std::vector<V2> next;
    for (size_t i = 0; i < poly.size(); ++i) {
      const V2& a = poly[i];
      const V2& b = poly[(i + 1) % poly.size()];
      next.push_back(0.75f * a + 0.25f * b);
      next.push_back(0.25f * a + 0.75f * b);
    }
    poly = std::move(next);
  }
  g.outline = poly;
  g.lo = V2(kInf, kInf);
  g.hi = V2(-kInf, -kInf);
  for (const auto& p : g.outline) {
    g.lo = g.lo.cwiseMin(p);
    g.hi = g.hi.cwiseMax(p);
  }
  g.half_thickness = static_cast<float>(palm.thickness_mm / 2);
  g.rounding = std::min(0.8f * g.half_thickness, 11.0f);
  g.grid_lo = g.lo - V2::Constant(3);
  g.gw = static_cast<int>(std::ceil((g.hi.x() - g.lo.x() + 6) / g.cell)) + 1;
  g.gh = static_cast<int>(std::ceil((g.hi.y() - g.lo.y() + 6) / g.cell)) + 1;
  g.grid.resize(static_cast<size_t>(g.gw) * g.gh);
  for (int y = 0; y < g.gh; ++y)
    for (int x = 0; x < g.gw; ++x)
      g.grid[static_cast<size_t>(y) * g.gw + x] =
          polygonSdf(g.outline, g.grid_lo + V2(x * g.cell, y * g.cell));
  return g;
}

// ---------------------------------------------------------------------------
// The scene of one state.

struct Scene {
  std::vector<Piece> pieces;
  int x0 = 0, y0 = 0, x1 = -1, y1 = -1;  // union of the piece boxes
};

M3 toF(const Eigen::Matrix3d& m) { return m.cast<float>(); }
V3 toF(const Eigen::Vector3d& v) { return v.cast<float>(); }

// Pieces in `row` whose box holds pixel (x, y) and that pass the screen-space bound.
int candidates(const Scene& sc, const std::vector<int>& row, int x, int y, int* out) {
  int n = 0;
  for (int i : row) {
    const Piece& pc = sc.pieces[i];
    if (x < pc.x0 || x > pc.x1) continue;
    if (pc.capsule_bound) {
      const V2 p(static_cast<float>(x), static_cast<float>(y));
      const V2 e = pc.sb - pc.sa, w = p - pc.sa;
      const float el = e.squaredNorm();
      const float t = el > 0 ? std::clamp(w.dot(e) / el, 0.0f, 1.0f) : 0.0f;
      if ((w - e * t).squaredNorm() > pc.sr * pc.sr) continue;
    }
    out[n++] = i;
  }
  return n;
}

void rowPieces(const Scene& sc, int y, std::vector<int>& row) {
  row.clear();
  for (size_t i = 0; i < sc.pieces.size(); ++i)
    if (y >= sc.pieces[i].y0 && y <= sc.pieces[i].y1) row.push_back(static_cast<int>(i));
}

Hit nearestHit(const Scene& sc, const int* cand, int n, const V3& dir) {
  Hit best;
  for (int i = 0; i < n; ++i) {
    Hit h;
    if (intersectPiece(sc.pieces[cand[i]], dir, h) && h.t < best.t) {
      best = h;
      best.piece = cand[i];
    }
  }
  return best;
}

}  // namespace

namespace detail {
struct RendererData {
  std::vector<LinkLook> looks;
  SlabGeometry slab;
  cv::Mat background_albedo;    // CV_32FC3
  std::vector<V3> sample_dirs;  // distorted cameras only: one ray per colour sample
  std::vector<V3> centre_dirs;  // distorted cameras only: one ray per pixel centre
};
}  // namespace detail

namespace {

// What the centre rays count for the truth.
struct TruthCounts {
  cv::Mat labels, depth;
  std::vector<int> covered, visible;
  std::vector<std::vector<int>> occ;  // [link][occluder]; column n: the forearm
  std::vector<double> depth_sum;
  TruthCounts(int h, int w, int n)
      : labels(h, w, CV_32SC1, cv::Scalar(-1)),
        depth(h, w, CV_32FC1, cv::Scalar(0)),
        covered(n, 0),
        visible(n, 0),
        occ(n, std::vector<int>(n + 1, 0)),
        depth_sum(n, 0) {}
};

// Everything one render needs, by reference.
struct Ctx {
  const HandModel& model;
  const Camera& cam;
  const RenderSettings& st;
  const detail::RendererData& d;

  V3 sampleDir(int x, int y, int sx, int sy, int N) const {
    if (!d.sample_dirs.empty())
      return d.sample_dirs[(static_cast<size_t>(y) * N + sy) * cam.width * N +
                           static_cast<size_t>(x) * N + sx];
    return V3(static_cast<float>((x + sampleOffset(sx, N) - cam.cx) / cam.fx),
              static_cast<float>((y + sampleOffset(sy, N) - cam.cy) / cam.fy), 1.0f);
  }
  V3 centreDir(int x, int y) const {
    if (!d.centre_dirs.empty()) return d.centre_dirs[static_cast<size_t>(y) * cam.width + x];
    return V3(static_cast<float>((x - cam.cx) / cam.fx), static_cast<float>((y - cam.cy) / cam.fy),
              1.0f);
  }
  V3 dirAt(const Eigen::Vector2d& px) const {
    if (!cam.hasDistortion())
      return V3(static_cast<float>((px.x() - cam.cx) / cam.fx),
                static_cast<float>((px.y() - cam.cy) / cam.fy), 1.0f);
    return cam.unproject(px).cast<float>();
  }

  void setBounds(Piece& pc, const Eigen::Affine3d& camera_T_local, const Eigen::Vector3d& lo,
                 const Eigen::Vector3d& hi) const {
    double u0 = 1e30, v0 = 1e30, u1 = -1e30, v1 = -1e30;
    for (int k = 0; k < 8; ++k) {
      const Eigen::Vector3d c((k & 1) ? hi.x() : lo.x(), (k & 2) ? hi.y() : lo.y(),
                              (k & 4) ? hi.z() : lo.z());
      const Eigen::Vector3d p = camera_T_local * c;
      if (p.z() < 1.0) {  // reaches behind the camera: test every pixel
        pc.x0 = 0;
        pc.y0 = 0;
        pc.x1 = cam.width - 1;
        pc.y1 = cam.height - 1;
        return;
      }
      const Eigen::Vector2d w = cam.project(p);
      u0 = std::min(u0, w.x());
      v0 = std::min(v0, w.y());
      u1 = std::max(u1, w.x());
      v1 = std::max(v1, w.y());
    }
    const double m = cam.hasDistortion() ? 3.0 : 1.0;  // sub-samples reach +-0.5 px
    pc.x0 = std::max(0, static_cast<int>(std::floor(std::max(u0 - m, -1.0))));
    pc.y0 = std::max(0, static_cast<int>(std::floor(std::max(v0 - m, -1.0))));
    pc.x1 = std::min(cam.width - 1, static_cast<int>(std::ceil(std::min(u1 + m, cam.width + 1.0))));
    pc.y1 =
        std::min(cam.height - 1, static_cast<int>(std::ceil(std::min(v1 + m, cam.height + 1.0))));
  }

  // A conservative screen-space capsule around a round cone or sphere: the
  // projection of the hull of two spheres lies in the hull of their projections.
  void addCapsuleBound(Piece& pc, const Eigen::Affine3d& camera_T_local) const {
    if (cam.hasDistortion()) return;
    const Eigen::Vector3d a = camera_T_local * pc.pa.cast<double>(),
                          b = camera_T_local * pc.pb.cast<double>();
    const double scale = camera_T_local.linear().colwise().norm().maxCoeff();
    const double rw = std::max(pc.ra, pc.rb) * scale;
    const double zmin = std::min(a.z(), b.z()) - rw;
    if (zmin < 5) return;
    pc.sa = cam.project(a).cast<float>();
    pc.sb = cam.project(b).cast<float>();
    // Off-axis spheres project to ellipses stretched by up to 1/cos of the view
    // angle; 1.35 covers a 60 degree field with room to spare.
    pc.sr = static_cast<float>(1.35 * std::max(cam.fx, cam.fy) * rw / zmin + 2.0);
    pc.capsule_bound = true;
  }

  Scene buildScene(const HandState& state) const;
  V3 shade(const Scene& sc, const Hit& h, const V3& dir, const Lighting& light,
           const V3& to_light) const;
  void pixelPass(const Scene& sc, const Lighting& light, const cv::Mat& bg_lit, cv::Mat& colour,
                 TruthCounts* truth, bool want_colour = true) const;
  Hit castInScene(const Scene& sc, const Eigen::Vector2d& px,
                  int only_label = kNoLabelFilter) const;
};

Eigen::Affine3d scaledFrame(const Eigen::Isometry3d& camera_T_link, double sz) {
  Eigen::Affine3d T = Eigen::Affine3d::Identity();
  T.linear() = camera_T_link.linear() * Eigen::Vector3d(1, 1, sz).asDiagonal();
  T.translation() = camera_T_link.translation();
  return T;  // scaled-local point -> camera
}

Scene Ctx::buildScene(const HandState& state) const {
  Scene sc;
  const Pose pose = forwardKinematics(model, state);
  const int n = static_cast<int>(model.links.size());
  std::vector<std::vector<int>> children(n);
  for (int i = 0; i < n; ++i)
    if (model.links[i].parent >= 0) children[model.links[i].parent].push_back(i);
  auto enabled = [&](int i) {
    return st.link_mask.empty() || (i < static_cast<int>(st.link_mask.size()) && st.link_mask[i]);
  };
  auto yAxis = [&](int i) { return Eigen::Vector3d(pose.camera_T_link[i].linear().col(1)); };
  // The plane through a joint that bisects the two bones: the parent keeps the
  // side n.(p - c) <= 0, the child the other. With equal joint radii the halves
  // meet exactly, so the knuckle is one smooth sphere and no surface is shared.
  auto bisector = [&](int parent, int child, bool keep_parent) {
    const Eigen::Vector3d c = pose.camera_T_link[child].translation();
    const Eigen::Vector3d nn = (yAxis(parent) + yAxis(child)).normalized();
    ClipPlane p;
    p.n = toF(keep_parent ? nn : Eigen::Vector3d(-nn));
    p.d = static_cast<float>(keep_parent ? -nn.dot(c) : nn.dot(c));
    return p;
  };
  // The thumb's metacarpal grows out of the palm (the thenar bulge); fingers
  // meet the palm at a knuckle.
  auto fingerLike = [&](int i) { return model.links[i].chain != "thumb"; };
  auto setFrame = [&](Piece& pc, const Eigen::Isometry3d& camera_T_link, double sz) {
    const Eigen::Matrix3d Sinv = Eigen::Vector3d(1, 1, 1 / sz).asDiagonal();
    const Eigen::Matrix3d Rt = camera_T_link.linear().transpose();
    pc.M = toF(Eigen::Matrix3d(Sinv * Rt));
    pc.m0 = toF(Eigen::Vector3d(-(Sinv * Rt * camera_T_link.translation())));
    pc.normal_to_camera = toF(Eigen::Matrix3d(camera_T_link.linear() * Sinv));
  };
  // Rt starts as zeros: at -O1 with the sanitizers (preset asan) GCC 12 took
  // Eigen's aliasing check of the transpose, which only compares addresses,
  // for a read of the uninitialised destination (-Wmaybe-uninitialized).
  auto setTexFrame = [&](Piece& pc, const Eigen::Isometry3d& camera_T_tex) {
    Eigen::Matrix3d Rt = Eigen::Matrix3d::Zero();
    Rt = camera_T_tex.linear().transpose();
    pc.link_R_camera = toF(Rt);
    pc.link_t = toF(Eigen::Vector3d(-(Rt * camera_T_tex.translation())));
  };

  for (int i = 0; i < n; ++i) {
    if (!enabled(i)) continue;
    const Link& l = model.links[i];
    const Eigen::Isometry3d& T = pose.camera_T_link[i];
    if (l.parent < 0) {
      Piece pc;
      pc.shape = Shape::Slab;
      pc.label = i;
      pc.look = i;
      pc.slab = &d.slab;
      setFrame(pc, T, 1.0);
      setTexFrame(pc, T);
      setBounds(pc, scaledFrame(T, 1.0),
                Eigen::Vector3d(d.slab.lo.x(), d.slab.lo.y(), -d.slab.half_thickness),
                Eigen::Vector3d(d.slab.hi.x(), d.slab.hi.y(), d.slab.half_thickness));
      sc.pieces.push_back(pc);
      // Knuckles: the palm side of each finger's base sphere belongs to the palm.
      for (int c : children[i]) {
        if (!fingerLike(c)) continue;
        const Link& cl = model.links[c];
        const double sz = cl.thickness_mm / std::max(cl.width_base_mm, cl.width_tip_mm);
        Piece k;
        k.shape = Shape::Sphere;
        k.label = i;
        k.look = i;
        k.ra = k.rb = static_cast<float>(cl.width_base_mm / 2);
        setFrame(k, pose.camera_T_link[c], sz);
        setTexFrame(k, T);
        k.planes[0] = bisector(i, c, true);
        k.num_planes = 1;
        const Eigen::Vector3d rr = Eigen::Vector3d::Constant(k.ra);
        const Eigen::Affine3d TL = scaledFrame(pose.camera_T_link[c], sz);
        setBounds(k, TL, -rr, rr);
        addCapsuleBound(k, TL);
        sc.pieces.push_back(k);
      }
      // The forearm is not a link: only in full renders (a masked render shows
      // links alone).
      if (st.forearm_length_mm > 0 && st.link_mask.empty()) {
        Piece f;
        f.shape = Shape::RoundCone;
        f.label = kForearm;
        f.look = n;  // the look after the links
        const double sz = 0.62;
        f.pa = V3(0, -12, 0);
        f.pb = V3(0, -static_cast<float>(st.forearm_length_mm), 0);
        f.ra = 28;
        f.rb = 33;
        setFrame(f, T, sz);
        setTexFrame(f, T);
        const Eigen::Affine3d TL = scaledFrame(T, sz);
        setBounds(f, TL, Eigen::Vector3d(-f.rb, f.pb.y() - f.rb, -f.rb),
                  Eigen::Vector3d(f.rb, f.pa.y() + f.ra, f.rb));
        addCapsuleBound(f, TL);
        sc.pieces.push_back(f);
      }
      continue;
    }
    const double sz = l.thickness_mm / std::max(l.width_base_mm, l.width_tip_mm);
    Piece pc;
    pc.shape = Shape::RoundCone;
    pc.label = i;
    pc.look = i;
    pc.ra = static_cast<float>(l.width_base_mm / 2);
    pc.rb = static_cast<float>(l.width_tip_mm / 2);
    const bool leaf = children[i].empty();
    // A fingertip ends at the tip keypoint: its end sphere sits one radius short.
    const double end =
        leaf ? std::max(l.length_mm - l.width_tip_mm / 2, 0.3 * l.length_mm) : l.length_mm;
    pc.pb = V3(0, static_cast<float>(end), 0);
    setFrame(pc, T, sz);
    setTexFrame(pc, T);
    if (model.links[l.parent].parent >= 0 || fingerLike(i))
      pc.planes[pc.num_planes++] = bisector(l.parent, i, false);
    if (children[i].size() == 1) pc.planes[pc.num_planes++] = bisector(i, children[i][0], true);
    const double rmax = std::max(pc.ra, pc.rb);
    const Eigen::Affine3d TL = scaledFrame(T, sz);
    setBounds(pc, TL, Eigen::Vector3d(-rmax, -pc.ra, -rmax),
              Eigen::Vector3d(rmax, end + pc.rb, rmax));
    addCapsuleBound(pc, TL);
    sc.pieces.push_back(pc);
  }
  for (const auto& pc : sc.pieces) {
    if (pc.x1 < pc.x0 || pc.y1 < pc.y0) continue;
    if (sc.x1 < sc.x0) {
      sc.x0 = pc.x0;
      sc.y0 = pc.y0;
      sc.x1 = pc.x1;
      sc.y1 = pc.y1;
    } else {
      sc.x0 = std::min(sc.x0, pc.x0);
      sc.y0 = std::min(sc.y0, pc.y0);
      sc.x1 = std::max(sc.x1, pc.x1);
      sc.y1 = std::max(sc.y1, pc.y1);
    }
  }
  return sc;
}

V3 Ctx::shade(const Scene& sc, const Hit& h, const V3& dir, const Lighting& light,
              const V3& to_light) const {
  const Piece& pc = sc.pieces[h.piece];
  V3 n = hitNormalCamera(pc, h);
  const V3 p = h.t * dir;
  const V3 view = -p.normalized();
  if (n.dot(view) < 0) n = -n;  // a clip face seen from behind (numerical sliver)
  V3 albedo;
  if (!st.flat_link_bgr.empty()) {
    const size_t idx = pc.label >= 0 ? static_cast<size_t>(pc.label) : 0;
    const cv::Vec3f& f = st.flat_link_bgr[std::min(idx, st.flat_link_bgr.size() - 1)];
    albedo = V3(f[0], f[1], f[2]);
  } else {
    const V3 base(st.skin_bgr[0], st.skin_bgr[1], st.skin_bgr[2]);
    // Pixel footprint on the surface, mm (grows on surfaces seen at a slant).
    const float fp = h.t / static_cast<float>(cam.fx) / std::max(0.3f, n.dot(view));
    albedo = st.texture
                 ? skinAlbedo(d.looks[pc.look], V3(pc.link_R_camera * p + pc.link_t), base, fp)
                 : base;
  }
  // Skin: wrapped diffuse (light bleeds a little past the terminator) and a weak sheen.
  const float ndl = n.dot(to_light);
  const float wrap = 0.25f;
  const float diff = std::max(0.0f, (ndl + wrap) / (1 + wrap));
  const float k = static_cast<float>(light.ambient) + static_cast<float>(light.intensity) * diff;
  float spec = 0;
  if (st.flat_link_bgr.empty()) {
    const V3 hv = (to_light + view).normalized();
    spec = 0.05f * std::pow(std::max(0.0f, n.dot(hv)), 20.0f) * static_cast<float>(light.intensity);
  }
  return albedo * k + V3::Constant(spec);
}

// Two passes over the pixels the scene may cover. First a ray through every
// pixel centre (its hits give the truth when `truth` is set). Then the colour:
// where the pixel and its 8 neighbours all see the same surface the pixel is
// shaded once, at the centre (the texture is prefiltered to the pixel); all
// other pixels (silhouettes, occlusion edges, creases between pieces) are
// supersampled with N x N sub-sample rays.
void Ctx::pixelPass(const Scene& sc, const Lighting& light, const cv::Mat& bg_lit, cv::Mat& colour,
                    TruthCounts* truth, bool want_colour) const {
  if (want_colour) bg_lit.copyTo(colour);
  if (sc.x1 < sc.x0) return;
  const int N = std::max(1, st.supersample);
  const float inv = 1.0f / static_cast<float>(N * N);
  const V3 to_light = toF(Eigen::Vector3d(light.to_light_camera.normalized()));
  const int n = static_cast<int>(model.links.size());
  const int RW = sc.x1 - sc.x0 + 1, RH = sc.y1 - sc.y0 + 1;
  std::vector<Hit> centre(static_cast<size_t>(RW) * RH);  // piece -1: nothing
  std::vector<int> row, cand(sc.pieces.size() + 1);
  std::vector<std::pair<int, float>> hits;  // (label, nearest t of that label) at the centre
  for (int y = sc.y0; y <= sc.y1; ++y) {
    rowPieces(sc, y, row);
    if (row.empty()) continue;
    int* lab = truth ? truth->labels.ptr<int>(y) : nullptr;
    float* dep = truth ? truth->depth.ptr<float>(y) : nullptr;
    for (int x = sc.x0; x <= sc.x1; ++x) {
      const int nc = candidates(sc, row, x, y, cand.data());
      if (nc == 0) continue;
      const V3 dc = centreDir(x, y);
      Hit& hc = centre[static_cast<size_t>(y - sc.y0) * RW + (x - sc.x0)];
      hits.clear();
      for (int k = 0; k < nc; ++k) {
        Hit h;
        if (!intersectPiece(sc.pieces[cand[k]], dc, h)) continue;
        h.piece = cand[k];
        if (truth) {
          const int label = sc.pieces[cand[k]].label;
          auto it = std::find_if(hits.begin(), hits.end(),
                                 [&](const auto& q) { return q.first == label; });
          if (it == hits.end())
            hits.emplace_back(label, h.t);
          else
            it->second = std::min(it->second, h.t);
        }
        if (h.t < hc.t) hc = h;
      }
      if (truth && hc.piece >= 0) {
        const int near_label = sc.pieces[hc.piece].label;
        for (const auto& [label, t] : hits) {
          if (label < 0) continue;
          ++truth->covered[label];
          if (label != near_label) ++truth->occ[label][near_label >= 0 ? near_label : n];
        }
        if (near_label >= 0) {
          ++truth->visible[near_label];
          truth->depth_sum[near_label] += hc.t;
          lab[x] = near_label;
          dep[x] = hc.t;
        }
      }
    }
  }
  if (!want_colour) return;
  auto at = [&](int x, int y) -> const Hit* {
    if (x < sc.x0 || x > sc.x1 || y < sc.y0 || y > sc.y1) return nullptr;
    return &centre[static_cast<size_t>(y - sc.y0) * RW + (x - sc.x0)];
  };
  std::vector<Hit> sub(static_cast<size_t>(N * N));
  for (int y = sc.y0; y <= sc.y1; ++y) {
    rowPieces(sc, y, row);
    if (row.empty()) continue;
    cv::Vec3f* o = colour.ptr<cv::Vec3f>(y);
    const cv::Vec3f* bg = bg_lit.ptr<cv::Vec3f>(y);
    for (int x = sc.x0; x <= sc.x1; ++x) {
      const Hit& hc = *at(x, y);
      bool uniform = hc.piece >= 0;
      for (int dy = -1; dy <= 1 && uniform; ++dy)
        for (int dx = -1; dx <= 1 && uniform; ++dx) {
          const Hit* q = at(x + dx, y + dy);
          uniform = q && q->piece == hc.piece && q->plane == hc.plane;
        }
      if (uniform) {
        const V3 s = shade(sc, hc, centreDir(x, y), light, to_light);
        o[x] = cv::Vec3f(s.x(), s.y(), s.z());
        continue;
      }
      const int nc = candidates(sc, row, x, y, cand.data());
      if (nc == 0) continue;
      int misses = 0;
      V3 acc(0, 0, 0);
      for (int sy = 0, i = 0; sy < N; ++sy)
        for (int sx = 0; sx < N; ++sx, ++i) {
          const V3 dir = sampleDir(x, y, sx, sy, N);
          sub[i] = nearestHit(sc, cand.data(), nc, dir);
          if (sub[i].piece < 0)
            ++misses;
          else
            acc += shade(sc, sub[i], dir, light, to_light);
        }
      if (misses == N * N) continue;
      const cv::Vec3f b = bg[x];
      acc += static_cast<float>(misses) * V3(b[0], b[1], b[2]);
      acc *= inv;
      o[x] = cv::Vec3f(acc.x(), acc.y(), acc.z());
    }
  }
}

Hit Ctx::castInScene(const Scene& sc, const Eigen::Vector2d& px, int only_label) const {
  const int x = static_cast<int>(std::lround(px.x())), y = static_cast<int>(std::lround(px.y()));
  std::vector<int> row, cand(sc.pieces.size() + 1);
  rowPieces(sc, y, row);
  int nc = candidates(sc, row, x, y, cand.data());
  if (only_label != kNoLabelFilter)
    nc = static_cast<int>(std::remove_if(cand.begin(), cand.begin() + nc,
                                         [&](int i) { return sc.pieces[i].label != only_label; }) -
                          cand.begin());
  return nearestHit(sc, cand.data(), nc, dirAt(px));
}

}  // namespace

HandRenderer::HandRenderer(const HandModel& model, const Camera& camera,
                           const RenderSettings& settings)
    : model_(model), camera_(camera), settings_(settings) {
  if (model_.links.empty() || model_.links[0].parent >= 0)
    throw InputError(model_.source + ": renderer: the first link must be the root (palm)");
  if (camera_.width <= 0 || camera_.height <= 0)
    throw InputError("renderer: camera image size must be positive");
  if (settings_.supersample < 1 || settings_.supersample > 8)
    throw InputError("renderer: supersample must be in 1..8, got " +
                     std::to_string(settings_.supersample));
  if (!settings_.flat_link_bgr.empty() && settings_.flat_link_bgr.size() < model_.links.size())
    throw InputError("renderer: flat_link_bgr needs one colour per link");
  auto d = std::make_shared<detail::RendererData>();
  d->looks = makeLooks(model_);
  d->slab = makeSlab(model_);
  if (camera_.hasDistortion()) {
    // Undistorting every ray is iterative: do it once per renderer.
    const int N = settings_.supersample, W = camera_.width, H = camera_.height;
    d->sample_dirs.resize(static_cast<size_t>(W) * H * N * N);
    d->centre_dirs.resize(static_cast<size_t>(W) * H);
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) {
        d->centre_dirs[static_cast<size_t>(y) * W + x] =
            camera_.unproject(Eigen::Vector2d(x, y)).cast<float>();
        for (int sy = 0; sy < N; ++sy)
          for (int sx = 0; sx < N; ++sx)
            d->sample_dirs[(static_cast<size_t>(y) * N + sy) * W * N + static_cast<size_t>(x) * N +
                           sx] =
                camera_.unproject(Eigen::Vector2d(x + sampleOffset(sx, N), y + sampleOffset(sy, N)))
                    .cast<float>();
      }
  }
  d->background_albedo = makeBackground(camera_, settings_, d->sample_dirs);
  data_ = d;
}

const cv::Mat& HandRenderer::backgroundAlbedo() const { return data_->background_albedo; }

RayHit HandRenderer::castRay(const HandState& state, const Eigen::Vector2d& px) const {
  Ctx c{model_, camera_, settings_, *data_};
  const Scene sc = c.buildScene(state);
  const Hit h = c.castInScene(sc, px);
  RayHit out;
  if (h.piece >= 0) {
    out.any = true;
    out.link = sc.pieces[h.piece].label >= 0 ? sc.pieces[h.piece].label : -1;
    out.depth_mm = h.t;
  }
  return out;
}

RenderResult HandRenderer::render(const HandState& state, const Lighting& light,
                                  uint64_t frame_seed,
                                  const std::vector<HandState>& blur_states) const {
  const auto t0 = std::chrono::steady_clock::now();
  Ctx c{model_, camera_, settings_, *data_};
  const int W = camera_.width, H = camera_.height;
  const int n = static_cast<int>(model_.links.size());
  RenderResult out;
  const Scene sc = c.buildScene(state);

  // Background lit by the same light as the hand.
  const Eigen::Vector3d L = light.to_light_camera.normalized();
  const double bg_k =
      light.ambient +
      light.intensity * std::max(0.0, settings_.background.normal_camera.normalized().dot(L));
  cv::Mat bg_lit = data_->background_albedo * bg_k;

  // Colour and truth in one pass; with motion blur the colour is the average
  // over the sub-frame poses and the truth that of `state`.
  TruthCounts tc(H, W, n);
  cv::Mat colour;
  c.pixelPass(sc, light, bg_lit, colour, &tc, blur_states.empty());
  if (!blur_states.empty()) {
    colour = cv::Mat::zeros(H, W, CV_32FC3);
    cv::Mat one;
    for (const auto& s : blur_states) {
      c.pixelPass(c.buildScene(s), light, bg_lit, one, nullptr);
      colour += one;
    }
    colour /= static_cast<double>(blur_states.size());
  }
  out.labels = tc.labels;
  out.depth = tc.depth;
  out.covered_px = tc.covered;
  out.visible_px = tc.visible;
  const auto& occ = tc.occ;
  const auto& depth_sum = tc.depth_sum;
  out.occluder_px.resize(n);
  for (int j = 0; j < n; ++j) out.occluder_px[j].assign(occ[j].begin(), occ[j].begin() + n);

  // Truth visibility per link.
  out.links.resize(n);
  for (int j = 0; j < n; ++j) {
    LinkVisibility& lv = out.links[j];
    lv.visible =
        out.covered_px[j] > 0 ? static_cast<double>(out.visible_px[j]) / out.covered_px[j] : 0.0;
    std::vector<std::pair<int, int>> by;
    for (int k = 0; k < n; ++k)
      if (occ[j][k] > 0 && occ[j][k] > settings_.occluder_min_fraction * out.covered_px[j])
        by.emplace_back(occ[j][k], k);
    std::sort(by.begin(), by.end(), [](const auto& a, const auto& b) {
      return a.first != b.first ? a.first > b.first : a.second < b.second;
    });
    for (const auto& [cnt, k] : by) lv.occluded_by.push_back(model_.links[k].name);
  }
  // Visibility order: a topological order of "k hides part of j" (front first);
  // among links free to go next, the nearest (mean depth of its visible pixels,
  // else its centre) goes first; a cycle is broken the same way.
  {
    const Pose pose = forwardKinematics(model_, state);
    std::vector<double> key(n);
    for (int j = 0; j < n; ++j)
      key[j] =
          out.visible_px[j] > 0
              ? depth_sum[j] / out.visible_px[j]
              : (pose.camera_T_link[j] * Eigen::Vector3d(0, model_.links[j].length_mm / 2, 0)).z();
    auto edge = [&](int k, int j) {  // k hides j
      return occ[j][k] > std::max(2.0, 0.002 * out.covered_px[j]);
    };
    std::vector<bool> done(n, false);
    for (int step = 0; step < n; ++step) {
      int best = -1;
      bool best_free = false;
      for (int j = 0; j < n; ++j) {
        if (done[j]) continue;
        bool free_ = true;
        for (int k = 0; k < n && free_; ++k)
          if (!done[k] && k != j && edge(k, j)) free_ = false;
        if (best < 0 || (free_ && !best_free) || (free_ == best_free && key[j] < key[best])) {
          best = j;
          best_free = free_;
        }
      }
      done[best] = true;
      out.visibility_order.push_back(model_.links[best].name);
    }
  }
  // Keypoints: visible when, at the keypoint's pixel, the nearest surface lies
  // behind the keypoint (nothing in front), or belongs to the link carrying it
  // or to the neighbour sharing that joint (the forearm counts for the palm's),
  // or lies within the tolerance of the carrying link's own surface there (a
  // touching neighbour).
  {
    const Pose pose = forwardKinematics(model_, state);
    const double tol = settings_.keypoint_depth_tolerance_mm;
    for (const auto& name : model_.keypointNames()) {
      const auto [link, p_link] = model_.keypoint(name);
      const Eigen::Vector3d p = pose.camera_T_link[link] * p_link;
      bool vis = false;
      if (p.z() > 1) {
        const Eigen::Vector2d px = camera_.project(p);
        if (px.x() >= -0.5 && px.y() >= -0.5 && px.x() < W - 0.5 && px.y() < H - 0.5) {
          const Hit h = c.castInScene(sc, px);
          if (h.piece < 0 || h.t >= p.z() - tol) {
            vis = true;
          } else {
            const int hl = sc.pieces[h.piece].label;
            const Link& lk = model_.links[link];
            bool neighbour = hl == link || (hl == kForearm && lk.parent < 0);
            if (hl >= 0 && hl != link) {
              if (hl == lk.parent && p_link.norm() < 1e-6) neighbour = true;
              if (model_.links[hl].parent == link &&
                  (model_.links[hl].anchor_mm - p_link).norm() < 1e-6)
                neighbour = true;
            }
            if (!neighbour) {
              const Hit own = c.castInScene(sc, px, link);
              neighbour = own.piece >= 0 && own.t <= h.t + tol;
            }
            vis = neighbour;
          }
        }
      }
      out.keypoints_visible.push_back(vis);
    }
  }

  // Sensor noise, then 8 bits.
  if (settings_.noise_sigma > 0) {
    cv::Mat noise(H, W, CV_32FC3);
    cv::RNG rng(
        hash32(static_cast<uint32_t>(settings_.seed)) ^
        (static_cast<uint64_t>(hash32(static_cast<uint32_t>(frame_seed) + 0x68e31da4U)) << 20) ^
        frame_seed);
    rng.fill(noise, cv::RNG::NORMAL, cv::Scalar::all(0),
             cv::Scalar::all(settings_.noise_sigma / 255.0));
    colour += noise;
  }
  colour.convertTo(out.image, CV_8UC3, 255.0);
  out.ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

void fillTruthRecord(const HandModel& model, const Camera& camera, const HandState& state,
                     const RenderResult& r, FrameRecord& rec) {
  rec.state = stateToNamed(model, state);
  const Pose pose = forwardKinematics(model, state);
  const auto names = model.keypointNames();
  const auto k3 = keypoints3d(model, pose);
  rec.keypoints2d.clear();
  rec.keypoints3d.clear();
  rec.keypoints_visible.clear();
  for (size_t i = 0; i < names.size(); ++i) {
    rec.keypoints3d.emplace_back(names[i], k3[i]);
    rec.keypoints2d.emplace_back(names[i], camera.project(k3[i]));
    rec.keypoints_visible.emplace_back(names[i],
                                       i < r.keypoints_visible.size() && r.keypoints_visible[i]);
  }
  rec.links.clear();
  for (size_t j = 0; j < model.links.size(); ++j)
    rec.links.emplace_back(model.links[j].name, r.links[j]);
  rec.visibility_order = r.visibility_order;
  rec.lost = false;
  rec.residual = 0;
  rec.iterations = 0;
  rec.ms = 0;
}

}  // namespace digiteyes
