#include "core/eval/eval.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/eval/plot.hpp"
#include "core/model.hpp"

namespace digiteyes {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

bool isQuat(const std::string& n) {
  return n == "palm_qw" || n == "palm_qx" || n == "palm_qy" || n == "palm_qz";
}
bool isTrans(const std::string& n) { return n == "palm_tx" || n == "palm_ty" || n == "palm_tz"; }

std::string at(const std::string& path, int line) { return path + ":" + std::to_string(line); }

const double* stateOf(const FrameRecord& r, const std::string& name) {
  for (const auto& [n, v] : r.state)
    if (n == name) return &v;
  return nullptr;
}

bool truthVisible(const FrameRecord& t, const std::string& name) {
  for (const auto& [n, v] : t.keypoints_visible)
    if (n == name) return v;
  return true;  // no visibility given: count as visible
}

// Angle of the rotation between two quaternions (w, x, y, z), rad.
double quatAngle(const Eigen::Vector4d& a, const Eigen::Vector4d& b) {
  const double na = a.norm(), nb = b.norm();
  if (na < 1e-12 || nb < 1e-12) return kNaN;
  const double d = std::min(1.0, std::abs(a.dot(b)) / (na * nb));
  return 2 * std::acos(d);
}

bool quatOf(const FrameRecord& r, Eigen::Vector4d& q) {
  const double* w = stateOf(r, "palm_qw");
  const double* x = stateOf(r, "palm_qx");
  const double* y = stateOf(r, "palm_qy");
  const double* z = stateOf(r, "palm_qz");
  if (!w || !x || !y || !z) return false;
  q = Eigen::Vector4d(*w, *x, *y, *z);
  return true;
}

// The parent of each of design.md's 21 keypoints for KeypointBias (wrist: -1,
// its bone is the wrist to the middle MCP).
int biasParent(int k) {
  if (k == 0) return -1;
  if (k <= 4) return k - 1;             // thumb: cmc from the wrist, then along the chain
  return (k - 5) % 4 == 0 ? 0 : k - 1;  // a finger's MCP from the wrist, then along the finger
}

double medianOf(std::vector<double> v) { return v.empty() ? kNaN : errorStats(std::move(v)).median; }

double meanOf(const std::vector<double>& v) {
  if (v.empty()) return kNaN;
  double s = 0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

}  // namespace

ErrorStats errorStats(std::vector<double> v) {
  ErrorStats s;
  s.count = static_cast<int>(v.size());
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  double sum = 0, sq = 0;
  for (double x : v) {
    sum += x;
    sq += x * x;
  }
  const double n = static_cast<double>(v.size());
  s.mean = sum / n;
  s.rms = std::sqrt(sq / n);
  s.max = v.back();
  auto quantile = [&](double q) {
    const double pos = q * (n - 1);
    const size_t i = static_cast<size_t>(std::floor(pos));
    const double f = pos - static_cast<double>(i);
    return i + 1 < v.size() ? v[i] * (1 - f) + v[i + 1] * f : v[i];
  };
  s.median = quantile(0.5);
  s.p95 = quantile(0.95);
  return s;
}

EvalResult evaluate(const std::vector<NumberedRecord>& truth, const std::string& tp,
                    const std::vector<NumberedRecord>& track, const std::string& rp) {
  EvalResult r;
  r.truth_path = tp;
  r.track_path = rp;
  if (truth.empty()) throw InputError(tp + ": no frames");
  if (track.size() < truth.size()) {
    const std::string last = track.empty() ? rp + ": is empty"
                                           : at(rp, track.back().line) + ": ends after " +
                                                 std::to_string(track.size()) + " frames";
    throw InputError(last + ", but " + tp + " has " + std::to_string(truth.size()) +
                     " frames (the next is frame " +
                     std::to_string(truth[track.size()].record.frame) + " at " +
                     at(tp, truth[track.size()].line) + ")");
  }
  if (track.size() > truth.size())
    throw InputError(at(rp, track[truth.size()].line) + ": frame " +
                     std::to_string(track[truth.size()].record.frame) + " has no counterpart: " +
                     tp + " has only " + std::to_string(truth.size()) + " frames");
  // The DOFs: every state name of the first truth frame (quaternion as one angle).
  const FrameRecord& t0 = truth[0].record;
  std::vector<std::string> dofs;
  bool has_rotation = false;
  std::set<std::string> truth_names;
  for (const auto& [n, v] : t0.state) {
    truth_names.insert(n);
    if (isQuat(n))
      has_rotation = true;
    else
      dofs.push_back(n);
  }
  std::set<std::string> truth_kps;
  for (const auto& [n, v] : t0.keypoints2d) truth_kps.insert(n);
  for (const auto& [n, v] : t0.keypoints3d) truth_kps.insert(n);
  // A keypoints-only truth (e.g. a detector's output on a real video): no DOF
  // errors, the track's state names are not checked, keypoint errors as usual.
  const bool keypoints_only = t0.state.empty() && !truth_kps.empty();
  if (t0.state.empty() && !keypoints_only)
    throw InputError(at(tp, truth[0].line) +
                     ": state: missing (a truth file needs the state, or keypoints2d/keypoints3d)");

  const std::set<std::string> convention(keypointConvention().begin(), keypointConvention().end());
  std::set<std::string> unscored;
  const size_t F = truth.size();
  r.frames = static_cast<int>(F);
  std::vector<std::vector<double>> dof_err(dofs.size());
  std::vector<double> rot_err;
  std::vector<double> e2_all, e2_vis, e2_occ, e3_all, e3_vis, e3_occ;
  EvalSeries& se = r.series;
  se.dof_names = dofs;
  if (has_rotation) se.dof_names.push_back("palm_rotation");
  se.truth.assign(se.dof_names.size(), std::vector<double>(F, kNaN));
  se.estimate.assign(se.dof_names.size(), std::vector<double>(F, kNaN));
  se.kp2d_visible.assign(F, kNaN);
  se.kp2d_occluded.assign(F, kNaN);
  se.kp3d_all.assign(F, kNaN);
  std::vector<bool> usable(F, false);
  const std::vector<std::string>& names = keypointConvention();
  const size_t K = names.size();
  std::vector<std::vector<double>> bias_along(K), bias_across(K), bias_err(K);

  for (size_t i = 0; i < F; ++i) {
    const FrameRecord& t = truth[i].record;
    const FrameRecord& e = track[i].record;
    const std::string ta = at(tp, truth[i].line), ea = at(rp, track[i].line);
    se.frame.push_back(static_cast<double>(t.frame));
    if (t.frame != e.frame)
      throw InputError(ea + ": frame " + std::to_string(e.frame) + ", but " + ta +
                       " (the same position) is frame " + std::to_string(t.frame));
    // Names the truth does not know are errors in any frame.
    for (const auto& [n, v] : t.state)
      if (!truth_names.count(n))
        throw InputError(ta + ": state." + n + ": not in the first truth frame (" +
                         at(tp, truth[0].line) + ")");
    for (const auto& [n, v] : e.state)
      if (!keypoints_only && !truth_names.count(n))
        throw InputError(ea + ": state." + n + ": unknown DOF name (the truth " + tp +
                         " has no such DOF)");
    // A keypoint of design.md's 21 that the truth lacks (a detector's 21
    // against a two-finger model's truth) is not scored, and listed; any
    // other name is an error.
    auto checkKeypoint = [&](const std::string& kind, const std::string& n) {
      if (truth_kps.count(n)) return;
      if (!convention.count(n))
        throw InputError(ea + ": " + kind + "." + n + ": unknown keypoint (not in the truth " + tp +
                         " and not one of design.md's 21 names)");
      unscored.insert(n);
    };
    for (const auto& [n, v] : e.keypoints2d) checkKeypoint("keypoints2d", n);
    for (const auto& [n, v] : e.keypoints3d) checkKeypoint("keypoints3d", n);
    for (size_t d = 0; d < dofs.size(); ++d) {
      const double* tv = stateOf(t, dofs[d]);
      if (!tv)
        throw InputError(ta + ": state: lacks '" + dofs[d] + "' (present in " +
                         at(tp, truth[0].line) + ")");
      se.truth[d][i] = *tv;
    }
    Eigen::Vector4d tq;
    if (has_rotation && !quatOf(t, tq))
      throw InputError(ta + ": state: lacks some of palm_qw, palm_qx, palm_qy, palm_qz");
    if (has_rotation) se.truth[dofs.size()][i] = 0;
    if (e.lost || e.skipped) {
      ++r.lost_frames;
      continue;
    }
    if (e.state.empty()) throw InputError(ea + ": state: missing (the frame is not marked lost)");
    for (size_t d = 0; d < dofs.size(); ++d) {
      const double* ev = stateOf(e, dofs[d]);
      if (!ev)
        throw InputError(ea + ": state: lacks '" + dofs[d] + "' (present in the truth " + ta + ")");
      se.estimate[d][i] = *ev;
      dof_err[d].push_back(std::abs(*ev - se.truth[d][i]));
    }
    if (has_rotation) {
      Eigen::Vector4d eq;
      if (!quatOf(e, eq))
        throw InputError(
            ea + ": state: lacks some of palm_qw, palm_qx, palm_qy, palm_qz (the truth has them)");
      const double a = quatAngle(tq, eq);
      if (!std::isfinite(a)) throw InputError(ea + ": state: palm quaternion is zero");
      rot_err.push_back(a);
      se.estimate[dofs.size()][i] = a;
    }
    ++r.evaluated_frames;
    usable[i] = true;
    {
      const Eigen::Vector2d* w = t.keypoint2d("wrist");
      const Eigen::Vector2d* m = t.keypoint2d("middle_finger_mcp");
      const double hand = w && m ? (*m - *w).norm() : 0;
      for (size_t k = 0; hand > 1e-9 && k < names.size(); ++k) {
        const Eigen::Vector2d* tv = t.keypoint2d(names[k]);
        const Eigen::Vector2d* ev = e.keypoint2d(names[k]);
        const int pk = biasParent(static_cast<int>(k));
        const Eigen::Vector2d* from = pk < 0 ? w : t.keypoint2d(names[pk]);
        const Eigen::Vector2d* to = pk < 0 ? m : tv;
        if (!tv || !ev || !from || !to || (*to - *from).norm() < 1e-9) continue;
        const Eigen::Vector2d u = (*to - *from).normalized(), nrm(-u.y(), u.x());
        const Eigen::Vector2d d = *ev - *tv;
        bias_along[k].push_back(100 * d.dot(u) / hand);
        bias_across[k].push_back(100 * d.dot(nrm) / hand);
        bias_err[k].push_back(d.norm());
      }
    }
    std::vector<double> fv, fo, f3;
    for (const auto& [n, ev] : e.keypoints2d) {
      const Eigen::Vector2d* tv = t.keypoint2d(n);
      if (!tv) continue;
      const double err = (ev - *tv).norm();
      e2_all.push_back(err);
      (truthVisible(t, n) ? e2_vis : e2_occ).push_back(err);
      (truthVisible(t, n) ? fv : fo).push_back(err);
    }
    for (const auto& [n, ev] : e.keypoints3d) {
      const Eigen::Vector3d* tv = t.keypoint3d(n);
      if (!tv) continue;
      const double err = (ev - *tv).norm();
      e3_all.push_back(err);
      (truthVisible(t, n) ? e3_vis : e3_occ).push_back(err);
      f3.push_back(err);
    }
    se.kp2d_visible[i] = meanOf(fv);
    se.kp2d_occluded[i] = meanOf(fo);
    se.kp3d_all[i] = meanOf(f3);
  }
  for (size_t d = 0; d < dofs.size(); ++d) {
    const ErrorStats s = errorStats(dof_err[d]);
    r.dofs.push_back({dofs[d], isTrans(dofs[d]) ? "mm" : "rad", s.count, s.rms, s.max});
  }
  if (has_rotation) {
    const ErrorStats s = errorStats(rot_err);
    r.dofs.push_back({"palm_rotation", "rad", s.count, s.rms, s.max});
  }
  r.unscored_keypoints.assign(unscored.begin(), unscored.end());
  r.kp2d_px = {errorStats(e2_all), errorStats(e2_vis), errorStats(e2_occ)};
  r.kp3d_mm = {errorStats(e3_all), errorStats(e3_vis), errorStats(e3_occ)};
  for (size_t k = 0; k < K; ++k)
    if (!bias_along[k].empty())
      r.kp2d_bias.push_back({names[k], static_cast<int>(bias_along[k].size()),
                             medianOf(bias_along[k]), medianOf(bias_across[k]), medianOf(bias_err[k])});
  // Jitter: second differences over three consecutive usable frames.
  std::vector<double> j_all, j_vis, j_occ, tj_all, tj_vis, tj_occ;
  for (size_t i = 1; i + 1 < F; ++i) {
    if (!usable[i - 1] || !usable[i] || !usable[i + 1]) continue;
    const FrameRecord& t = truth[i].record;
    if (truth[i + 1].record.frame - t.frame != 1 || t.frame - truth[i - 1].record.frame != 1)
      continue;
    for (const auto& [n, v] : track[i].record.keypoints2d) {
      if (!truth_kps.count(n)) continue;  // not scored (unscored_keypoints)
      const Eigen::Vector2d* a = track[i - 1].record.keypoint2d(n);
      const Eigen::Vector2d* b = track[i + 1].record.keypoint2d(n);
      if (!a || !b) continue;
      const double acc = (*b - 2 * v + *a).norm();
      j_all.push_back(acc);
      (truthVisible(t, n) ? j_vis : j_occ).push_back(acc);
    }
    for (const auto& [n, v] : t.keypoints2d) {
      const Eigen::Vector2d* a = truth[i - 1].record.keypoint2d(n);
      const Eigen::Vector2d* b = truth[i + 1].record.keypoint2d(n);
      if (!a || !b) continue;
      const double acc = (*b - 2 * v + *a).norm();
      tj_all.push_back(acc);
      (truthVisible(t, n) ? tj_vis : tj_occ).push_back(acc);
    }
  }
  r.jitter_px = {errorStats(j_all), errorStats(j_vis), errorStats(j_occ)};
  r.truth_jitter_px = {errorStats(tj_all), errorStats(tj_vis), errorStats(tj_occ)};
  return r;
}

EvalResult evaluateFiles(const std::string& truth_path, const std::string& track_path) {
  const auto truth = readNumberedJsonLines(truth_path);
  const auto track = readNumberedJsonLines(track_path);
  return evaluate(truth, truth_path, track, track_path);
}

namespace {

std::string fmt(double v, int prec = 3) {
  if (!std::isfinite(v)) return "-";
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", prec, v);
  return b;
}

nlohmann::json statsJson(const ErrorStats& s) {
  return {{"count", s.count}, {"mean", s.mean}, {"median", s.median},
          {"p95", s.p95},     {"max", s.max},   {"rms", s.rms}};
}
nlohmann::json splitJson(const SplitStats& s) {
  return {{"all", statsJson(s.all)},
          {"visible", statsJson(s.visible)},
          {"occluded", statsJson(s.occluded)}};
}

}  // namespace

std::string formatEvalTable(const EvalResult& r) {
  std::ostringstream o;
  o << "truth " << r.truth_path << "\ntrack " << r.track_path << "\n";
  o << "frames " << r.frames << ", lost " << r.lost_frames << ", evaluated " << r.evaluated_frames
    << "\n";
  if (!r.unscored_keypoints.empty()) {
    o << "not scored (the track has them, the truth does not):";
    for (const auto& n : r.unscored_keypoints) o << " " << n;
    o << "\n";
  }
  o << "\n";
  char line[256];
  std::snprintf(line, sizeof line, "%-18s %5s %10s %10s\n", "DOF", "unit", "RMS", "max");
  o << line;
  for (const auto& d : r.dofs) {
    std::snprintf(line, sizeof line, "%-18s %5s %10s %10s\n", d.name.c_str(), d.unit.c_str(),
                  fmt(d.count ? d.rms : NAN, 4).c_str(), fmt(d.count ? d.max : NAN, 4).c_str());
    o << line;
  }
  auto block = [&](const char* title, const SplitStats& s) {
    o << "\n" << title << "\n";
    std::snprintf(line, sizeof line, "  %-9s %7s %9s %9s %9s %9s\n", "", "count", "median", "mean",
                  "p95", "max");
    o << line;
    for (const auto& [name, st] : {std::pair<const char*, const ErrorStats&>{"all", s.all},
                                   {"visible", s.visible},
                                   {"occluded", s.occluded}}) {
      const bool any = st.count > 0;
      std::snprintf(line, sizeof line, "  %-9s %7d %9s %9s %9s %9s\n", name, st.count,
                    fmt(any ? st.median : NAN, 2).c_str(), fmt(any ? st.mean : NAN, 2).c_str(),
                    fmt(any ? st.p95 : NAN, 2).c_str(), fmt(any ? st.max : NAN, 2).c_str());
      o << line;
    }
  };
  block("2D keypoint error (px)", r.kp2d_px);
  block("3D keypoint error (mm)", r.kp3d_mm);
  block("jitter: keypoint acceleration of the track (px/frame^2; mean is the jitter)", r.jitter_px);
  block("the truth's own keypoint acceleration (px/frame^2), for reference", r.truth_jitter_px);
  if (!r.kp2d_bias.empty()) {
    o << "\n2D bias per keypoint (median offset along the bone into it, + distal, and across it,\n"
         "in % of the wrist-to-middle-MCP distance; median 2D error in px)\n";
    std::snprintf(line, sizeof line, "  %-18s %7s %9s %9s %9s\n", "", "count", "along %", "across %",
                  "median px");
    o << line;
    for (const auto& b : r.kp2d_bias) {
      std::snprintf(line, sizeof line, "  %-18s %7d %9s %9s %9s\n", b.name.c_str(), b.count,
                    fmt(b.along_pct, 1).c_str(), fmt(b.across_pct, 1).c_str(), fmt(b.median_px, 2).c_str());
      o << line;
    }
  }
  return o.str();
}

std::string evalToJson(const EvalResult& r) {
  nlohmann::json j;
  j["truth"] = r.truth_path;
  j["track"] = r.track_path;
  j["frames"] = r.frames;
  j["lost_frames"] = r.lost_frames;
  j["evaluated_frames"] = r.evaluated_frames;
  j["unscored_keypoints"] = r.unscored_keypoints;
  nlohmann::json d = nlohmann::json::object();
  for (const auto& x : r.dofs)
    d[x.name] = {{"unit", x.unit}, {"count", x.count}, {"rms", x.rms}, {"max", x.max}};
  j["dofs"] = d;
  j["keypoints2d_px"] = splitJson(r.kp2d_px);
  j["keypoints3d_mm"] = splitJson(r.kp3d_mm);
  j["jitter_px_per_frame2"] = splitJson(r.jitter_px);
  j["truth_jitter_px_per_frame2"] = splitJson(r.truth_jitter_px);
  nlohmann::json b = nlohmann::json::object();
  for (const auto& x : r.kp2d_bias)
    b[x.name] = {{"count", x.count}, {"along_pct", x.along_pct}, {"across_pct", x.across_pct},
                 {"median_px", x.median_px}};
  j["keypoints2d_bias"] = b;
  return j.dump(2) + "\n";
}

std::vector<std::string> writeEvalPlots(const EvalResult& r, const std::string& dir,
                                        const std::string& note) {
  namespace fs = std::filesystem;
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (!fs::is_directory(dir)) throw InputError(dir + ": cannot create the plot folder");
  const cv::Scalar kTruth(60, 60, 60), kEst(40, 90, 220), kVis(180, 110, 30), kOcc(40, 60, 220);
  const EvalSeries& s = r.series;
  std::vector<std::string> written;
  // The least y span of a panel, so that a still value is a flat line and
  // not its noise magnified: 0.1 rad for a joint, 5 mm for the palm.
  auto panel = [&](size_t d, const std::string& unit) {
    PlotSpec p;
    p.min_y_span = unit == "mm" ? 5.0 : 0.1;
    p.title = s.dof_names[d];
    p.xlabel = "frame";
    p.ylabel = unit;
    p.size = {420, 230};
    p.series.push_back({"truth", s.frame, s.truth[d], kTruth, 1, true});
    p.series.push_back({"estimate", s.frame, s.estimate[d], kEst, 2, false});
    return renderPlot(p);
  };
  auto titled = [&](const cv::Mat& body, const std::string& title) {
    cv::Mat head(34, body.cols, CV_8UC3, cv::Scalar(255, 255, 255));
    const std::string t = note.empty() ? title : title + "  [" + note + "]";
    cv::putText(head, t, {10, 23}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(20, 20, 20), 1,
                cv::LINE_AA);
    cv::Mat out;
    cv::vconcat(head, body, out);
    return out;
  };
  std::vector<cv::Mat> joints, trans;
  int rot = -1;
  for (size_t d = 0; d < s.dof_names.size(); ++d) {
    const std::string& n = s.dof_names[d];
    if (n == "palm_rotation")
      rot = static_cast<int>(d);
    else if (isTrans(n))
      trans.push_back(panel(d, "mm"));
    else
      joints.push_back(panel(d, "rad"));
  }
  auto save = [&](const cv::Mat& img, const std::string& name) {
    const std::string path = (fs::path(dir) / name).string();
    writePlotPng(img, path);
    written.push_back(path);
  };
  if (!joints.empty())
    save(titled(plotGrid(joints, 3), "Joint angles: estimate vs truth"), "joints.png");
  if (!trans.empty())
    save(titled(plotGrid(trans, 3), "Palm translation: estimate vs truth"), "palm_translation.png");
  // A palm rotation error that is zero in every frame (a model whose palm
  // rotation is fixed, tracking a truth that never turns) is no plot.
  bool rot_moves = false;
  if (rot >= 0)
    for (double e : s.estimate[rot]) rot_moves = rot_moves || (std::isfinite(e) && e > 1e-6);
  if (rot >= 0 && rot_moves) {
    PlotSpec p;
    p.min_y_span = 0.1;
    p.y_nonnegative = true;
    p.title = "palm rotation error (angle between estimate and truth)";
    p.xlabel = "frame";
    p.ylabel = "rad";
    p.size = {640, 260};
    p.series.push_back({"error", s.frame, s.estimate[rot], kEst, 2, false});
    save(titled(renderPlot(p), "Palm rotation"), "palm_rotation.png");
  }
  {
    PlotSpec a;
    a.title = "mean 2D keypoint error per frame";
    a.xlabel = "frame";
    a.ylabel = "px";
    a.size = {640, 260};
    a.min_y_span = 2;
    a.y_nonnegative = true;
    a.series.push_back({"visible keypoints", s.frame, s.kp2d_visible, kVis, 2, false});
    a.series.push_back({"occluded keypoints", s.frame, s.kp2d_occluded, kOcc, 2, false});
    PlotSpec b;
    b.title = "mean 3D keypoint error per frame";
    b.xlabel = "frame";
    b.ylabel = "mm";
    b.size = {640, 260};
    b.min_y_span = 2;
    b.y_nonnegative = true;
    b.series.push_back({"all keypoints", s.frame, s.kp3d_all, kEst, 2, false});
    save(titled(plotGrid({renderPlot(a), renderPlot(b)}, 1), "Errors per frame"), "errors.png");
  }
  return written;
}

}  // namespace digiteyes
