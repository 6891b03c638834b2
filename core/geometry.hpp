// General 2D geometry, the tools of the visibility rules (core/visibility):
// convex hulls, point-in-polygon, segment crossings, separating-axis overlap,
// polygon areas and convex clipping, plane clipping of 3D outlines, pinhole
// projection, and the outer simplification of a hull. Nothing here knows a
// hand: tests/test_geometry.cpp checks each against the obvious slow version
// (brute-force hulls, pixel-counted areas, sampled overlaps).
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include <Eigen/Core>

namespace digiteyes::geom {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
constexpr double kInf = std::numeric_limits<double>::infinity();

// (a - o) x (b - o): > 0 when o, a, b turn counter-clockwise.
double cross2(const Vec2& o, const Vec2& a, const Vec2& b);

// Andrew's monotone chain; counter-clockwise, no repeated points (fewer than 3
// distinct points come back as they are, sorted).
std::vector<Vec2> convexHull(std::vector<Vec2> p);

// Inside or on a convex polygon of either orientation (false below 3 vertices).
bool pointInConvex(const std::vector<Vec2>& poly, const Vec2& q);

// The open segments ab and cd cross (touching or collinear: false).
bool segmentsIntersect(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d);

// An axis-aligned box, empty until a point is added.
struct Box {
  double x0 = kInf, y0 = kInf, x1 = -kInf, y1 = -kInf;
  void add(const Vec2& p) {
    x0 = std::min(x0, p.x()), y0 = std::min(y0, p.y());
    x1 = std::max(x1, p.x()), y1 = std::max(y1, p.y());
  }
  void grow(double g) { x0 -= g, y0 -= g, x1 += g, y1 += g; }
  bool meets(const Box& o) const { return x0 <= o.x1 && o.x0 <= x1 && y0 <= o.y1 && o.y0 <= y1; }
  double diagonal() const { return std::hypot(x1 - x0, y1 - y0); }
};

// A convex polygon's unit edge normals and its own extent along each, built
// once per frame so that the many separating-axis tests against a link only
// project the other polygon.
struct SatPoly {
  std::vector<Vec2> nrm;
  std::vector<double> lo, hi;
  Box raw;
  Vec2 centroid = Vec2::Zero();
  void build(const std::vector<Vec2>& p) {
    const size_t m = p.size();
    nrm.clear(), lo.clear(), hi.clear();
    raw = Box();
    centroid = Vec2::Zero();
    for (const auto& q : p) raw.add(q), centroid += q;
    if (m) centroid /= double(m);
    if (m < 2) return;
    for (size_t i = 0; i < m; ++i) {
      const Vec2 e = p[(i + 1) % m] - p[i];
      const double len = e.norm();
      if (len < 1e-15) continue;
      const Vec2 a(-e.y() / len, e.x() / len);
      double l = kInf, h = -kInf;
      for (const auto& q : p) {
        const double t = a.dot(q);
        l = std::min(l, t), h = std::max(h, t);
      }
      nrm.push_back(a), lo.push_back(l), hi.push_back(h);
    }
  }
};

// The extent [l, h] of the points along `axis`.
void extentOn(const Vec2& axis, const std::vector<Vec2>& p, double& l, double& h);

// Separating-axis test of two convex polygons (any orientation, any vertex
// count >= 1), the first (and optionally the second) prepared: they "overlap"
// unless some axis separates them by more than `margin`. Conservative near
// corners (it may say overlap where they do not quite).
bool satOverlap(const std::vector<Vec2>& a, const SatPoly& A, const std::vector<Vec2>& b, const SatPoly* B,
                double margin);

// Signed area (> 0 counter-clockwise).
double polygonArea(const std::vector<Vec2>& p);

// Area of the intersection of two convex polygons (any orientation).
double convexIntersectionArea(std::vector<Vec2> subject, std::vector<Vec2> clip);

// Sutherland-Hodgman against one "plane" given as a value per vertex: keeps the
// part with f > eps, interpolating f linearly along the edges.
void clipByField(const std::vector<Vec3>& in, const std::vector<double>& f, double eps, std::vector<Vec3>& out);

// (x / z, y / z) of each point.
void projectPinhole(const std::vector<Vec3>& in, std::vector<Vec2>& out);

// Cuts edges off a convex CCW polygon by extending the neighbouring edges to
// meet, cheapest added area first, down to `target` vertices or until no
// cut is left that stays inside the bounding box and keeps the `protect`ed
// points. The result contains the polygon.
std::vector<Vec2> outerSimplify(std::vector<Vec2> h, int target, const std::vector<Vec2>& protect);

}  // namespace digiteyes::geom
