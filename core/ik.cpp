#include "core/ik.hpp"

#include <algorithm>
#include <exception>
#include <optional>
#include <thread>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/SVD>

#include "core/error.hpp"
#include "core/kinematics.hpp"

namespace digiteyes {

namespace {

struct Target {
  int link;
  Eigen::Vector3d p_link;
  Eigen::Vector3d xyz;  // 3D target, or (x, y, _) pixel
};

std::vector<Target> targets(const HandModel& model, const std::map<std::string, Eigen::Vector3d>& kp) {
  std::vector<Target> t;
  for (const auto& [n, v] : kp) {
    auto [l, p] = model.keypoint(n);
    if (l >= 0) t.push_back({l, p, v});
  }
  return t;
}

// Rigid palm keypoints: those whose position does not depend on any joint.
bool rigidOnPalm(const HandModel& model, int link, const Eigen::Vector3d& p_link) {
  if (link == 0) return true;
  return model.links[link].parent == 0 && p_link.norm() < 1e-9;
}

Eigen::Vector3d palmPoint(const HandModel& model, int link, const Eigen::Vector3d& p_link) {
  return link == 0 ? p_link : model.links[link].anchor_mm;
}

// Damped Gauss-Newton over all DOFs; residual function fills r and J.
template <typename F>
HandState solve(const HandModel& model, HandState s, int iters, double prior, F&& residual,
                double* rms_out) {
  double lambda = 1e-3;
  Eigen::VectorXd r;
  Eigen::MatrixXd J;
  auto cost = [&](const HandState& st, Eigen::VectorXd& rr, Eigen::MatrixXd* JJ) {
    residual(st, rr, JJ);
    Eigen::VectorXd dj = st.joints_rad - HandState::rest(model).joints_rad;
    return rr.squaredNorm() + prior * dj.squaredNorm();
  };
  double E = cost(s, r, &J);
  for (int it = 0; it < iters; ++it) {
    Eigen::MatrixXd H = J.transpose() * J;
    Eigen::VectorXd g = J.transpose() * r;
    const int jo = model.jointOffset();
    Eigen::VectorXd dj = s.joints_rad - HandState::rest(model).joints_rad;
    for (int k = 0; k < static_cast<int>(model.joints.size()); ++k) {
      H(jo + k, jo + k) += prior;
      g(jo + k) += prior * dj(k);
    }
    bool improved = false;
    for (int tries = 0; tries < 8; ++tries) {
      Eigen::MatrixXd A = H;
      A.diagonal() += lambda * (H.diagonal().array() + 1e-6).matrix();
      Eigen::VectorXd delta = -A.ldlt().solve(g);
      if (!delta.allFinite()) { lambda *= 10; continue; }
      HandState s2 = applyUpdate(model, s, delta);
      Eigen::VectorXd r2;
      Eigen::MatrixXd J2;
      double E2 = cost(s2, r2, &J2);
      if (std::isfinite(E2) && E2 < E) {
        s = s2; r = r2; J = J2;
        improved = E - E2 > 1e-10 * E;
        E = E2;
        lambda = std::max(lambda * 0.3, 1e-7);
        break;
      }
      lambda *= 10;
    }
    if (!improved) break;
  }
  if (rms_out) *rms_out = std::sqrt(r.squaredNorm());
  return s;
}

}  // namespace

HandModel movePalmPoints(const HandModel& model_in, const HandState& s,
                         const std::map<std::string, Eigen::Vector3d>& observed, double max_move_mm) {
  HandModel model = model_in;
  const Eigen::Isometry3d camera_T_palm = forwardKinematics(model, s).camera_T_link[0];
  const Eigen::Isometry3d palm_T_camera = camera_T_palm.inverse();
  for (const auto& [name, x] : observed) {
    const auto [link, p] = model.keypoint(name);
    if (link < 0 || !rigidOnPalm(model, link, p) || !x.allFinite()) continue;
    const Eigen::Vector3d now = palmPoint(model, link, p);
    Eigen::Vector3d want = palm_T_camera * x;
    const Eigen::Vector3d d = want - now;
    if (d.norm() > max_move_mm) want = now + d * (max_move_mm / d.norm());
    if (link == 0) {
      for (auto& k : model.links[0].keypoints)
        if (k.name == name) k.p_link = want;
    } else {
      model.links[link].anchor_mm = want;
    }
  }
  return model;
}

IkResult fitKeypoints3d(const HandModel& model_in, const std::map<std::string, Eigen::Vector3d>& kp,
                        const IkOptions& opt) {
  IkResult res;
  res.model = model_in;
  HandModel& model = res.model;
  auto T = targets(model, kp);
  if (T.size() < 3) throw InputError("keypoints3d: need at least 3 keypoints the model carries");
  for (auto& t : T)
    if (t.xyz.z() <= 0)
      throw InputError("keypoints3d: a keypoint lies behind the camera (z <= 0 mm)");
  if (opt.fit_shape) {
    // Scale every link's length (and what it carries) to the observed bone, where
    // both ends are given: joint-to-joint distances are pose-independent.
    for (size_t li = 1; li < model.links.size(); ++li) {
      Link& l = model.links[li];
      const Keypoint* tip = nullptr;
      for (const auto& k : l.keypoints)
        if (k.p_link.norm() > 1e-9) tip = &k;
      const Keypoint* base = nullptr;
      for (const auto& k : l.keypoints)
        if (k.p_link.norm() < 1e-9) base = &k;
      // The next joint keypoint is carried at the child's origin.
      std::string tip_name = tip ? tip->name : "";
      if (!tip)
        for (size_t c = 1; c < model.links.size(); ++c)
          if (model.links[c].parent == int(li))
            for (const auto& k : model.links[c].keypoints)
              if (k.p_link.norm() < 1e-9) tip_name = k.name;
      if (!base || tip_name.empty() || !kp.count(base->name) || !kp.count(tip_name)) continue;
      double observed = (kp.at(tip_name) - kp.at(base->name)).norm();
      double s = std::clamp(observed / l.length_mm, 0.6, 1.6);
      l.length_mm *= s;
      for (auto& k : l.keypoints) k.p_link *= s;
      for (auto& b : l.boundary) b.y() *= s;
      for (size_t c = 1; c < model.links.size(); ++c)
        if (model.links[c].parent == int(li)) model.links[c].anchor_mm *= s;
    }
    T = targets(model, kp);
  }
  // Palm pose by Kabsch on the rigid palm points.
  HandState s = HandState::rest(model);
  std::vector<Eigen::Vector3d> A, B;
  for (auto& t : T)
    if (rigidOnPalm(model, t.link, t.p_link)) {
      A.push_back(palmPoint(model, t.link, t.p_link));
      B.push_back(t.xyz);
    }
  if (A.size() >= 3) {
    Eigen::Vector3d ca = Eigen::Vector3d::Zero(), cb = Eigen::Vector3d::Zero();
    for (size_t i = 0; i < A.size(); ++i) { ca += A[i]; cb += B[i]; }
    ca /= A.size(); cb /= B.size();
    Eigen::Matrix3d H = Eigen::Matrix3d::Zero();
    for (size_t i = 0; i < A.size(); ++i) H += (A[i] - ca) * (B[i] - cb).transpose();
    Eigen::JacobiSVD<Eigen::Matrix3d> svd(H, Eigen::ComputeFullU | Eigen::ComputeFullV);
    Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
    if ((svd.matrixV() * svd.matrixU().transpose()).determinant() < 0) D(2, 2) = -1;
    Eigen::Matrix3d R = svd.matrixV() * D * svd.matrixU().transpose();
    if (model.palm_rotation_free) s.camera_R_palm = Eigen::Quaterniond(R);
    if (model.palm_translation_free) s.camera_t_palm_mm = cb - s.camera_R_palm.toRotationMatrix() * ca;
  } else if (model.palm_translation_free) {
    Eigen::Vector3d c = Eigen::Vector3d::Zero();
    for (auto& t : T) c += t.xyz;
    s.camera_t_palm_mm = c / T.size();
  }
  auto residual = [&](const HandState& st, Eigen::VectorXd& r, Eigen::MatrixXd* J) {
    Pose pose = forwardKinematics(model, st);
    r.resize(3 * T.size());
    if (J) J->resize(3 * T.size(), model.numDofs());
    for (size_t i = 0; i < T.size(); ++i) {
      Eigen::Vector3d p = pose.camera_T_link[T[i].link] * T[i].p_link;
      r.segment<3>(3 * i) = p - T[i].xyz;
      if (J) {
        Matrix3X Jp;
        pointJacobianCamera(model, st, pose, T[i].link, p, Jp);
        J->middleRows<3>(3 * i) = Jp;
      }
    }
  };
  double rms = 0;
  s = solve(model, s, opt.iterations, opt.prior_weight, residual, &rms);
  for (int round = 0; opt.fit_palm && round < opt.palm_rounds && s.allFinite(); ++round) {
    model = movePalmPoints(model, s, kp, opt.palm_max_move_mm);
    T = targets(model, kp);
    s = solve(model, s, opt.iterations, opt.prior_weight, residual, &rms);
  }
  Eigen::VectorXd r;
  residual(s, r, nullptr);
  res.rms = std::sqrt(r.squaredNorm() / T.size());
  res.state = s;
  res.ok = s.allFinite();
  return res;
}

IkResult fitKeypoints2d(const HandModel& model, const Camera& cam,
                        const std::map<std::string, Eigen::Vector2d>& kp, const IkOptions& opt,
                        const HandState* start) {
  IkResult best;
  best.model = model;
  std::vector<Target> T;
  for (const auto& [n, v] : kp) {
    auto [l, p] = model.keypoint(n);
    if (l >= 0) T.push_back({l, p, Eigen::Vector3d(v.x(), v.y(), 0)});
  }
  if (T.size() < 3) throw InputError("keypoints2d: need at least 3 keypoints the model carries");
  auto residual = [&](const HandState& st, Eigen::VectorXd& r, Eigen::MatrixXd* J) {
    Pose pose = forwardKinematics(model, st);
    r.resize(2 * T.size());
    if (J) J->resize(2 * T.size(), model.numDofs());
    for (size_t i = 0; i < T.size(); ++i) {
      Eigen::Vector3d p = pose.camera_T_link[T[i].link] * T[i].p_link;
      if (p.z() < 1) p.z() = 1;  // keep the cost finite behind the camera
      Eigen::Matrix<double, 2, 3> Jc;
      r.segment<2>(2 * i) = cam.project(p, &Jc) - T[i].xyz.head<2>();
      if (J) {
        Matrix3X Jp;
        pointJacobianCamera(model, st, pose, T[i].link, p, Jp);
        J->middleRows<2>(2 * i) = Jc * Jp;
      }
    }
  };
  // Starting palm poses: the given start, or the rest orientation turned about
  // the optical axis and flipped, at the depth the palm's image size implies.
  std::vector<HandState> starts;
  if (start) {
    starts.push_back(*start);
  } else {
    Eigen::Vector2d c = Eigen::Vector2d::Zero();
    for (auto& t : T) c += t.xyz.head<2>();
    c /= T.size();
    double spread_px = 0, spread_mm = 0;
    Pose rest_pose = forwardKinematics(model, HandState::rest(model));
    Eigen::Vector3d cm = Eigen::Vector3d::Zero();
    std::vector<Eigen::Vector3d> pm;
    for (auto& t : T) pm.push_back(rest_pose.camera_T_link[t.link] * t.p_link), cm += pm.back();
    cm /= T.size();
    for (size_t i = 0; i < T.size(); ++i) {
      spread_px += (T[i].xyz.head<2>() - c).norm();
      spread_mm += (pm[i] - cm).norm();
    }
    double z = std::clamp(cam.fx * spread_mm / std::max(spread_px, 1.0), 100.0, 3000.0);
    Eigen::Vector3d ray = cam.unproject(c);
    for (int flip = 0; flip < 2; ++flip)
      for (int k = 0; k < 8; ++k) {
        HandState s = HandState::rest(model);
        Eigen::Matrix3d R = Eigen::AngleAxisd(k * M_PI / 4, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                            s.camera_R_palm.toRotationMatrix() *
                            Eigen::AngleAxisd(flip * M_PI, Eigen::Vector3d::UnitY()).toRotationMatrix();
        if (model.palm_rotation_free) s.camera_R_palm = Eigen::Quaterniond(R);
        if (model.palm_translation_free) {
          Pose p = forwardKinematics(model, s);
          Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
          for (auto& t : T) centroid += p.camera_T_link[t.link] * t.p_link;
          centroid /= T.size();
          s.camera_t_palm_mm += ray * z - centroid;
        }
        starts.push_back(s);
        if (!model.palm_rotation_free) break;
      }
  }
  // Of the starts' solutions the least bent (joints nearest rest) of those
  // whose RMS is within select_within of the lowest. Keypoints of a nearly
  // planar hand fit about equally well with the palm tilted either way and
  // the fingers bent to match; by the residual alone the choice between them
  // is the detector's noise.
  // The starts are independent: solved on up to opt.threads threads, each
  // into its own slot, and chosen from in their order (the same result on
  // any number of threads).
  std::vector<std::optional<std::pair<double, HandState>>> slots(starts.size());
  std::vector<std::exception_ptr> failed(starts.size());
  auto solveStarts = [&](size_t first, size_t step) {
    for (size_t i = first; i < starts.size(); i += step) {
      try {
        HandState s = solve(model, starts[i], opt.iterations, opt.prior_weight, residual, nullptr);
        if (!s.allFinite()) continue;
        Eigen::VectorXd r;
        residual(s, r, nullptr);
        const double rms = std::sqrt(r.squaredNorm() / T.size());
        if (std::isfinite(rms)) slots[i].emplace(rms, std::move(s));
      } catch (...) {
        failed[i] = std::current_exception();  // rethrown on the caller's thread below
      }
    }
  };
  const size_t workers =
      std::min(static_cast<size_t>(std::max(opt.threads, 1)), std::max<size_t>(starts.size(), 1));
  {
    std::vector<std::jthread> helpers;
    for (size_t w = 1; w < workers; ++w) helpers.emplace_back(solveStarts, w, workers);
    solveStarts(0, workers);
  }  // joined
  for (const auto& e : failed)
    if (e) std::rethrow_exception(e);
  double best_rms = std::numeric_limits<double>::infinity();
  for (const auto& slot : slots)
    if (slot) best_rms = std::min(best_rms, slot->first);
  const Eigen::VectorXd rest_joints = HandState::rest(model).joints_rad;
  double least_bend = std::numeric_limits<double>::infinity();
  best.rms = std::numeric_limits<double>::infinity();
  for (const auto& slot : slots) {
    if (!slot) continue;
    const auto& [rms, s] = *slot;
    const double bend = (s.joints_rad - rest_joints).squaredNorm();
    if (rms <= best_rms * (1 + opt.select_within) && (bend < least_bend || (bend == least_bend && rms < best.rms))) {
      least_bend = bend;
      best.state = s;
      best.rms = rms;
    }
  }
  best.ok = std::isfinite(best.rms);
  if (opt.fit_palm && best.ok && model.links.size() > 1) {
    // The palm keypoints' rays cut by the planes parallel to the fitted palm
    // through their current points; then the pose fitted again to the moved model.
    HandModel moved = model;
    HandState s = best.state;
    for (int round = 0; round < opt.palm_rounds; ++round) {
      const Pose pose = forwardKinematics(moved, s);
      const Eigen::Vector3d n = pose.camera_T_link[0].linear().col(2);
      std::map<std::string, Eigen::Vector3d> observed;
      for (const auto& [name, px] : kp) {
        const auto [link, p] = moved.keypoint(name);
        if (link < 0 || !rigidOnPalm(moved, link, p)) continue;
        const Eigen::Vector3d now = link == 0 ? pose.camera_T_link[0] * p : pose.camera_T_link[link].translation();
        const Eigen::Vector3d ray = cam.unproject(px);
        const double den = n.dot(ray);
        if (std::abs(den) < 0.3 * ray.norm()) continue;  // the palm too close to edge-on: depth unknown
        observed[name] = ray * (n.dot(now) / den);
      }
      HandModel next = movePalmPoints(moved, s, observed, opt.palm_max_move_mm);
      IkOptions plain = opt;
      plain.fit_palm = false;
      IkResult again = fitKeypoints2d(next, cam, kp, plain, &s);
      if (!again.ok || !(again.rms < best.rms)) break;
      moved = std::move(next);
      s = again.state;
      best.state = s;
      best.rms = again.rms;
      best.model = moved;
    }
  }
  return best;
}

HandState dragPoint(const HandModel& model, const Camera& cam, const HandState& start, int link,
                    const Eigen::Vector3d& p_link, const Eigen::Vector2d& target, bool palm_only) {
  // Pull one point; a prior toward `start` keeps the other DOFs where they are.
  const double kStay = 1e-2;
  auto residual = [&](const HandState& st, Eigen::VectorXd& r, Eigen::MatrixXd* J) {
    Pose pose = forwardKinematics(model, st);
    Eigen::Vector3d p = pose.camera_T_link[link] * p_link;
    if (p.z() < 1) p.z() = 1;
    Eigen::Matrix<double, 2, 3> Jc;
    Eigen::VectorXd d = stateDifference(model, start, st);
    const int n = model.numDofs();
    r.resize(2 + n);
    r.head<2>() = cam.project(p, &Jc) - target;
    r.tail(n) = std::sqrt(kStay) * d;
    if (J) {
      Matrix3X Jp;
      pointJacobianCamera(model, st, pose, link, p, Jp);
      J->setZero(2 + n, n);
      J->topRows<2>() = Jc * Jp;
      J->bottomRows(n).diagonal().setConstant(std::sqrt(kStay));
      // Dragging the palm moves it in the image (translation); dragging a finger
      // point bends that finger (joints only).
      for (int c = 0; c < n; ++c) {
        bool is_trans = model.palm_translation_free && c >= model.translationOffset() &&
                        c < model.translationOffset() + 3;
        bool is_joint = c >= model.jointOffset();
        if (palm_only ? !is_trans : !is_joint) J->col(c).head<2>().setZero();
      }
    }
  };
  return solve(model, start, 30, 0.0, residual, nullptr);
}

IkResult initialState(const HandModel& model, const Camera& cam, const InitSpec& init,
                      bool try_both_hands, const IkOptions& opt) {
  if (init.hasState()) {
    IkResult r;
    r.model = model;
    r.state = stateFromNamed(model, init.state, HandState::rest(model), init.origin);
    r.ok = true;
    return r;
  }
  auto fit = [&](const HandModel& m) {
    try {
      if (!init.keypoints3d.empty()) return fitKeypoints3d(m, init.keypoints3d, opt);
      return fitKeypoints2d(m, cam, init.keypoints2d, opt);
    } catch (const InputError& e) {
      throw InputError(init.origin + ": " + e.what());
    }
  };
  IkResult a = fit(model);
  if (!try_both_hands) return a;
  IkResult b = fit(model.mirrored());
  return b.rms < a.rms ? b : a;
}

}  // namespace digiteyes
