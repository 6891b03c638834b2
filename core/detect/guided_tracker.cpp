// Detector-started and re-acquiring tracking (see guided_tracker.hpp).
#include "core/detect/guided_tracker.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "core/detect/detection_fit.hpp"
#include "core/error.hpp"
#include "core/kinematics.hpp"

namespace digiteyes::detect {

GuidedTracker::GuidedTracker(HandModel model, Camera camera, TrackerConfig cfg, std::unique_ptr<HandDetector> detector,
                             GuideConfig guide)
    : model_(std::move(model)), camera_(camera), cfg_(std::move(cfg)), detector_(std::move(detector)), guide_(guide) {
  for (auto& b : bias_) b.setZero();
  bias_n_.fill(0);
  resetShape();
}

namespace {
Eigen::Vector2d rotate(const Eigen::Vector2d& v, double a) {
  const double c = std::cos(a), s = std::sin(a);
  return {c * v.x() - s * v.y(), s * v.x() + c * v.y()};
}
}  // namespace

void GuidedTracker::learnBias(const HandDetection& d, const HandState& s) {
  if (guide_.bias_rate <= 0 || !d.rect.valid()) return;
  const auto names = model_.keypointNames();
  const auto kp = keypoints3d(model_, forwardKinematics(model_, s));
  const auto& conv = keypointConvention();
  for (size_t i = 0; i < conv.size(); ++i) {
    const auto it = std::find(names.begin(), names.end(), conv[i]);
    if (it == names.end()) continue;
    const Eigen::Vector3d& p = kp[static_cast<size_t>(it - names.begin())];
    if (p.z() <= 1) continue;
    const Eigen::Vector2d m = camera_.project(p);
    const Eigen::Vector2d o = rotate(d.keypoints2d[i] - m, -d.rect.rotation) / d.rect.width;
    if (!o.allFinite()) continue;
    // The first updates average evenly, then a running mean.
    const double rate = std::max(guide_.bias_rate, 1.0 / (bias_n_[i] + 1));
    bias_[i] += rate * (o - bias_[i]);
    ++bias_n_[i];
  }
}

KeypointEvidence GuidedTracker::correctedEvidence(const HandDetection& d) const {
  KeypointEvidence e = evidenceOf(d);
  if (d.rect.valid()) e.tolerance_px = guide_.tolerance * d.rect.width;
  if (guide_.bias_rate <= 0 || !d.rect.valid()) return e;
  for (size_t i = 0; i < e.px.size(); ++i)
    if (bias_n_[i] > 0) e.px[i] -= rotate(bias_[i], d.rect.rotation) * d.rect.width;
  return e;
}

GuidedTracker::~GuidedTracker() = default;

void GuidedTracker::resetTrust() {
  trust_ = guide_.pose_start_trust >= 0 ? std::min(1.0, guide_.pose_start_trust) : guide_.trust_frames <= 0 ? 1.0 : -1.0;
  trust_agreement_ = -1;
  trust_samples_.clear();
  side_for_ = side_against_ = 0;
  last_good_.reset();  // a new start: no frame of it tracked yet
}

std::vector<std::pair<size_t, double>> GuidedTracker::keypointDistances(const HandDetection& d,
                                                                        const HandState& s) const {
  const HandModel& m = tracker_->model();
  const auto names = m.keypointNames();
  const auto kp = keypoints3d(m, forwardKinematics(m, s));
  const auto& conv = keypointConvention();
  auto at = [&](const std::string& n) -> const Eigen::Vector3d* {
    const auto it = std::find(names.begin(), names.end(), n);
    return it == names.end() ? nullptr : &kp[static_cast<size_t>(it - names.begin())];
  };
  const Eigen::Vector3d* w = at("wrist");
  const Eigen::Vector3d* mcp = at("middle_finger_mcp");
  double size_px = 0;
  if (w && mcp && w->z() > 1 && mcp->z() > 1)
    size_px = (*w - *mcp).norm() * camera_.fx * 2 / (w->z() + mcp->z());
  else if (d.rect.valid())
    size_px = 0.5 * d.rect.width;  // about the palm's extent
  std::vector<std::pair<size_t, double>> e;
  if (!(size_px > 1)) return e;
  for (size_t i = 0; i < conv.size(); ++i) {
    const Eigen::Vector3d* p = at(conv[i]);
    if (!p || p->z() <= 1 || !d.keypoints2d[i].allFinite()) continue;
    e.emplace_back(i, (camera_.project(*p) - d.keypoints2d[i]).norm() / size_px);
  }
  return e;
}

double GuidedTracker::agreement(const HandDetection& d, const HandState& s) const {
  std::vector<double> e;
  for (const auto& [i, v] : keypointDistances(d, s)) e.push_back(v);
  if (e.empty()) return -1;
  std::nth_element(e.begin(), e.begin() + static_cast<long>(e.size() / 2), e.end());
  return e[e.size() / 2];
}

std::map<std::string, double> GuidedTracker::chainDisagreement(const HandDetection& d, const HandState& s) const {
  const HandModel& m = tracker_->model();
  const auto& conv = keypointConvention();
  std::map<std::string, std::vector<double>> by;
  for (const auto& [i, v] : keypointDistances(d, s)) {
    // The palm's own keypoints (the wrist, the thumb CMC, the MCPs: at the
    // palm's joints) say where the palm is; the rest, where its finger is.
    const std::string& n = conv[i];
    const bool mcp = n.size() > 4 && n.compare(n.size() - 4, 4, "_mcp") == 0 && n != "thumb_mcp";
    const bool palm = n == "wrist" || n == "thumb_cmc" || mcp;
    const int link = m.keypoint(n).first;
    if (link < 0) continue;
    by[palm ? std::string("palm") : m.links[static_cast<size_t>(link)].chain].push_back(v);
  }
  std::map<std::string, double> out;
  for (auto& [c, v] : by) {
    std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
    out[c] = v[v.size() / 2];
  }
  return out;
}

void GuidedTracker::refreshTemplates(const cv::Mat& image, const HandDetection& d, TrackOutput& out) {
  const auto dis = chainDisagreement(d, out.state);
  // Pooled template match per chain (the palm's chain is the palm link).
  std::map<std::string, std::pair<double, double>> pool;
  for (size_t j = 0; j < model_.links.size(); ++j) {
    if (j >= out.seg.link_ii.size() || out.seg.visible[j] < 20) continue;
    const double v = out.seg.visible[j];
    auto& p = pool[model_.links[j].chain];
    p.first += v * out.seg.linkConfidence(static_cast<int>(j));
    p.second += v;
  }
  std::vector<std::string> chains;
  for (const auto& [c, p] : pool) {
    if (p.second <= 0) continue;
    const double match = p.first / p.second;
    const auto it = dis.find(c);
    if (it == dis.end() || it->second > guide_.refresh_agreement || match >= guide_.refresh_match) continue;
    const auto at = refreshed_at_.find(c);
    if (at != refreshed_at_.end() && frames_ - at->second < guide_.refresh_every) continue;
    chains.push_back(c);
  }
  if (chains.empty()) return;
  // A fresh set at the tracked state; only those chains' links are taken from it.
  TemplateSet old = tracker_->templates();
  tracker_->initialise(image, out.state);
  TemplateSet fresh = tracker_->templates();
  for (size_t l = 0; l < old.levels.size() && l < fresh.levels.size(); ++l)
    for (size_t j = 0; j < model_.links.size() && j < old.levels[l].views.size(); ++j)
      if (std::find(chains.begin(), chains.end(), model_.links[j].chain) != chains.end())
        old.levels[l].views[j] = fresh.levels[l].views[j];
  tracker_->setTemplates(std::move(old));
  std::string names;
  for (const auto& c : chains) {
    names += (names.empty() ? "" : ", ") + c;
    refreshed_at_[c] = frames_;
  }
  template_refreshes_ += static_cast<int>(chains.size());
  out.events.push_back("templates refreshed where they stopped matching and the detector agrees: " + names);
}

TrackOutput GuidedTracker::checkFingers(const cv::Mat& image, const HandDetection& d, TrackOutput out) {
  const double thr = guide_.finger_disagreement;
  auto dis = chainDisagreement(d, out.state);
  auto disagreeing = [&](const std::map<std::string, double>& m) {
    std::vector<std::string> v;
    for (const auto& [c, x] : m)
      if (c != "palm" && x > thr) v.push_back(c);
    return v;
  };
  std::vector<std::string> bad = disagreeing(dis);
  if (dis.count("palm") && dis["palm"] > thr) {
    // The palm is not where the detector sees it: the fit is wrong; lost, and re-acquired.
    char buf[160];
    std::snprintf(buf, sizeof buf, "lost: the palm is %.2f hand sizes from the detector's", dis["palm"]);
    out.events.push_back(buf);
    out.lost = true;
    disagreeing_ = bad;
    return out;
  }
  if (!bad.empty()) {
    // The disagreeing fingers' joints from the detector's fit (from the tracked state).
    IkOptions opt = guide_.ik;
    opt.fit_palm = false;
    opt.iterations = 20;
    const IkResult fit = fitDetection(model_, camera_, d, &out.state, opt);
    if (fit.ok && fit.state.allFinite()) {
      HandState merged = out.state;
      for (size_t k = 0; k < model_.joints.size(); ++k) {
        const std::string& c = model_.links[static_cast<size_t>(model_.joints[k].link)].chain;
        if (std::find(bad.begin(), bad.end(), c) != bad.end())
          merged.joints_rad[static_cast<Eigen::Index>(k)] = fit.state.joints_rad[static_cast<Eigen::Index>(k)];
      }
      tracker_->setState(merged);
      KeypointEvidence e = correctedEvidence(d);
      for (auto& w : e.weight) w *= trust_;
      tracker_->setEvidence(e);
      TrackOutput again = tracker_->track(image);
      const auto dis2 = chainDisagreement(d, again.state);
      double before = 0, after = 0;
      for (const auto& c : bad) {
        before += dis.count(c) ? dis.at(c) : 0;
        after += dis2.count(c) ? dis2.at(c) : 0;
      }
      if (!again.lost && after < before) {
        std::string names;
        for (const auto& c : bad) names += (names.empty() ? "" : ", ") + c;
        char buf[200];
        std::snprintf(buf, sizeof buf, "re-fitted to the detector: %s (%.2f -> %.2f hand sizes)", names.c_str(),
                      before / static_cast<double>(bad.size()), after / static_cast<double>(bad.size()));
        again.events.insert(again.events.begin(), out.events.begin(), out.events.end());
        again.events.push_back(buf);
        finger_refits_ += static_cast<int>(bad.size());
        out = std::move(again);
        dis = dis2;
        bad = disagreeing(dis);
      } else {
        // Not better: back to the frame's own fit (no velocity from this frame).
        tracker_->setState(out.state);
      }
    }
  }
  disagreeing_ = bad;
  fingers_disagreeing_ += static_cast<int>(bad.size());
  if (!bad.empty()) {
    // Honest confidence: the share of the fingers that agree.
    int fingers = 0;
    for (const auto& [c, x] : dis) fingers += c != "palm";
    out.confidence *= fingers > 0 ? static_cast<double>(fingers - static_cast<int>(bad.size())) / fingers : 1.0;
    std::string names;
    for (const auto& c : bad) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "%s%s %.2f", names.empty() ? "" : ", ", c.c_str(), dis[c]);
      names += buf;
    }
    out.events.push_back("disagrees with the detector (hand sizes): " + names);
  }
  return out;
}

