#include "core/warp.hpp"

#include <cmath>

#include <Eigen/LU>

namespace digiteyes {

Eigen::Vector2d LinkWarp::toImage(const Eigen::Vector2d& s) const {
  if (mode == Deformation::Affine) return A.leftCols<2>() * s + A.col(2);
  Eigen::Vector3d h = H * Eigen::Vector3d(s.x(), s.y(), 1);
  return h.head<2>() / h.z();
}

Eigen::Vector2d LinkWarp::toTemplate(const Eigen::Vector2d& w) const {
  if (mode == Deformation::Affine) return A_inv * (w - A.col(2));
  Eigen::Vector3d h = H_inv * Eigen::Vector3d(w.x(), w.y(), 1);
  return h.head<2>() / h.z();
}

Eigen::Matrix2d LinkWarp::dfds(const Eigen::Vector2d& s) const {
  if (mode == Deformation::Affine) return A.leftCols<2>();
  Eigen::Vector3d p = P0 + s.x() * Pu + s.y() * Pv;
  const double iz = 1.0 / p.z();
  Eigen::Matrix<double, 2, 3> Jp;
  Jp << fx * iz, 0, -fx * p.x() * iz * iz, 0, fy * iz, -fy * p.y() * iz * iz;
  Eigen::Matrix<double, 3, 2> E;
  E.col(0) = Pu;
  E.col(1) = Pv;
  return Jp * E;
}

void LinkWarp::dfdq(const Eigen::Vector2d& s, Matrix2X& out) const {
  if (mode == Deformation::Affine) {
    out = D[0] * s.x() + D[1] * s.y() + D[2];
    return;
  }
  Eigen::Vector3d p = P0 + s.x() * Pu + s.y() * Pv;
  const double iz = 1.0 / p.z();
  Eigen::Matrix<double, 2, 3> Jp;
  Jp << fx * iz, 0, -fx * p.x() * iz * iz, 0, fy * iz, -fy * p.y() * iz * iz;
  out = Jp * (B[0] + s.x() * B[1] + s.y() * B[2]);
}

std::vector<LinkWarp> computeWarps(const HandModel& model, const Camera& cam, const HandState& state,
                                   Deformation mode, double ramp_px, const std::vector<double>* plane_z_mm) {
  const Pose pose = forwardKinematics(model, state);
  const int n = model.numDofs();
  std::vector<LinkWarp> warps(model.links.size());
  Camera pin = cam;
  pin.k1 = pin.k2 = pin.p1 = pin.p2 = pin.k3 = 0;
  for (size_t j = 0; j < model.links.size(); ++j) {
    const Link& l = model.links[j];
    LinkWarp& w = warps[j];
    w.link = static_cast<int>(j);
    w.mode = mode;
    w.fx = pin.fx;
    w.fy = pin.fy;
    w.cx = pin.cx;
    w.cy = pin.cy;
    // The template plane: P0 + u Pu + v Pv in the camera frame (mm).
    const Eigen::Matrix3d R = pose.camera_T_link[j].linear();
    const Eigen::Vector3d t = pose.camera_T_link[j].translation();
    double offset = plane_z_mm && j < plane_z_mm->size() ? (*plane_z_mm)[j] : 0.0;
    // Axial templates turn about the link's +y by alpha so that the plane's
    // normal points at the camera as far as a turn about +y can (within
    // +-90 degrees of the link's own z, keeping the side the template was
    // captured from); the offset then always goes toward the camera.
    double alpha = 0;
    Eigen::RowVectorXd dalpha;  // d alpha / d delta
    double beta = 0;
    Eigen::RowVectorXd dbeta;  // d beta / d delta
    double vc = 0;             // the tilt's pivot: the middle of the template along v
    Eigen::Matrix3d Rp = R;
    const bool axial = l.template_plane == TemplatePlane::Axial;
    const double ktilt = l.template_tilt;
    if (axial) {
      const Eigen::Vector3d c = -(R.transpose() * t);  // the camera centre in link coordinates
      const double r2 = c.x() * c.x() + c.z() * c.z();
      if (r2 > 1e-9) {
        const double sz = c.z() >= 0 ? 1.0 : -1.0;
        alpha = std::atan2(sz * c.x(), sz * c.z());
        offset = sz * std::abs(offset);
        // The camera moves in link coordinates as dc = -R^T V, V the velocity
        // of the link-fixed point at the camera centre.
        Matrix3X V;
        pointJacobianCamera(model, state, pose, static_cast<int>(j), Eigen::Vector3d::Zero(), V);
        const Matrix3X dc = -(R.transpose() * V);
        dalpha = (c.z() * dc.row(0) - c.x() * dc.row(2)) / r2;
        if (ktilt > 0) {
          double vlo = l.boundary[0].y(), vhi = vlo;
          for (const auto& b : l.boundary) vlo = std::min(vlo, b.y()), vhi = std::max(vhi, b.y());
          vc = (vlo + vhi) / 2;
          // psi: direction from the pivot to the camera in the turned (y, z') plane.
          const double rho = std::sqrt(r2);
          const double gy = c.y() - vc, gz = sz * rho;
          const double psi = std::atan2(gz, gy);
          const Eigen::RowVectorXd dgz = sz * (c.x() * dc.row(0) + c.z() * dc.row(2)) / rho;
          const Eigen::RowVectorXd dpsi = (gy * dgz - gz * dc.row(1)) / (gy * gy + gz * gz);
          // Target foreshortening |sin psi*| = k + (1 - k) |sin psi|.
          const double sp = std::abs(std::sin(psi));
          const double st = std::min(ktilt + (1 - ktilt) * sp, 1.0);
          const double as = std::asin(st);
          const double sg = psi >= 0 ? 1.0 : -1.0;
          const double psit = std::abs(psi) <= M_PI / 2 ? sg * as : sg * (M_PI - as);
          // d psi* / d psi = (1 - k) cos psi / cos psi*  (same sign logic on both sides)
          const double cpt = std::sqrt(std::max(1 - st * st, 0.0));
          double dpt;
          if (cpt > 1e-9) dpt = (1 - ktilt) * std::cos(psi) / (std::abs(psi) <= M_PI / 2 ? cpt : -cpt);
          else dpt = std::sqrt(1 - ktilt);
          beta = psi - psit;
          dbeta = (1 - dpt) * dpsi;
        }
      }
      const double ca = std::cos(alpha), sa = std::sin(alpha);
      Eigen::Matrix3d Ry;
      Ry << ca, 0, sa, 0, 1, 0, -sa, 0, ca;
      Rp = R * Ry;
    }
    const double cb = std::cos(beta), sb = std::sin(beta);
    Eigen::Matrix3d Rx;
    Rx << 1, 0, 0, 0, cb, -sb, 0, sb, cb;
    // p(u, v) = t + Rp [(0, vc, 0) + Rx (u, v - vc, offset)]
    const Eigen::Vector3d a0 = Eigen::Vector3d(0, vc, 0) + Rx * Eigen::Vector3d(0, -vc, offset);
    w.P0 = t + Rp * a0;
    w.Pu = Rp.col(0);
    w.Pv = Rp * Rx.col(1);
    // Every boundary vertex must be in front of the camera (1 mm margin).
    bool front = true;
    for (const auto& b : l.boundary) front = front && (w.P0 + b.x() * w.Pu + b.y() * w.Pv).z() > 1.0;
    if (!front) continue;
    Matrix3X J0, Ju, Jv;
    pointJacobianCamera(model, state, pose, static_cast<int>(j), w.P0, J0);
    pointJacobianCamera(model, state, pose, static_cast<int>(j), w.P0 + w.Pu, Ju);
    pointJacobianCamera(model, state, pose, static_cast<int>(j), w.P0 + w.Pv, Jv);
    w.B[0] = J0;
    w.B[1] = Ju - J0;
    w.B[2] = Jv - J0;
    if (dalpha.size() == n) {
      // The turn adds R dRy/dalpha (...) dalpha/ddelta, the tilt R Ry dRx/dbeta (...) dbeta/ddelta.
      const double ca = std::cos(alpha), sa = std::sin(alpha);
      Eigen::Matrix3d dRy;
      dRy << -sa, 0, ca, 0, 0, 0, -ca, 0, -sa;
      w.B[0] += (R * dRy * a0) * dalpha;
      w.B[1] += (R * dRy.col(0)) * dalpha;
      w.B[2] += (R * dRy * Rx.col(1)) * dalpha;
      if (dbeta.size() == n) {
        Eigen::Matrix3d dRx;
        dRx << 0, 0, 0, 0, -sb, -cb, 0, cb, -sb;
        w.B[0] += (Rp * dRx * Eigen::Vector3d(0, -vc, offset)) * dbeta;
        w.B[2] += (Rp * dRx.col(1)) * dbeta;
      }
    }
    Eigen::Matrix3d K;
    K << pin.fx, 0, pin.cx, 0, pin.fy, pin.cy, 0, 0, 1;
    Eigen::Matrix3d M;
    M.col(0) = w.Pu;
    M.col(1) = w.Pv;
    M.col(2) = w.P0;
    w.H = K * M;
    if (std::abs(w.H.determinant()) < 1e-12) continue;  // plane seen edge-on
    w.H_inv = w.H.inverse();
    if (mode == Deformation::Affine) {
      // Support points: the boundary's bounding-box centre and half extents;
      // their pixels and velocities from the plane above.
      Eigen::Vector2d lo = l.boundary[0], hi = l.boundary[0];
      for (const auto& b : l.boundary) lo = lo.cwiseMin(b), hi = hi.cwiseMax(b);
      AffineSupport sup{(lo + hi) / 2, std::max((hi.x() - lo.x()) / 2, 1.0),
                        std::max((hi.y() - lo.y()) / 2, 1.0)};
      const auto sp = affineSupportPoints(sup);
      Eigen::Vector2d sw[3];
      Matrix2X dw[3];
      for (int i = 0; i < 3; ++i) {
        Eigen::Matrix<double, 2, 3> Jc;
        sw[i] = pin.project(w.P0 + sp[i].x() * w.Pu + sp[i].y() * w.Pv, &Jc);
        dw[i] = Jc * (w.B[0] + sp[i].x() * w.B[1] + sp[i].y() * w.B[2]);
      }
      Eigen::Matrix<double, 6, Eigen::Dynamic> dA;
      AffineMap am = affineFromSupportMotion(sup, sw, dw, &dA);
      w.A = am.A;
      if (std::abs(w.A.leftCols<2>().determinant()) < 1e-9) continue;
      w.A_inv = w.A.leftCols<2>().inverse();
      for (int k = 0; k < 3; ++k) w.D[k] = dA.middleRows<2>(2 * k);
    }
    w.poly.resize(l.boundary.size());
    w.poly_uv = l.boundary;
    double x0 = 1e18, y0 = 1e18, x1 = -1e18, y1 = -1e18;
    for (size_t k = 0; k < l.boundary.size(); ++k) {
      w.poly[k] = w.toImage(l.boundary[k]);
      x0 = std::min(x0, w.poly[k].x());
      y0 = std::min(y0, w.poly[k].y());
      x1 = std::max(x1, w.poly[k].x());
      y1 = std::max(y1, w.poly[k].y());
    }
    if (!std::isfinite(x0 + y0 + x1 + y1) || x1 - x0 > 1e5 || y1 - y0 > 1e5) continue;
    const double m = ramp_px + 1;
    w.bbox = cv::Rect(cv::Point(int(std::floor(x0 - m)), int(std::floor(y0 - m))),
                      cv::Point(int(std::ceil(x1 + m)) + 1, int(std::ceil(y1 + m)) + 1));
    w.valid = true;
  }
  return warps;
}

double polygonOrientation(const std::vector<Eigen::Vector2d>& poly) {
  double area2 = 0;
  const size_t n = poly.size();
  for (size_t i = 0, k = n - 1; i < n; k = i++) area2 += poly[k].x() * poly[i].y() - poly[i].x() * poly[k].y();
  return area2 > 0 ? 1.0 : -1.0;
}

namespace {
// Even-odd crossing test of edge a-b for pixel w.
inline bool crosses(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& w) {
  return ((a.y() > w.y()) != (b.y() > w.y())) && (w.x() < (b.x() - a.x()) * (w.y() - a.y()) / (b.y() - a.y()) + a.x());
}
// Squared distance from w to edge a-b; t the position of the closest point, c the point.
inline double edgeDistance2(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& w, double& t,
                            Eigen::Vector2d& c) {
  const Eigen::Vector2d e = b - a;
  const double len2 = e.squaredNorm();
  t = len2 > 0 ? std::clamp((w - a).dot(e) / len2, 0.0, 1.0) : 0.0;
  c = a + t * e;
  return (w - c).squaredNorm();
}
}  // namespace

double insideDistance(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& w) {
  const size_t n = poly.size();
  bool inside = false;
  for (size_t i = 0, k = n - 1; i < n; k = i++)
    if (crosses(poly[k], poly[i], w)) inside = !inside;
  if (!inside) return -1;
  double best_d2 = std::numeric_limits<double>::infinity(), t = 0;
  Eigen::Vector2d c;
  for (size_t i = 0, k = n - 1; i < n; k = i++) {
    const double d2 = edgeDistance2(poly[k], poly[i], w, t, c);
    if (d2 < best_d2) best_d2 = d2;
  }
  return std::sqrt(best_d2);
}

BoundaryDistance signedDistance(const std::vector<Eigen::Vector2d>& poly, const Eigen::Vector2d& w,
                                double orientation) {
  BoundaryDistance best;
  double best_d2 = std::numeric_limits<double>::infinity();
  bool inside = false;
  Eigen::Vector2d closest(0, 0);
  const size_t n = poly.size();
  for (size_t i = 0, k = n - 1; i < n; k = i++) {
    const Eigen::Vector2d& a = poly[k];
    const Eigen::Vector2d& b = poly[i];
    if (crosses(a, b, w)) inside = !inside;
    double t = 0;
    Eigen::Vector2d c;
    const double d2 = edgeDistance2(a, b, w, t, c);
    if (d2 < best_d2) {
      best_d2 = d2;
      best.edge = static_cast<int>(k);
      best.t = t;
      closest = c;
    }
  }
  const double dist = std::sqrt(best_d2);
  best.d = inside ? dist : -dist;
  const Eigen::Vector2d& a = poly[best.edge];
  const Eigen::Vector2d& b = poly[(best.edge + 1) % n];
  if (dist > 1e-9 && (best.t <= 0.0 || best.t >= 1.0)) {
    // Nearest point is a vertex: the normal points from the pixel to it
    // (inside) or away from it (outside).
    best.normal = (closest - w) / dist * (inside ? 1.0 : -1.0);
  } else {
    Eigen::Vector2d e = (b - a).normalized();
    // Outward normal from the polygon's orientation (shoelace sign).
    if (orientation == 0) orientation = polygonOrientation(poly);
    Eigen::Vector2d nrm = orientation > 0 ? Eigen::Vector2d(e.y(), -e.x()) : Eigen::Vector2d(-e.y(), e.x());
    best.normal = nrm;
  }
  return best;
}

}  // namespace digiteyes
