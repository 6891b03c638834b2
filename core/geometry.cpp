// General 2D geometry for the visibility rules; see geometry.hpp.
#include "core/geometry.hpp"

#include <algorithm>
#include <cmath>

namespace digiteyes::geom {

double cross2(const Vec2& o, const Vec2& a, const Vec2& b) {
  return (a - o).x() * (b - o).y() - (a - o).y() * (b - o).x();
}

// Andrew's monotone chain; counter-clockwise, no repeated points.
std::vector<Vec2> convexHull(std::vector<Vec2> p) {
  std::sort(p.begin(), p.end(), [](const Vec2& a, const Vec2& b) {
    return a.x() < b.x() || (a.x() == b.x() && a.y() < b.y());
  });
  p.erase(std::unique(p.begin(), p.end(),
                      [](const Vec2& a, const Vec2& b) { return (a - b).norm() < 1e-12; }),
          p.end());
  if (p.size() < 3) return p;
  std::vector<Vec2> h(2 * p.size());
  size_t k = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && cross2(h[k - 2], h[k - 1], p[i]) <= 0) --k;
    h[k++] = p[i];
  }
  for (size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && cross2(h[k - 2], h[k - 1], p[i - 1]) <= 0) --k;
    h[k++] = p[i - 1];
  }
  h.resize(k - 1);
  return h;
}

bool pointInConvex(const std::vector<Vec2>& poly, const Vec2& q) {
  if (poly.size() < 3) return false;
  double sign = 0;
  for (size_t i = 0; i < poly.size(); ++i) {
    double c = cross2(poly[i], poly[(i + 1) % poly.size()], q);
    if (c == 0) continue;
    if (sign == 0)
      sign = c;
    else if ((c > 0) != (sign > 0))
      return false;
  }
  return true;
}

bool segmentsIntersect(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  double d1 = cross2(c, d, a), d2 = cross2(c, d, b), d3 = cross2(a, b, c), d4 = cross2(a, b, d);
  return ((d1 > 0) != (d2 > 0)) && ((d3 > 0) != (d4 > 0));
}

void extentOn(const Vec2& axis, const std::vector<Vec2>& p, double& l, double& h) {
  l = kInf, h = -kInf;
  for (const auto& q : p) {
    const double t = axis.dot(q);
    l = std::min(l, t), h = std::max(h, t);
  }
}

// Separating-axis test of two convex polygons (any orientation, any vertex
// count >= 1), the first (and optionally the second) prepared: they "overlap"
// unless some axis separates them by more than `margin`. Conservative near
// corners, which is the safe side here.
bool satOverlap(const std::vector<Vec2>& a, const SatPoly& A, const std::vector<Vec2>& b,
                const SatPoly* B, double margin) {
  if (a.empty() || b.empty()) return false;
  Box bb;
  Vec2 cb = Vec2::Zero();
  if (B) {
    bb = B->raw, cb = B->centroid;
  } else {
    for (const auto& q : b) bb.add(q), cb += q;
    cb /= double(b.size());
  }
  if (A.raw.x1 + margin < bb.x0 || bb.x1 + margin < A.raw.x0 || A.raw.y1 + margin < bb.y0 ||
      bb.y1 + margin < A.raw.y0)
    return false;
  double al, ah, bl, bh;
  const Vec2 d = cb - A.centroid;
  if (d.norm() > 1e-15) {
    const Vec2 ax = d.normalized();
    extentOn(ax, a, al, ah);
    extentOn(ax, b, bl, bh);
    if (ah + margin < bl || bh + margin < al) return false;
  }
  for (size_t i = 0; i < A.nrm.size(); ++i) {
    extentOn(A.nrm[i], b, bl, bh);
    if (A.hi[i] + margin < bl || bh + margin < A.lo[i]) return false;
  }
  if (B) {
    for (size_t i = 0; i < B->nrm.size(); ++i) {
      extentOn(B->nrm[i], a, al, ah);
      if (ah + margin < B->lo[i] || B->hi[i] + margin < al) return false;
    }
  } else if (b.size() >= 2) {
    for (size_t i = 0; i < b.size(); ++i) {
      const Vec2 e = b[(i + 1) % b.size()] - b[i];
      const double len = e.norm();
      if (len < 1e-15) continue;
      const Vec2 ax(-e.y() / len, e.x() / len);
      extentOn(ax, a, al, ah);
      extentOn(ax, b, bl, bh);
      if (ah + margin < bl || bh + margin < al) return false;
    }
  }
  return true;
}