std::string GuidedTracker::sampleTrust(const HandDetection& d, const HandState& s) {
  const double a = agreement(d, s);
  if (!(a >= 0)) return "";
  trust_samples_.push_back(a);
  if (static_cast<int>(trust_samples_.size()) < guide_.trust_frames) return "";
  std::vector<double> v = trust_samples_;
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  trust_agreement_ = v[v.size() / 2];
  const double span = std::max(1e-9, guide_.trust_none - guide_.trust_full);
  trust_ = std::clamp((guide_.trust_none - trust_agreement_) / span, 0.0, 1.0);
  char buf[240];
  std::snprintf(buf, sizeof buf,
                "detector trust %.2f: its keypoints are %.3f hand sizes from the track (median of %d frames)%s",
                trust_, trust_agreement_, guide_.trust_frames,
                trust_ > 0 ? "" : "; not used as evidence (it still starts and re-acquires)");
  return buf;
}

void GuidedTracker::resetShape() {
  palm_points_.clear();
  palm_link_ = -1;
  for (size_t l = 0; l < model_.links.size(); ++l)
    if (model_.links[l].parent < 0) {
      palm_link_ = static_cast<int>(l);
      break;
    }
  if (palm_link_ < 0) return;
  const Pose rest = forwardKinematics(model_, HandState::rest(model_));
  const Eigen::Isometry3d palm_T_camera = rest.camera_T_link[static_cast<size_t>(palm_link_)].inverse();
  const auto& conv = keypointConvention();
  for (size_t i = 0; i < conv.size(); ++i) {
    const auto [link, p] = model_.keypoint(conv[i]);
    if (link < 0) continue;
    // On the palm, or at the centre of a joint on the palm (where the link's
    // rotation does not move it): a point of the palm's rigid frame.
    const bool on_palm = link == palm_link_;
    const bool at_palm_joint = model_.links[static_cast<size_t>(link)].parent == palm_link_ && p.norm() < 1e-9;
    PalmPoint pp;
    pp.conv = static_cast<int>(i);
    pp.name = conv[i];
    if (on_palm || at_palm_joint) {
      pp.link = palm_link_;
      pp.base = on_palm ? p : Eigen::Vector3d(palm_T_camera * (rest.camera_T_link[static_cast<size_t>(link)] * p));
    } else {
      if (!guide_.shape_fingers) continue;
      pp.link = link;
      pp.base = p;
    }
    palm_points_.push_back(pp);
  }
}

