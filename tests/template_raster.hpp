// A brute-force per-pixel depth render of the link templates, for checking
// visibility orders in tests: each template polygon is planar in 3D, so every
// pixel centre's ray is intersected with each link's plane and kept if it lands
// inside the link's (possibly non-convex) boundary. Independent of the
// analysis in core/visibility.cpp: no hulls, no motion bounds, no projection
// of polygons, only rays. Slow and obvious on purpose.
#pragma once

#include <cmath>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "core/camera.hpp"
#include "core/kinematics.hpp"
#include "core/model.hpp"
#include "core/visibility.hpp"

namespace digiteyes::test {

inline bool insidePolygon(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& q) {
  bool in = false;
  for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
    const auto& a = poly[i];
    const auto& b = poly[j];
    if ((a.y() > q.y()) != (b.y() > q.y()) &&
        q.x() < (b.x() - a.x()) * (q.y() - a.y()) / (b.y() - a.y()) + a.x())
      in = !in;
  }
  return in;
}

struct TemplateRaster {
  int n = 0;
  // occludes[j * n + k]: pixels where both templates are hit and j is nearer
  // than k by more than the depth tolerance.
  std::vector<int> occludes;
  std::vector<int> covered;  // pixels hit per link
  int at(int j, int k) const { return occludes[static_cast<size_t>(j) * n + k]; }
};

// Undistorted pinhole rays (the camera's distortion is ignored: the tests use
// cameras without it). `step` > 1 samples every step-th pixel.
// `plane_z_mm` (optional, per link) moves each template plane along its link's z.
inline TemplateRaster rasterTemplates(const HandModel& m, const Camera& cam, const Pose& pose,
                                      double depth_tol_mm = 0.05, int step = 1,
                                      const std::vector<double>* plane_z_mm = nullptr) {
  auto zOf = [&](int l) { return plane_z_mm ? (*plane_z_mm)[l] : 0.0; };
  TemplateRaster r;
  r.n = static_cast<int>(m.links.size());
  r.occludes.assign(static_cast<size_t>(r.n) * r.n, 0);
  r.covered.assign(r.n, 0);
  // Pixel bounding boxes of each template (vertices in front of the camera).
  struct Bb {
    int x0, y0, x1, y1;
    bool ok;
  };
  std::vector<Bb> bb(r.n);
  for (int l = 0; l < r.n; ++l) {
    double x0 = 1e18, y0 = 1e18, x1 = -1e18, y1 = -1e18;
    bool ok = true;
    for (const auto& b : m.links[l].boundary) {
      Eigen::Vector3d p = pose.camera_T_link[l] * Eigen::Vector3d(b.x(), b.y(), zOf(l));
      if (p.z() < 1) ok = false;
      double u = cam.fx * p.x() / p.z() + cam.cx, v = cam.fy * p.y() / p.z() + cam.cy;
      x0 = std::min(x0, u), y0 = std::min(y0, v), x1 = std::max(x1, u), y1 = std::max(y1, v);
    }
    bb[l] = {std::max(0, int(std::floor(x0))), std::max(0, int(std::floor(y0))),
             std::min(cam.width - 1, int(std::ceil(x1))),
             std::min(cam.height - 1, int(std::ceil(y1))), ok};
  }
  std::vector<std::pair<int, double>> hits;
  for (int y = 0; y < cam.height; y += step)
    for (int x = 0; x < cam.width; x += step) {
      hits.clear();
      const Eigen::Vector3d ray((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
      for (int l = 0; l < r.n; ++l) {
        if (!bb[l].ok || x < bb[l].x0 || x > bb[l].x1 || y < bb[l].y0 || y > bb[l].y1) continue;
        const Eigen::Isometry3d& T = pose.camera_T_link[l];
        const Eigen::Vector3d nrm = T.linear().col(2);
        const double den = nrm.dot(ray);
        if (std::abs(den) < 1e-12) continue;
        const double t = nrm.dot(T * Eigen::Vector3d(0, 0, zOf(l))) / den;
        if (t <= 0) continue;
        const Eigen::Vector3d pl = T.inverse() * (t * ray);
        if (insidePolygon(m.links[l].boundary, Eigen::Vector2d(pl.x(), pl.y())))
          hits.push_back({l, t});
      }
      for (const auto& [l, z] : hits) ++r.covered[l];
      for (const auto& [j, zj] : hits)
        for (const auto& [k, zk] : hits)
          if (j != k && zj < zk - depth_tol_mm) ++r.occludes[static_cast<size_t>(j) * r.n + k];
    }
  return r;
}

// Pairs (occluder, occluded) that the order gets wrong: the occluded link comes
// first although the occluder covers it on at least `min_px` pixels. Pairs the
// analysis flagged ambiguous, and links in a reported cycle, are skipped (and
// counted in *skipped).
struct OrderViolation {
  int occluder, occluded, pixels;
};
inline std::vector<OrderViolation> orderViolations(const VisibilityOrder& v,
                                                   const TemplateRaster& r, int min_px,
                                                   int* skipped = nullptr) {
  std::vector<OrderViolation> out;
  const std::vector<int> pos = v.positions();
  std::vector<bool> in_cycle(r.n, false);
  for (const auto& c : v.cycles)
    for (int l : c) in_cycle[l] = true;
  for (int j = 0; j < r.n; ++j)
    for (int k = 0; k < r.n; ++k) {
      if (j == k || r.at(j, k) < min_px || pos[j] < pos[k]) continue;
      if (v.relationOf(j, k) == Relation::Ambiguous || (in_cycle[j] && in_cycle[k])) {
        if (skipped) ++*skipped;
        continue;
      }
      out.push_back({j, k, r.at(j, k)});
    }
  return out;
}

}  // namespace digiteyes::test