double polygonArea(const std::vector<Vec2>& p) {
  double a = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    const Vec2& u = p[i];
    const Vec2& w = p[(i + 1) % p.size()];
    a += u.x() * w.y() - w.x() * u.y();
  }
  return 0.5 * a;
}

// Area of the intersection of two convex polygons (any orientation).
double convexIntersectionArea(std::vector<Vec2> subject, std::vector<Vec2> clip) {
  if (subject.size() < 3 || clip.size() < 3) return 0;
  if (polygonArea(subject) < 0) std::reverse(subject.begin(), subject.end());
  if (polygonArea(clip) < 0) std::reverse(clip.begin(), clip.end());
  std::vector<Vec2> out;
  for (size_t e = 0; e < clip.size() && !subject.empty(); ++e) {
    const Vec2 &c0 = clip[e], &c1 = clip[(e + 1) % clip.size()];
    out.clear();
    for (size_t i = 0; i < subject.size(); ++i) {
      const Vec2 &p = subject[i], &q = subject[(i + 1) % subject.size()];
      const double fp = cross2(c0, c1, p), fq = cross2(c0, c1, q);
      if (fp >= 0) out.push_back(p);
      if ((fp >= 0) != (fq >= 0)) out.push_back(p + (fp / (fp - fq)) * (q - p));
    }
    subject.swap(out);
  }
  return subject.size() < 3 ? 0 : std::abs(polygonArea(subject));
}

// Sutherland-Hodgman against one "plane" given as a value per vertex: keeps the
// part with f > eps, interpolating f linearly along the edges.
void clipByField(const std::vector<Vec3>& in, const std::vector<double>& f, double eps,
                 std::vector<Vec3>& out) {
  out.clear();
  const size_t m = in.size();
  if (m == 0) return;
  if (m == 1) {
    if (f[0] > eps) out.push_back(in[0]);
    return;
  }
  for (size_t i = 0; i < m; ++i) {
    size_t j = (i + 1) % m;
    bool ini = f[i] > eps, inj = f[j] > eps;
    if (ini) out.push_back(in[i]);
    if (ini != inj) {
      double t = (eps - f[i]) / (f[j] - f[i]);
      out.push_back(in[i] + t * (in[j] - in[i]));
    }
  }
}

void projectPinhole(const std::vector<Vec3>& in, std::vector<Vec2>& out) {
  out.resize(in.size());
  for (size_t i = 0; i < in.size(); ++i)
    out[i] = Vec2(in[i].x() / in[i].z(), in[i].y() / in[i].z());
}

// Cuts edges off a convex CCW polygon by extending the neighbouring edges to
// meet, cheapest added area first, down to `target` vertices. The result
// contains the polygon, stays inside its bounding box (so it never crosses a
// hinge line at the box edge) and keeps the `protect`ed points (joint contacts).
std::vector<Vec2> outerSimplify(std::vector<Vec2> h, int target, const std::vector<Vec2>& protect) {
  if (h.size() <= 3) return h;
  Box bb;
  for (const auto& p : h) bb.add(p);
  auto isProtected = [&](const Vec2& p) {
    for (const auto& q : protect)
      if ((p - q).norm() < 1e-6) return true;
    return false;
  };
  while (static_cast<int>(h.size()) > target) {
    const size_t m = h.size();
    double best_area = kInf;
    size_t best = m;
    Vec2 best_x = Vec2::Zero();
    for (size_t i = 0; i < m; ++i) {
      const size_t j = (i + 1) % m, prev = (i + m - 1) % m, next = (j + 1) % m;
      if (isProtected(h[i]) || isProtected(h[j])) continue;
      const Vec2 d1 = h[i] - h[prev], d2 = h[next] - h[j], r = h[j] - h[i];
      const double den = d1.x() * d2.y() - d1.y() * d2.x();
      if (den <= 1e-12) continue;  // the extended edges do not meet outside
      const double s = (r.x() * d2.y() - r.y() * d2.x()) / den,
                   t = (d1.x() * r.y() - d1.y() * r.x()) / den;
      if (s < 0 || t < 0) continue;
      const Vec2 x = h[i] + s * d1;
      if (x.x() < bb.x0 - 1e-9 || x.x() > bb.x1 + 1e-9 || x.y() < bb.y0 - 1e-9 ||
          x.y() > bb.y1 + 1e-9)
        continue;
      const double area = std::abs(cross2(h[i], x, h[j])) / 2;
      if (area < best_area) best_area = area, best = i, best_x = x;
    }
    if (best == m) break;
    h[best] = best_x;
    h.erase(h.begin() + static_cast<long>((best + 1) % m));
  }
  return h;
}

}  // namespace digiteyes::geom