double GuidedTracker::shapeOffsetMaxMm() const {
  double m = 0;
  for (const auto& p : palm_points_) m = std::max(m, p.offset.norm());
  return m;
}

void GuidedTracker::learnShape(const HandDetection& d, const HandState& s) {
  if (guide_.shape_rate <= 0 || palm_link_ < 0 || !(trust_ > 0)) return;
  const Pose pose = forwardKinematics(tracker_->model(), s);
  for (auto& pp : palm_points_) {
    const Eigen::Isometry3d& T = pose.camera_T_link[static_cast<size_t>(pp.link)];
    const Eigen::Vector2d& px = d.keypoints2d[static_cast<size_t>(pp.conv)];
    const Eigen::Vector3d P = T * (pp.base + pp.offset);
    if (P.z() <= 1 || !px.allFinite()) continue;
    const Eigen::Vector2d r = px - camera_.project(P);
    // The pixel offset as a move parallel to the image at the point's depth, in the palm frame.
    const Eigen::Vector3d move = T.linear().transpose() * Eigen::Vector3d(r.x() * P.z() / camera_.fx, r.y() * P.z() / camera_.fy, 0);
    if (!move.allFinite()) continue;
    const double rate = std::max(guide_.shape_rate, 1.0 / (pp.n + 1));
    pp.offset += rate * move;
    if (pp.offset.norm() > guide_.shape_max_mm) pp.offset *= guide_.shape_max_mm / pp.offset.norm();
    ++pp.n;
    tracker_->setKeypointPoint(pp.name, pp.link, pp.base + pp.offset);
  }
}

void GuidedTracker::makeTracker(const HandModel& m, bool always) {
  if (!tracker_ || always || m.side != model_.side) {
    model_ = m;
    tracker_ = std::make_unique<Tracker>(model_, camera_, cfg_);
    resetShape();  // a new model (mirrored, or the person's): its own palm points
  }
}

void GuidedTracker::resetBias() {
  for (auto& b : bias_) b.setZero();
  bias_n_.fill(0);
}

void GuidedTracker::start(const cv::Mat& image, const HandState& state, bool detector_pose) {
  resetBias();
  resetTrust();
  if (detector_pose) trust_ = 1;
  makeTracker(model_);
  tracker_->initialise(image, state);
  side_fixed_ = true;
  side_window_left_ = 0;  // a given side (the user's, an init's)
}

void GuidedTracker::startWithTemplates(TemplateSet templates, const HandState& state) {
  resetBias();
  resetTrust();
  makeTracker(model_);
  tracker_->setState(state);
  tracker_->setTemplates(std::move(templates));
  side_fixed_ = true;
  side_window_left_ = 0;
}

KeypointEvidence GuidedTracker::evidenceOf(const HandDetection& d) {
  KeypointEvidence e;
  for (size_t i = 0; i < e.px.size(); ++i) {
    e.px[i] = d.keypoints2d[i];
    e.weight[i] = d.keypoints2d[i].allFinite() ? std::clamp(static_cast<double>(d.presence), 0.0, 1.0) : 0.0;
  }
  return e;
}

GuidedTracker::Fit GuidedTracker::fitTo(const HandDetection& d, int width, int height, const HandState* near,
                                        const IkOptions* opt) {
  Fit f;
  f.detection = d;
  f.why = unusableReason(f.detection, width, height);
  if (!f.why.empty()) return f;
  const HandModel m = modelForDetection(model_, f.detection, guide_.keep_side || side_fixed_);
  IkResult ik = fitDetection(m, camera_, f.detection, near, opt ? *opt : guide_.ik);
  if (!ik.ok || !ik.state.allFinite()) {
    f.why = "the model could not be fitted to the detected keypoints";
    return f;
  }
  f.why = fitRefusal(f.detection, ik.rms, guide_.max_fit_share);
  if (!f.why.empty()) return f;
  f.ik = std::move(ik);
  return f;
}

std::string GuidedTracker::startFromDetector(const cv::Mat& image, HandDetection* detection) {
  if (!detector_) return "no detector";
  const HandDetection d = detector_->detect(image);
  if (detection) *detection = d;
  return startFromDetection(image, d);
}

std::string GuidedTracker::startFromDetection(const cv::Mat& image, const HandDetection& d) {
  IkOptions opt = guide_.ik;
  opt.fit_palm = guide_.fit_palm_at_start;
  if (const std::string doubt = doubtfulStart(d, guide_.start_presence); !doubt.empty()) return doubt;
  Fit f = fitTo(d, image.cols, image.rows, nullptr, &opt);
  if (!f.ik) return f.why;
  startAtFit(image, *f.ik);
  side_window_left_ = guide_.keep_side ? 0 : guide_.side_window;
  return "";
}

void GuidedTracker::startAtFit(const cv::Mat& image, const IkResult& ik) {
  resetBias();
  resetTrust();
  trust_ = 1;  // the track is the detector's reading of the hand
  makeTracker(ik.model, true);
  tracker_->initialise(image, ik.state);
  side_fixed_ = true;
}

bool GuidedTracker::confirmSide(const cv::Mat& image, TrackOutput& out) {
  if (side_window_left_ <= 0) return false;
  --side_window_left_;
  if (!last_det_ || !fresh_ || side_against_ < 3 || side_against_ <= side_for_ || sideProbability(*last_det_) >= 0.5)
    return false;
  if (!doubtfulStart(*last_det_, guide_.start_presence).empty()) return false;  // the next detection of the window may
  side_window_left_ = 0;
  const int for_side = side_for_, against = side_against_;
  side_fixed_ = false;  // the detection's side
  Fit f = fitTo(*last_det_, image.cols, image.rows);
  side_fixed_ = true;
  if (!f.ik) return false;
  startAtFit(image, *f.ik);
  tracker_->setEvidence(evidenceOf(f.detection));
  TrackOutput again = tracker_->track(image);
  again.events.insert(again.events.begin(), out.events.begin(), out.events.end());
  char buf[200];
  std::snprintf(buf, sizeof buf, "restarted as the %s hand: %d of the start's first %d detections read it",
                model_.side == Side::Left ? "left" : "right", against, against + for_side);
  again.events.push_back(buf);
  ++side_switches_;
  out = std::move(again);
  return true;
}

namespace {
// The 21 design.md keypoints of a state, projected; false when the model
// lacks some (a two-finger model).
bool projectedKeypoints(const HandModel& m, const Camera& cam, const HandState& s,
                        std::array<Eigen::Vector2d, 21>& out) {
  const auto names = m.keypointNames();
  const auto& all = keypointConvention();
  if (names.size() != all.size()) return false;
  const auto kp = keypoints3d(m, forwardKinematics(m, s));
  for (size_t i = 0; i < all.size(); ++i) {
    if (names[i] != all[i] || kp[i].z() <= 1) return false;
    out[i] = cam.project(kp[i]);
  }
  return true;
}

// The detector's crop for a state (MediaPipe's, from its projected keypoints), if it has one.
std::optional<HandRect> cropAt(const HandModel& m, const Camera& cam, const HandState& s) {
  std::array<Eigen::Vector2d, 21> kp;
  if (!projectedKeypoints(m, cam, s, kp)) return std::nullopt;
  const HandRect r = nextRect(kp);
  return r.valid() ? std::optional<HandRect>(r) : std::nullopt;
}
}  // namespace

TrackOutput GuidedTracker::track(const cv::Mat& image) {
  if (!started()) throw InputError("tracker: track() before start");
  // Not while the detector is not trusted as evidence (it then only re-acquires).
  const bool evidence =
      detector_ && guide_.detect_every > 0 && trust_ != 0 && frames_ % guide_.detect_every == 0;
  std::optional<HandDetection> d;
  if (evidence) {
    HandDetector& ev = evidence_detector_ ? *evidence_detector_ : *detector_;
    if (!ev.region()) {
      // The detector lost the hand: its next crop from the tracker's state, before the palm detector.
      std::array<Eigen::Vector2d, 21> kp;
      if (projectedKeypoints(model_, camera_, tracker_->state(), kp)) ev.setRegion(nextRect(kp));
    }
    d = ev.detect(image);
  }
  return trackWith(image, std::move(d));
}

FrameRecord GuidedTracker::record(const TrackOutput& out, int64_t frame, double t_s) const {
  FrameRecord rec = tracker_->record(out, frame, t_s);
  if (checked_) {
    // Which links the trusted detector's keypoints agree with (their finger's).
    for (auto& [name, v] : rec.links) {
      const int l = model_.linkIndex(name);
      if (l < 0) continue;
      const std::string& c = model_.links[static_cast<size_t>(l)].chain;
      v.detector_agrees = std::find(disagreeing_.begin(), disagreeing_.end(), c) == disagreeing_.end();
    }
  }
  if (last_det_) {
    rec.extra["presence"] = last_det_->presence;
    rec.extra["detector_ms"] = last_det_->ms;
  }
  return rec;
}

FrameRecord GuidedTracker::waitingRecord(int64_t frame, double t_s, const std::string& why) {
  FrameRecord rec;
  rec.frame = frame;
  rec.t = t_s;
  rec.lost = true;
  rec.events.push_back("waiting for a hand: " + why);
  return rec;
}

void GuidedTracker::recropIfFarther(const cv::Mat& image, Fit& f, TrackOutput& out) {
  if (!f.ik || !(guide_.recrop_depth_ratio > 0) || !detector_ || !last_good_ ||
      frames_ - last_good_frame_ > guide_.recrop_frames)
    return;
  const double was = last_good_->camera_t_palm_mm.z(), now = f.ik->state.camera_t_palm_mm.z();
  if (!(was > 0) || !(now > guide_.recrop_depth_ratio * was)) return;
  const std::optional<HandRect> r = cropAt(model_, camera_, *last_good_);
  if (!r) return;
  // The detector on that crop first (the palm detector when it holds no
  // hand). Not counted or voted as the frame's detection: a second reading of
  // it. The side as screenSide judges it. When it is not taken, the
  // detector's next crop is what it was.
  const std::optional<HandRect> before = detector_->region();
  detector_->setRegion(*r);
  HandDetection d = detector_->detect(image);
  auto keepFirst = [&] {
    if (before)
      detector_->setRegion(*before);
    else
      detector_->reset();
  };
  const bool other_side = guide_.min_side_probability > 0 && sideProbability(d) < guide_.min_side_probability &&
                          side_against_ <= side_for_;
  if (!d.found || d.presence < guide_.start_presence || other_side) return keepFirst();
  Fit again = fitTo(d, image.cols, image.rows);
  if (!again.ik || !(again.ik->state.camera_t_palm_mm.z() < now)) return keepFirst();
  char buf[240];
  std::snprintf(buf, sizeof buf,
                "read again where the hand was %lld frame(s) ago: the detector's first reading put it %.2f times as "
                "far (%.0f mm), this one %.2f times",
                static_cast<long long>(frames_ - last_good_frame_), now / was, now,
                again.ik->state.camera_t_palm_mm.z() / was);
  out.events.push_back(buf);
  f = std::move(again);
  last_det_ = f.detection;
  ++recrops_;
}

std::optional<HandRect> GuidedTracker::nextRegion() const {
  return started() ? cropAt(model_, camera_, tracker_->state()) : std::nullopt;
}

double agedEvidenceFactor(double sigma_px, double motion_px_per_frame, double age_frames) {
  if (!(sigma_px > 0)) return 0.5;
  const double u = motion_px_per_frame * age_frames;
  const double f = sigma_px * sigma_px / (sigma_px * sigma_px + u * u);
  return std::isfinite(f) ? f : 0.0;
}

TrackOutput GuidedTracker::trackFrame(const cv::Mat& image, int64_t index, std::optional<HandDetection> detection,
                                      int64_t detected_frame) {
  pending_evidence_.reset();
  bool aged = false;
  if (detection && detected_frame != index) {
    // An older frame's detection: moved by the model's keypoint motion from that frame to the last one.
    const auto then = std::find_if(history_.begin(), history_.end(), [&](const auto& h) { return h.first == detected_frame; });
    if (then == history_.end() || history_.empty() || !unusableReason(*detection, image.cols, image.rows).empty()) {
      detection.reset();
    } else {
      KeypointEvidence e = correctedEvidence(*detection);
      const auto& last = history_.back();
      const auto* before = history_.size() >= 2 ? &history_[history_.size() - 2] : nullptr;
      // GuideConfig::aged_sigma_hand: s from the hand's size (wrist, 0, to middle MCP, 9, in
      // keypointConvention order), u from the keypoints' last motion per frame, in the image; with no
      // motion known yet (one frame since the start) s is 0: the weight halved.
      const double gap = before ? static_cast<double>(last.first - before->first) : 0;
      const double sigma = gap > 0 ? guide_.aged_sigma_hand * (last.second[0] - last.second[9]).norm() : 0;
      const double age = static_cast<double>(index - detected_frame);
      for (size_t k = 0; k < e.px.size(); ++k) {
        e.px[k] += last.second[k] - then->second[k];
        const double motion = sigma > 0 ? (last.second[k] - before->second[k]).norm() / gap : 0;
        e.weight[k] *= agedEvidenceFactor(sigma, motion, age);
      }
      pending_evidence_ = e;
      aged = true;
    }
  }
  fresh_ = !aged;
  TrackOutput out = trackWith(image, std::move(detection));
  fresh_ = true;
  pending_evidence_.reset();
  if (aged && trust_ > 0) out.events.push_back("evidence from frame " + std::to_string(detected_frame) + " through the motion model");
  std::array<Eigen::Vector2d, 21> kp;
  if (projectedKeypoints(model_, camera_, out.state, kp)) {
    history_.emplace_back(index, kp);
    while (history_.size() > 8) history_.pop_front();
  }
  return out;
}

double GuidedTracker::sideProbability(const HandDetection& d) const {
  const double h = std::clamp(static_cast<double>(d.handedness), 0.0, 1.0);
  return model_.side == Side::Right ? h : 1.0 - h;
}

std::string GuidedTracker::screenSide(const HandDetection& d, const cv::Mat& image) {
  if (!d.found || !unusableReason(d, image.cols, image.rows).empty()) return "";
  const double p = sideProbability(d);
  // Refused only while the detector's readings of this track mostly agree with
  // the model's side (a hand the user chose against it keeps every detection).
  std::string event;
  if (guide_.min_side_probability > 0 && p < guide_.min_side_probability && side_against_ <= side_for_) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "detection not used: it reads the other hand (P(%s hand) = %.2f)",
                  model_.side == Side::Right ? "right" : "left", p);
    event = buf;
    ++other_hand_;
  }
  if (fresh_) ++(p >= 0.5 ? side_for_ : side_against_);  // an older frame's detection has voted already
  return event;
}

TrackOutput GuidedTracker::trackWith(const cv::Mat& image, std::optional<HandDetection> detection) {
  const auto t0 = std::chrono::steady_clock::now();
  TrackOutput out = trackWithUntimed(image, std::move(detection));
  out.timings.total_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

TrackOutput GuidedTracker::trackWithUntimed(const cv::Mat& image, std::optional<HandDetection> detection) {
  if (!started()) throw InputError("tracker: track() before start");
  last_det_ = std::move(detection);
  ++frames_;
  std::string ignored_why;
  // The detector reads the mirror image of the tracked hand: none of its keypoints is used.
  std::string other_hand = last_det_ ? screenSide(*last_det_, image) : "";
  if (last_det_ && other_hand.empty()) {
    const std::string why = unusableReason(*last_det_, image.cols, image.rows);
    if (why.empty()) {
      // The first evidence after a start: the offsets at the start pose (the
      // truth, a fit, or the pose the user aligned) before any is used.
      if (bias_n_[0] == 0 && bias_n_[9] == 0) learnBias(*last_det_, tracker_->state());
      if (guide_.evidence && trust_ > 0) {
        KeypointEvidence e = pending_evidence_ ? *pending_evidence_ : correctedEvidence(*last_det_);
        for (auto& w : e.weight) w *= trust_;
        tracker_->setEvidence(e);
      }
      if (guide_.propose) {
        // The model fitted to the detection, from the tracker's last state.
        const HandState near = tracker_->state();
        IkOptions opt = guide_.ik;
        opt.fit_palm = false;
        opt.iterations = 20;
        IkResult fit = fitDetection(model_, camera_, *last_det_, &near, opt);
        if (fit.ok && fit.state.allFinite()) tracker_->setProposal(fit.state);
      }
    } else if (last_det_->found) {
      ++ignored_;  // a hand, but a NaN or out-of-frame keypoint: not evidence
      ignored_why = why;
    }
  }
  TrackOutput out = tracker_->track(image);
  if (!ignored_why.empty()) out.events.push_back("detection ignored: " + ignored_why);
  if (!other_hand.empty()) out.events.push_back(other_hand);
  disagreeing_.clear();
  checked_ = false;
  const bool usable = last_det_ && ignored_why.empty() && other_hand.empty() && last_det_->found;
  if (guide_.finger_disagreement > 0 && trust_ >= 1 && fresh_ && usable && !out.lost) {
    out = checkFingers(image, *last_det_, std::move(out));
    checked_ = true;
    if (guide_.refresh_agreement > 0 && !out.lost) refreshTemplates(image, *last_det_, out);
  }
  // What a detection of this very frame says about the detector (an older
  // frame's has moved since): its trust while undecided, then the hand's shape.
  if (usable && !out.lost && fresh_) {
    if (trust_ < 0) {
      const std::string decided = sampleTrust(*last_det_, out.state);
      if (!decided.empty()) out.events.push_back(decided);
    } else if (out.confidence >= guide_.bias_min_confidence) {
      learnShape(*last_det_, out.state);
    }
  }
  if (usable && !out.lost && out.confidence >= guide_.bias_min_confidence)
    learnBias(*last_det_, out.state);
  if (!out.lost && out.confidence >= guide_.bias_min_confidence) {
    last_good_ = out.state;
    last_good_frame_ = frames_;
  }
  if (confirmSide(image, out)) return out;
  if (!out.lost || !guide_.reacquire || (!detector_ && !last_det_)) return out;
  // Lost: this frame's detection, or one looking where the hand was last seen
  // well (else the palm detector runs); an older frame's detection (from the
  // detector thread, through the motion model) is not where the hand is now.
  if (!last_det_ || !last_det_->found || (!fresh_ && detector_)) {
    if (!detector_) return out;
    std::array<Eigen::Vector2d, 21> kp;
    if (projectedKeypoints(model_, camera_, out.state, kp))
      detector_->setRegion(nextRect(kp));
    else
      detector_->reset();
    last_det_ = detector_->detect(image);
    other_hand = screenSide(*last_det_, image);
    if (!other_hand.empty()) out.events.push_back(other_hand);
  }
  if (!other_hand.empty()) return out;  // not re-acquired from the mirror image
  Fit f = fitTo(*last_det_, image.cols, image.rows);
  recropIfFarther(image, f, out);
  if (!f.ik) {
    out.events.push_back("detector: " + f.why);
    return out;
  }
  // First the templates the tracker has (captured where the track was good)
  // aligned from the detector's pose: the detector's keypoints are biased on
  // hands unlike those it was trained on, and templates captured at a biased
  // pose keep that bias. Only when they no longer match the hand (its look
  // changed while it was gone) are they recaptured at the detector's pose.
  tracker_->setState(f.ik->state);
  const KeypointEvidence ev = evidenceOf(f.detection);
  tracker_->setEvidence(ev);
  TrackOutput again = tracker_->track(image);
  bool recaptured = false;
  if (again.lost) {
    tracker_->initialise(image, f.ik->state);
    tracker_->setEvidence(ev);
    again = tracker_->track(image);
    recaptured = true;
  }
  again.events.insert(again.events.begin(), out.events.begin(), out.events.end());
  char buf[200];
  std::snprintf(buf, sizeof buf, "re-acquired from the detector (presence %.2f, fit %.1f px = %.3f of the hand, %s)",
                f.detection.presence, f.ik->rms, fitShare(f.detection, f.ik->rms),
                recaptured ? "templates recaptured" : "templates kept");
  again.events.push_back(buf);
  ++reacquisitions_;
  return again;
}

}  // namespace digiteyes::detect
