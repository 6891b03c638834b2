#include "core/tracker.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <optional>
#include <thread>

#include <Eigen/Cholesky>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/kinematics.hpp"

namespace digiteyes {

int automaticTrackerThreads(bool detector_alongside) {
  const int cores = std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  return detector_alongside && cores <= 2 ? 1 : std::min(cores, 2);
}

namespace {

using Clock = std::chrono::steady_clock;
double msSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

}  // namespace

const char* optimizerName(Optimizer o) {
  switch (o) {
    case Optimizer::GradientDescent: return "gd";
    case Optimizer::GaussNewton: return "gn";
    case Optimizer::LevenbergMarquardt: return "lm";
  }
  return "?";
}

Optimizer parseOptimizer(const std::string& s) {
  if (s == "gd") return Optimizer::GradientDescent;
  if (s == "gn") return Optimizer::GaussNewton;
  if (s == "lm") return Optimizer::LevenbergMarquardt;
  throw InputError("--optimizer: expected gd, gn or lm, got '" + s + "'");
}

std::vector<int> depthOrder(const HandModel& model, const HandState& s) {
  const Pose pose = forwardKinematics(model, s);
  std::vector<std::pair<double, int>> d;
  for (size_t j = 0; j < model.links.size(); ++j) {
    const Link& l = model.links[j];
    Eigen::Vector2d c = Eigen::Vector2d::Zero();
    for (const auto& b : l.boundary) c += b;
    c /= double(l.boundary.size());
    d.emplace_back((pose.camera_T_link[j] * Eigen::Vector3d(c.x(), c.y(), 0)).z(), static_cast<int>(j));
  }
  std::sort(d.begin(), d.end());
  std::vector<int> o;
  for (auto& p : d) o.push_back(p.second);
  return o;
}

Tracker::Tracker(HandModel model, Camera camera, TrackerConfig cfg)
    : model_(std::move(model)), camera_(camera), cfg_(std::move(cfg)) {
  // The working resolution: frames wider than max_width are halved (as often
  // as needed) before anything else; the tracker's cameras are scaled with them.
  work_camera_ = camera_;
  if (cfg_.max_width > 0)
    while (work_camera_.width > cfg_.max_width && work_camera_.width >= 64 && work_camera_.height >= 64)
      work_camera_ = work_camera_.scaled(0.5);
  pinhole_ = work_camera_;
  pinhole_.k1 = pinhole_.k2 = pinhole_.p1 = pinhole_.p2 = pinhole_.k3 = 0;
  if (work_camera_.hasDistortion()) {
    // Map from the undistorted (pinhole) image to the distorted frame, once.
    undistort_x_.create(work_camera_.height, work_camera_.width, CV_32F);
    undistort_y_.create(work_camera_.height, work_camera_.width, CV_32F);
    for (int y = 0; y < work_camera_.height; ++y)
      for (int x = 0; x < work_camera_.width; ++x) {
        Eigen::Vector3d ray((x - pinhole_.cx) / pinhole_.fx, (y - pinhole_.cy) / pinhole_.fy, 1);
        Eigen::Vector2d d = work_camera_.project(ray);
        undistort_x_.at<float>(y, x) = float(d.x());
        undistort_y_.at<float>(y, x) = float(d.y());
      }
  }
  cfg_.pyramid_levels = std::clamp(cfg_.pyramid_levels, 1, 5);
  for (int l = 0; l < cfg_.pyramid_levels; ++l) level_cams_.push_back(pinhole_.scaled(std::pow(0.5, l)));
  state_ = HandState::rest(model_);
  // Finger chains for the re-search: joints whose range lies mostly on one
  // side of rest (flexions; abductions are symmetric and left alone).
  std::map<std::string, std::vector<int>> chains;
  for (size_t j = 0; j < model_.joints.size(); ++j) {
    const Joint& jt = model_.joints[j];
    const std::string& c = model_.links[jt.link].chain;
    const double up = jt.max_rad - jt.rest_rad, down = jt.rest_rad - jt.min_rad;
    if (c != model_.links[0].chain && up > 0.3 && up > 2 * down) chains[c].push_back(static_cast<int>(j));
  }
  for (auto& [c, js] : chains) {
    search_chains_.push_back(js);
    std::vector<int> links;
    for (size_t i = 0; i < model_.links.size(); ++i)
      if (model_.links[i].chain == c) links.push_back(static_cast<int>(i));
    search_chain_links_.push_back(links);
  }
}

int Tracker::searchChain() {
  const int nc = static_cast<int>(search_chains_.size());
  // Every other frame the chain whose visible templates matched the image
  // worst in the last frame (a finger left behind by a fast move), when that
  // match is poor; otherwise, and in between, each chain in turn. (Searching
  // the worst chain besides the next in turn, every frame, lost more frames
  // of the synthetic suite: docs/tracking.md.)
  if (cfg_.finger_search_worst > 0 && (search_tick_++ & 1) && !last_seg_.link_ii.empty()) {
    int worst = -1;
    double worst_score = cfg_.finger_search_worst;
    for (int c = 0; c < nc; ++c) {
      double ii = 0, tt = 0, it = 0, vis = 0;
      for (int l : search_chain_links_[c]) {
        ii += last_seg_.link_ii[l], tt += last_seg_.link_tt[l], it += last_seg_.link_it[l];
        vis += last_seg_.visible[l];
      }
      if (vis < 20) continue;
      const double score = normalisedCorrelation(ii, tt, it, vis);
      if (score != 0 && score < worst_score) worst_score = score, worst = c;
    }
    if (worst >= 0) return worst;
  }
  return search_next_++ % nc;
}

Tracker::~Tracker() = default;
Tracker::Tracker(Tracker&&) noexcept = default;
Tracker& Tracker::operator=(Tracker&&) noexcept = default;

std::vector<int> Tracker::orderFor(const HandState& s, const Eigen::VectorXd& velocity) const {
  if (cfg_.order_fn) return cfg_.order_fn(model_, pinhole_, s, velocity);
  if (vis_) {
    const VisibilityOrder* prev = vis_->current().order.empty() ? nullptr : &vis_->current();
    return vis_->analyzer().compute(pinhole_, s, velocity, nullptr, prev).order;
  }
  return depthOrder(model_, s);
}

std::vector<int> Tracker::frameOrder(const HandState& start, const Eigen::VectorXd& velocity, TrackOutput& out) {
  if (!vis_) {
    std::vector<int> order = orderFor(start, velocity);
    if (!prev_order_.empty() && order != prev_order_) {
      std::string e = "visibility order changed:";
      for (int j : order) e += " " + model_.links[j].name;
      out.events.push_back(e);
    }
    return order;
  }
  const VisibilityOrder& vo = vis_->update(pinhole_, start, velocity);
  std::vector<int> order = vo.order;
  if (cfg_.resolve_ambiguities && !vo.ambiguities.empty()) {
    // The ambiguity policy (TrackerConfig): both outcomes of each overlapping
    // ambiguous pair evaluated at the prediction; the lower error wins.
    std::vector<OcclusionAmbiguity> amb;
    for (const auto& a : vo.ambiguities)
      if (a.overlap_px >= cfg_.ambiguity_min_overlap_px) amb.push_back(a);
    std::sort(amb.begin(), amb.end(), [](const auto& x, const auto& y) { return x.overlap_px > y.overlap_px; });
    if (static_cast<int>(amb.size()) > cfg_.max_ambiguity_trials) amb.resize(cfg_.max_ambiguity_trials);
    if (!amb.empty()) {
      auto warps = computeWarps(model_, level_cams_[0], start, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
      const PassInput base = passInput(warps, 0, order, start);
      std::vector<PassInput> trials;
      std::vector<size_t> trial_amb;
      for (size_t k = 0; k < amb.size(); ++k) {
        auto alt = alternativeOrder(vo, amb[k].a, amb[k].b);
        if (!alt || *alt == order) continue;
        trials.push_back(base);
        trials.back().order = *alt;
        trial_amb.push_back(k);
      }
      // The orders differ only where two links whose order flips both cover
      // a pixel: the energies are compared over those pixels alone
      // (changedRegion; the rest of the composite is the same in every trial).
      cv::Rect region;
      for (const PassInput& t : trials) region |= changedRegion(base, t);
      region &= base.roi;
      auto energy = [&](PassInput in) {
        in.roi = region;
        const double e = passEnergy(in);
        out.passes++;
        return e;
      };
      int chosen = -1;
      std::vector<int> best_order = order;
      if (!region.empty()) {
        double best = energy(base);
        const double margin = 1e-6 * best;  // a decisive difference, not rounding
        for (size_t t = 0; t < trials.size(); ++t) {
          const double e = energy(trials[t]);
          if (std::isfinite(e) && e < best - margin)
            best = e, best_order = trials[t].order, chosen = static_cast<int>(trial_amb[t]);
        }
      }
      if (chosen >= 0) {
        const auto& a = amb[chosen];
        const auto pos = [&](int l) { return std::find(best_order.begin(), best_order.end(), l) - best_order.begin(); };
        const bool a_first = pos(a.a) < pos(a.b);
        out.events.push_back("ambiguity " + model_.links[a.a].name + "~" + model_.links[a.b].name +
                             " resolved by the lower error: " + model_.links[a_first ? a.a : a.b].name +
                             " in front");
        vis_->choose(best_order);
        order = best_order;
      }
    }
  }
  const auto& ev = vis_->lastEvent();
  if (!ev.description.empty()) out.events.push_back(ev.description);
  return order;
}

void Tracker::setState(const HandState& s) {
  // A non-finite state (an IK that diverged) would make every later output
  // NaN; joints outside their limits would start the solver outside its
  // feasible set (tests/test_guards.cpp).
  if (!s.allFinite()) throw InputError("tracker: the initial state is not finite");
  state_ = s;
  clampToLimits(model_, state_);
  last_good_ = state_;
  have_prev_ = false;
  lost_ = false;
  have_follow_ = false;
  last_seg_ = Segmentation{};
  if (vis_) vis_->reset();
}

std::vector<HandState> Tracker::fingerHypotheses(const HandState& s, int chain) const {
  std::vector<HandState> out;
  for (double f : {0.0, cfg_.finger_search_bend}) {
    HandState h = s;
    for (int j : search_chains_[chain]) {
      const Joint& jt = model_.joints[j];
      h.joints_rad[j] = jt.rest_rad + f * (jt.max_rad - jt.rest_rad);
    }
    out.push_back(h);
  }
  return out;
}

void Tracker::filterFrame(const cv::Mat& image, const HandState& around, const std::vector<HandState>& also) {
  if (image.empty()) throw InputError("empty frame");
  if (image.cols != camera_.width || image.rows != camera_.height)
    throw InputError("frame size " + std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                     " differs from the camera's " + std::to_string(camera_.width) + "x" +
                     std::to_string(camera_.height));
  // The region the hand can reach: its templates' boxes at `around`, plus a margin.
  auto warps = computeWarps(model_, pinhole_, around, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
  cv::Rect box;
  for (const auto& w : warps)
    if (w.valid) box |= w.bbox;
  for (const auto& a : also)
    for (const auto& w : computeWarps(model_, pinhole_, a, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_))
      if (w.valid) box |= w.bbox;
  const cv::Rect full(0, 0, work_camera_.width, work_camera_.height);
  if (box.empty()) box = full;
  const int m = cfg_.roi_margin_px;
  box = cv::Rect(box.x - m, box.y - m, box.width + 2 * m, box.height + 2 * m) & full;
  if (box.empty()) box = cv::Rect(0, 0, 1, 1);
  const int levels = std::max(cfg_.pyramid_levels, 1);
  const std::vector<cv::Rect> stale = roi_;  // what the LoG images hold from the last frame
  roi_.assign(levels, cv::Rect());
  cv::Size size = full.size();
  for (int l = 0; l < levels; ++l) {
    const double s = std::pow(0.5, double(l));
    cv::Rect r(int(std::floor(box.x * s)), int(std::floor(box.y * s)), int(std::ceil(box.width * s)) + 1,
               int(std::ceil(box.height * s)) + 1);
    roi_[l] = r & cv::Rect(cv::Point(0, 0), size);
    size = cv::Size((size.width + 1) / 2, (size.height + 1) / 2);  // cv::pyrDown's
  }
  if (image.cols == work_camera_.width && image.rows == work_camera_.height && undistort_x_.empty()) {
    // Gray conversion and pyramid only where the filters read (the rest of
    // the frame is never looked at).
    grayPyramidFor(image, roi_, cfg_.filter, pyr_);
  } else {
    toGrayFloat(image, gray_);
    if (gray_.cols != work_camera_.width || gray_.rows != work_camera_.height) {
      cv::Mat small;
      cv::resize(gray_, small, cv::Size(work_camera_.width, work_camera_.height), 0, 0, cv::INTER_AREA);
      gray_ = small;
    }
    if (!undistort_x_.empty()) {
      cv::Mat u;
      cv::remap(gray_, u, undistort_x_, undistort_y_, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
      gray_ = u;
    }
    buildPyramid(gray_, levels, pyr_);
  }
  log_.resize(pyr_.size());
  for (size_t l = 0; l < pyr_.size(); ++l) {
    roi_[l] &= cv::Rect(0, 0, pyr_[l].cols, pyr_[l].rows);
    logFilter(pyr_[l], roi_[l], cfg_.filter, log_[l], l < stale.size() ? &stale[l] : nullptr);
  }
}

void Tracker::initialise(const cv::Mat& image, const HandState& state) {
  setState(state);
  {
    const Pose pose = forwardKinematics(model_, state);
    plane_z_.assign(model_.links.size(), 0.0);
    for (size_t j = 0; j < model_.links.size(); ++j) {
      const Eigen::Vector3d z = pose.camera_T_link[j].linear().col(2);
      const Eigen::Vector3d to_camera = -pose.camera_T_link[j].translation();
      const double side = z.dot(to_camera) >= 0 ? 1.0 : -1.0;
      plane_z_[j] = side * cfg_.surface_offset * 0.5 * model_.links[j].thickness_mm;
    }
  }
  vis_.reset();
  if (!cfg_.order_fn && cfg_.order == OrderKind::Kinematic) {
    VisibilityConfig vc;
    vc.plane_z_mm = plane_z_;
    vis_ = std::make_unique<VisibilitySequence>(model_, vc);
  }
  // Capture over the whole image so that every texel sees real filtered pixels.
  const int saved_margin = cfg_.roi_margin_px;
  cfg_.roi_margin_px = std::max(saved_margin, 64);
  filterFrame(image, state);
  cfg_.roi_margin_px = saved_margin;
  templates_ = TemplateSet{};
  templates_.model_name = model_.name;
  templates_.image_width = work_camera_.width;
  templates_.image_height = work_camera_.height;
  templates_.levels.resize(pyr_.size());
  const std::vector<int> order =
      vis_ ? vis_->update(pinhole_, state, Eigen::VectorXd::Zero(model_.numDofs())).order
           : orderFor(state, Eigen::VectorXd::Zero(model_.numDofs()));
  for (size_t l = 0; l < pyr_.size(); ++l) {
    captureLevel(model_, level_cams_[l], state, cfg_.deformation, log_[l], order, cfg_.pass_config.ramp_px,
                 cfg_.capture, templates_.levels[l], nullptr, &plane_z_);
    if (cfg_.background_template) templates_.levels[l].background = log_[l].clone();
  }
  prev_order_ = order;
}

PassInput Tracker::passInput(const std::vector<LinkWarp>& warps, int level, const std::vector<int>& order,
                             const HandState& s) const {
  PassInput in;
  in.image = &log_[level];
  in.roi = roi_[level];
  in.warps = &warps;
  in.order = order;
  in.num_dofs = model_.numDofs();
  in.tpl.assign(model_.links.size(), nullptr);
  const Pose pose = forwardKinematics(model_, s);
  const TemplateLevel& tl = templates_.levels[level];
  for (size_t j = 0; j < model_.links.size(); ++j) {
    if (j >= tl.views.size() || tl.views[j].empty()) continue;
    Eigen::Vector3d dir = pose.camera_T_link[j].linear().transpose() * pose.camera_T_link[j].translation().normalized();
    in.tpl[j] = &tl.views[j][templates_.bestView(level, static_cast<int>(j), dir)];
  }
  in.background = tl.background.empty() ? nullptr : &tl.background;
  return in;
}

PassOutput Tracker::runPass(const PassInput& in, bool jacobian) const {
  if (cfg_.pass == PassKind::OnePass) {
    if (!onepass_) onepass_ = std::make_unique<OnePassKernel>(cfg_.threads);
    return onepass_->run(in, cfg_.pass_config, jacobian);
  }
  return referencePass(in, cfg_.pass_config, jacobian);
}

double Tracker::passEnergy(const PassInput& in) const {
  if (cfg_.pass == PassKind::OnePass) {
    if (!onepass_) onepass_ = std::make_unique<OnePassKernel>(cfg_.threads);
    return onepass_->residual(in, cfg_.pass_config).E;
  }
  return referencePass(in, cfg_.pass_config, false).ne.E;
}

void Tracker::prepare(const cv::Mat& image, const HandState& around) { filterFrame(image, around); }

void Tracker::setKeypointPoint(const std::string& name, int link, const Eigen::Vector3d& p) {
  if (link < 0 || link >= static_cast<int>(model_.links.size()))
    throw InputError("tracker: keypoint " + name + ": no link " + std::to_string(link));
  if (!p.allFinite()) throw InputError("tracker: keypoint " + name + ": non-finite point");
  bool found = false;
  for (auto& l : model_.links) {
    const auto it = std::find_if(l.keypoints.begin(), l.keypoints.end(), [&](const Keypoint& k) { return k.name == name; });
    if (it == l.keypoints.end()) continue;
    l.keypoints.erase(it);
    found = true;
  }
  if (!found) throw InputError("tracker: the model has no keypoint " + name);
  model_.links[static_cast<size_t>(link)].keypoints.push_back({name, p});
}

void Tracker::setHypotheses(std::vector<HandState> h) { hypotheses_ = std::move(h); }
void Tracker::setProposal(const HandState& p) {
  if (p.allFinite() && p.joints_rad.size() == static_cast<Eigen::Index>(model_.joints.size())) proposal_ = p;
}

void Tracker::setEvidence(const KeypointEvidence& e) {
  obs0_.clear();
  const auto& conv = keypointConvention();
  const auto names = model_.keypointNames();
  for (size_t i = 0; i < conv.size() && i < e.px.size(); ++i) {
    if (!(e.weight[i] > 0) || !std::isfinite(e.weight[i]) || !e.px[i].allFinite()) continue;
    const auto [link, p] = model_.keypoint(conv[i]);
    if (link < 0) continue;
    // Frame pixel (distorted, full size) -> the tracker's undistorted working pixel.
    const Eigen::Vector3d ray = camera_.unproject(e.px[i]);
    if (!ray.allFinite()) continue;
    KeypointObservation o;
    o.link = link;
    o.p_link = p;
    o.px = pinhole_.project(ray);
    if (!o.px.allFinite()) continue;
    o.weight = std::min(1.0, e.weight[i]);
    o.tolerance_px = std::max(0.0, e.tolerance_px) * static_cast<double>(work_camera_.width) / camera_.width;
    const int k = static_cast<int>(std::find(names.begin(), names.end(), conv[i]) - names.begin());
    if (cfg_.hidden_keypoint_factor != 1.0 && k < static_cast<int>(last_kp_visible_.size()) && !last_kp_visible_[k])
      o.weight *= cfg_.hidden_keypoint_factor;
    obs0_.push_back(o);
  }
}

std::vector<KeypointObservation> Tracker::levelObs(int level) const {
  std::vector<KeypointObservation> o = obs0_;
  const double s = std::pow(0.5, level);
  for (auto& x : o) {
    x.px *= s;
    x.tolerance_px *= s;
  }
  return o;
}

PassOutput Tracker::evaluate(const HandState& s, int level, bool jacobian,
                             const std::vector<int>* given_order) const {
  auto warps = computeWarps(model_, level_cams_[level], s, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
  std::vector<int> order = given_order ? *given_order : orderFor(s, Eigen::VectorXd::Zero(model_.numDofs()));
  return runPass(passInput(warps, level, order, s), jacobian);
}

HandState Tracker::solveLevel(int level, HandState s, int iterations, const std::vector<int>& order,
                              TrackOutput& out, PassOutput* final_pass) {
  const int n = model_.numDofs();
  const int jo = model_.jointOffset();
  double lambda = cfg_.lm_lambda;
  Eigen::VectorXd prior_w;  // fixed per level so energies stay comparable
  std::vector<double> coupling_w(model_.couplings.size(), 0.0);
  auto couplingResidual = [&](const HandState& st, size_t c) {
    const JointCoupling& jc = model_.couplings[c];
    return st.joints_rad[jc.joint] - jc.ratio * st.joints_rad[jc.follows];
  };
  // The keypoint evidence at this level (level pixels), weighed once per level.
  const std::vector<KeypointObservation> obs =
      cfg_.keypoint_weight > 0 ? levelObs(level) : std::vector<KeypointObservation>{};
  const double kp_delta = cfg_.keypoint_huber_px * std::pow(0.5, level) *
                          static_cast<double>(work_camera_.width) / camera_.width;
  double kp_scale = 0;
  auto priorEnergy = [&](const HandState& st) {
    Eigen::VectorXd d = stateDifference(model_, prior_state_, st);
    double e = 0.5 * (prior_w.array() * d.array().square()).sum();
    for (size_t c = 0; c < coupling_w.size(); ++c) e += 0.5 * coupling_w[c] * std::pow(couplingResidual(st, c), 2);
    if (kp_scale > 0) e += kp_scale * keypointEnergy(model_, level_cams_[level], st, obs, kp_delta);
    return e;
  };
  // LM: an accepted trial's Jacobian pass is the next iteration's linearisation
  // (one pass per accepted iteration instead of two).
  std::optional<PassOutput> linearised;
  // The pass at the current s, when one was run there (its segmentation is
  // what `final_pass` asks for: no extra pass at the end).
  std::optional<PassOutput> at_s;
  for (int it = 0; it < iterations; ++it) {
    auto t0 = Clock::now();
    PassOutput po;
    if (linearised) {
      po = std::move(*linearised);
      linearised.reset();
    } else {
      auto warps = computeWarps(model_, level_cams_[level], s, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
      po = runPass(passInput(warps, level, order, s), true);
      out.passes++;
      out.timings.pass_ms += msSince(t0);
    }
    auto t1 = Clock::now();
    out.iterations++;
    Eigen::MatrixXd H = po.ne.fullH();
    Eigen::VectorXd b = po.ne.b;
    if (po.ne.pixels == 0 || !H.allFinite() || !b.allFinite()) break;
    if (prior_w.size() == 0) {
      prior_w = Eigen::VectorXd::Zero(n);
      auto classMean = [&](int from, int count) {
        double sum = 0;
        int c = 0;
        for (int k = from; k < from + count; ++k)
          if (H(k, k) > 0) sum += H(k, k), ++c;
        return c ? sum / c : 0.0;
      };
      if (model_.palm_rotation_free) prior_w.segment<3>(model_.rotationOffset()).setConstant(cfg_.temporal_prior * classMean(model_.rotationOffset(), 3));
      if (model_.palm_translation_free) prior_w.segment<3>(model_.translationOffset()).setConstant(cfg_.temporal_prior * classMean(model_.translationOffset(), 3));
      const int nj = static_cast<int>(model_.joints.size());
      prior_w.segment(jo, nj).setConstant(cfg_.temporal_prior * classMean(jo, nj));
      for (size_t c = 0; c < coupling_w.size(); ++c)
        coupling_w[c] = cfg_.coupling_prior * classMean(jo, nj) * std::pow(0.1 / model_.couplings[c].sigma_rad, 2);
      if (!obs.empty()) {
        // Per DOF class (palm rotation, palm translation, joints): the keypoint
        // term's curvature is at most keypoint_weight times the image's in
        // every class (the most constraining class sets the scale).
        const Eigen::VectorXd kd = keypointCurvatureDiagonal(model_, level_cams_[level], s, obs, n);
        auto kpMean = [&](int from, int count) {
          double sum = 0;
          int c = 0;
          for (int k = from; k < from + count; ++k)
            if (H(k, k) > 0 && kd[k] > 0) sum += kd[k], ++c;
          return c ? sum / c : 0.0;
        };
        double ratio = -1;
        auto consider = [&](int from, int count) {
          const double kc = kpMean(from, count), ic = classMean(from, count);
          if (kc > 0 && ic > 0) ratio = ratio < 0 ? ic / kc : std::min(ratio, ic / kc);
        };
        if (model_.palm_rotation_free) consider(model_.rotationOffset(), 3);
        if (model_.palm_translation_free) consider(model_.translationOffset(), 3);
        consider(jo, static_cast<int>(model_.joints.size()));
        kp_scale = ratio > 0 ? cfg_.keypoint_weight * ratio : 0;
        if (level == 0) kp_scale0_ = kp_scale;
      }
    }
    const double E_now = po.ne.E + priorEnergy(s);
    if (final_pass) at_s = std::move(po);
    {
      Eigen::VectorXd d = stateDifference(model_, prior_state_, s);
      H.diagonal() += prior_w;
      b += (prior_w.array() * d.array()).matrix();
      if (kp_scale > 0) addKeypointTerm(model_, level_cams_[level], s, obs, kp_delta, kp_scale, H, b);
      for (size_t c = 0; c < coupling_w.size(); ++c) {
        const JointCoupling& jc = model_.couplings[c];
        const int a = jo + jc.joint, f = jo + jc.follows;
        const double r = couplingResidual(s, c), w = coupling_w[c];
        // r = q_a - ratio q_f: gradient w r (1, -ratio), curvature w (1, -ratio)(1, -ratio)^T.
        b[a] += w * r;
        b[f] -= w * jc.ratio * r;
        H(a, a) += w;
        H(f, f) += w * jc.ratio * jc.ratio;
        H(a, f) -= w * jc.ratio;
        H(f, a) -= w * jc.ratio;
      }
    }
    // Joint limits: a joint at a limit that the gradient pushes further out is
    // held (active set); the step of the others is then clamped by applyUpdate.
    std::vector<bool> fixed(n, false);
    for (size_t k = 0; k < model_.joints.size(); ++k) {
      const Joint& J = model_.joints[k];
      const double v = s.joints_rad[k];
      const double g = b[jo + k];
      if ((v <= J.min_rad + 1e-9 && g > 0) || (v >= J.max_rad - 1e-9 && g < 0)) fixed[jo + k] = true;
    }
    // DOFs the image does not see (no pixels of theirs) stay put.
    for (int k = 0; k < n; ++k)
      if (H(k, k) <= 1e-12) fixed[k] = true;
    for (int k = 0; k < n; ++k)
      if (fixed[k]) {
        H.row(k).setZero();
        H.col(k).setZero();
        H(k, k) = 1;
        b[k] = 0;
      }
    const Eigen::VectorXd diag = H.diagonal().cwiseMax(1e-9);
    auto scaledNorm = [&](const Eigen::VectorXd& d) { return (d.array() * diag.array().sqrt()).matrix().norm() / std::sqrt(std::max(1.0, diag.sum())); };
    HandState next = s;
    bool stop = false;
    if (cfg_.optimizer == Optimizer::GradientDescent) {
      // The report's Eq. 12, one step size for every DOF after scaling each by
      // its own curvature (mm and radians differ by orders of magnitude).
      Eigen::VectorXd d = -cfg_.gd_step * (b.array() / diag.array()).matrix();
      next = applyUpdate(model_, s, d);
      stop = scaledNorm(d) < cfg_.convergence;
    } else if (cfg_.optimizer == Optimizer::GaussNewton) {
      Eigen::MatrixXd A = H;
      A.diagonal() += 1e-6 * diag;
      Eigen::VectorXd d = -A.ldlt().solve(b);
      if (!d.allFinite()) break;
      next = applyUpdate(model_, s, d);
      stop = scaledNorm(d) < cfg_.convergence;
    } else {
      bool accepted = false;
      for (int tries = 0; tries < 5 && !accepted; ++tries) {
        Eigen::MatrixXd A = H;
        A.diagonal() += lambda * diag;
        Eigen::VectorXd d = -A.ldlt().solve(b);
        if (!d.allFinite()) {
          lambda *= 10;
          continue;
        }
        HandState trial = applyUpdate(model_, s, d);
        auto t2 = Clock::now();
        auto tw = computeWarps(model_, level_cams_[level], trial, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
        // The last iteration needs E alone; earlier ones take the full pass.
        const bool last = it + 1 >= iterations;
        std::optional<PassOutput> full;
        double E_trial;
        if (last && !final_pass) {
          E_trial = passEnergy(passInput(tw, level, order, trial));
        } else if (last) {
          // E and the segmentation: the frame's final evaluation if accepted.
          full = runPass(passInput(tw, level, order, trial), false);
          E_trial = full->ne.E;
        } else {
          full = runPass(passInput(tw, level, order, trial), true);
          E_trial = full->ne.E;
        }
        out.passes++;
        out.timings.pass_ms += msSince(t2);
        if (E_trial + priorEnergy(trial) < E_now) {
          next = trial;
          accepted = true;
          if (full && last) {
            at_s = std::move(full);
          } else if (full) {
            linearised = std::move(full);
            at_s.reset();
          }
          lambda = std::max(lambda / 3, 1e-6);
          stop = scaledNorm(d) < cfg_.convergence;
        } else {
          lambda *= 5;
        }
      }
      if (!accepted) stop = true;
    }
    out.timings.solve_ms += msSince(t1);
    if (!next.allFinite()) break;
    if (cfg_.optimizer != Optimizer::LevenbergMarquardt) at_s.reset();  // s moved without a pass
    s = next;
    if (stop) break;
  }
  if (final_pass) {
    if (linearised) {
      *final_pass = std::move(*linearised);
    } else if (at_s) {
      *final_pass = std::move(*at_s);
    } else {
      auto t0 = Clock::now();
      auto warps = computeWarps(model_, level_cams_[level], s, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
      *final_pass = runPass(passInput(warps, level, order, s), false);
      out.passes++;
      out.timings.pass_ms += msSince(t0);
    }
  }
  return s;
}

TrackOutput Tracker::track(const cv::Mat& image) {
  auto t_start = Clock::now();
  TrackOutput out;
  if (!initialised()) throw InputError("tracker: no templates (initialise first)");
  const int n = model_.numDofs();
  kp_scale0_ = 0;
  // Constant-velocity prediction from the last two good states.
  Eigen::VectorXd velocity = Eigen::VectorXd::Zero(n);
  HandState start = lost_ ? last_good_ : state_;
  if (cfg_.predict && have_prev_ && !lost_) {
    velocity = stateDifference(model_, prev_state_, state_);
    start = applyUpdate(model_, state_, cfg_.predict_damping * velocity);
  }
  // This frame's finger re-search: one chain in turn, its hypotheses at the
  // predicted state (the filtered region covers them too).
  const bool searching = cfg_.finger_search && !search_chains_.empty() && !lost_;
  const int chain = searching ? searchChain() : -1;
  // While lost, two starts: the last good state (re-acquisition where the
  // hand was) and the state the lost frames followed (the hand may still be
  // there, its look changed: a turn, shading, blur).
  const bool following = cfg_.follow_when_lost && lost_ && have_follow_;
  auto t0 = Clock::now();
  filterFrame(image, start,
              searching ? fingerHypotheses(start, chain)
                        : (following ? std::vector<HandState>{follow_} : std::vector<HandState>{}));
  out.timings.filter_ms = msSince(t0);
  t0 = Clock::now();
  out.order = frameOrder(start, velocity, out);
  out.timings.order_ms = msSince(t0);
  prev_order_ = out.order;

  prior_state_ = start;
  HandState s = start;
  const int levels = static_cast<int>(log_.size());
  // The level-0 solve also gives the final evaluation: residual,
  // segmentation, confidence at s.
  auto solvePyramid = [&](HandState x, const std::vector<int>& order, PassOutput* final_pass) {
    for (int l = levels - 1; l >= 0; --l)
      x = solveLevel(l, x, l == 0 ? cfg_.iterations : cfg_.coarse_iterations, order, out, l == 0 ? final_pass : nullptr);
    return x;
  };
  PassOutput fin;
  s = solvePyramid(s, out.order, &fin);
  if (following) {
    // The followed start, under its own order; kept if it matches the image better.
    const std::vector<int> fo = orderFor(follow_, Eigen::VectorXd::Zero(n));
    prior_state_ = follow_;
    PassOutput ff;
    const HandState f = solvePyramid(follow_, fo, &ff);
    prior_state_ = start;
    if (f.allFinite() && ff.seg.confidence() > fin.seg.confidence()) {
      s = f;
      fin = std::move(ff);
      out.order = fo;
    }
  }
  auto warps = computeWarps(model_, level_cams_[0], s, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
  bool researched = false;
  // The keypoint evidence's energy at level 0 (0 without evidence): the
  // re-search compares hypotheses by the image and the evidence together, so
  // a finger is bent or straightened only where the detector agrees (or the
  // image alone wins by more than the evidence costs).
  const std::vector<KeypointObservation> obs_l0 = levelObs(0);
  const double kp_delta0 = cfg_.keypoint_huber_px * static_cast<double>(work_camera_.width) / camera_.width;
  auto evidenceEnergy = [&](const HandState& x) {
    return kp_scale0_ > 0 && !obs_l0.empty() ? kp_scale0_ * keypointEnergy(model_, level_cams_[0], x, obs_l0, kp_delta0)
                                             : 0.0;
  };
  // One hypothesis h0 against the current solution s (error `best`, data +
  // evidence): its error is estimated (changedRegion: only the pixels the
  // move touches are recomputed where that is the smaller part), and where it
  // is at most finger_search_slack above `best` it is refined at level 0 and
  // kept if it then wins. Each hypothesis under its own visibility order: a
  // finger opened from behind its neighbour is in front of it.
  // The gate of the finger re-search on the evidence (search_gate_px), in
  // level-0 work pixels: the chain's keypoints at h no farther from the
  // detector's than at s, give or take the margin.
  int gate_rejections = 0;
  const double gate0 = cfg_.search_gate_px * static_cast<double>(work_camera_.width) / camera_.width;
  auto evidenceRejects = [&](const HandState& h, const std::vector<int>* links) {
    if (!links || cfg_.search_gate_px < 0 || obs_l0.empty()) return false;
    const double dh = meanKeypointDistance(model_, level_cams_[0], h, obs_l0, *links);
    const double ds = meanKeypointDistance(model_, level_cams_[0], s, obs_l0, *links);
    return dh >= 0 && ds >= 0 && dh > ds + gate0;
  };
  auto tryHypothesis = [&](const HandState& h0, double& best, const std::vector<int>* gate_links = nullptr) {
    auto t2 = Clock::now();
    const std::vector<int> ho = orderFor(h0, Eigen::VectorXd::Zero(n));
    auto hw = computeWarps(model_, level_cams_[0], h0, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
    const PassInput hin = passInput(hw, 0, ho, h0);
    const PassInput sin = passInput(warps, 0, out.order, s);
    const cv::Rect region = changedRegion(sin, hin) & sin.roi;
    const double kp_s = evidenceEnergy(s);
    double e0 = best - kp_s;
    if (2 * double(region.area()) < double(sin.roi.area())) {
      if (!region.empty()) {
        PassInput a = sin, b = hin;
        a.roi = b.roi = region;
        e0 = best - kp_s + passEnergy(b) - passEnergy(a);
        out.passes += 2;
      }
    } else {
      e0 = passEnergy(hin);
      out.passes++;
    }
    e0 += evidenceEnergy(h0);
    out.timings.pass_ms += msSince(t2);
    if (!(e0 < best * (1 + cfg_.finger_search_slack))) return false;
    // Refined without the pull of the temporal prior back to the prediction.
    prior_state_ = h0;
    PassOutput hf;
    const HandState h = solveLevel(0, h0, cfg_.finger_search_iterations, ho, out, &hf);
    prior_state_ = start;
    auto rw = computeWarps(model_, level_cams_[0], h, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_);
    const double h_total = hf.ne.E + evidenceEnergy(h);
    if (!(h.allFinite() && h_total < best)) return false;
    if (evidenceRejects(h, gate_links)) {
      ++gate_rejections;
      return false;
    }
    best = h_total;
    s = h;
    warps = std::move(rw);
    fin = std::move(hf);
    out.order = ho;
    return true;
  };
  if (searching && s.allFinite()) {
    // The finger re-search: a hypothesis whose (data + evidence) error beats
    // the solved state's is refined at level 0 and kept if it still wins.
    double best = fin.ne.E + evidenceEnergy(s);
    for (const HandState& h0 : fingerHypotheses(s, chain))
      researched = tryHypothesis(h0, best, &search_chain_links_[chain]) || researched;
    if (researched) {
      std::string e = "finger re-search: " + model_.links[model_.joints[search_chains_[chain][0]].link].chain +
                      " moved to a lower error";
      out.events.push_back(e);
    }
    if (gate_rejections > 0)
      out.events.push_back("finger re-search: a lower-error hypothesis refused, the detector's keypoints against it");
  }
  // Hypotheses from outside (setHypotheses: the detector's fit, per finger):
  // proposed, and taken only where the templates agree (a lower error).
  bool proposed_taken = false;
  if (proposal_ && s.allFinite()) {
    // A proposed whole state: itself, and the solved state with one finger
    // (all its joints) from it, for every finger.
    hypotheses_.push_back(*proposal_);
    for (const auto& links : search_chain_links_) {
      HandState h = s;
      for (size_t k = 0; k < model_.joints.size(); ++k)
        if (std::find(links.begin(), links.end(), model_.joints[k].link) != links.end())
          h.joints_rad[k] = proposal_->joints_rad[k];
      hypotheses_.push_back(h);
    }
  }
  proposal_.reset();
  if (!hypotheses_.empty() && s.allFinite()) {
    double best = fin.ne.E + evidenceEnergy(s);
    for (const HandState& h0 : hypotheses_)
      if (h0.allFinite()) proposed_taken = tryHypothesis(h0, best) || proposed_taken;
    if (proposed_taken) out.events.push_back("a proposed state (detector) moved to a lower error");
  }
  hypotheses_.clear();
  out.seg = fin.seg;
  last_seg_ = fin.seg;
  out.residual = fin.ne.pixels ? std::sqrt(2 * fin.ne.E / double(fin.ne.pixels)) : 0;
  out.confidence = fin.seg.confidence();
  double area = 0, vis = 0;
  for (size_t j = 0; j < fin.seg.area.size(); ++j) area += fin.seg.area[j], vis += fin.seg.visible[j];
  const double vis_frac = area > 0 ? vis / area : 0;
  bool report_follow = false;
  const bool bad = !s.allFinite() || area < 20 || vis_frac < cfg_.lost_visible_fraction ||
                   out.confidence < (lost_ ? cfg_.regain_confidence : cfg_.lost_confidence);
  if (bad) {
    // Lost: hold the last good state; the next frames start from it (re-acquisition).
    if (!lost_) out.events.push_back("lost");
    lost_ = true;
    out.lost = true;
    state_ = last_good_;
    have_prev_ = false;
    if (vis_) vis_->reset();  // the tie-breaks of a lost track mean nothing
    // The next frame also starts from this frame's fit (have_follow_). The
    // output of a lost frame is that fit (flagged lost) where the image still
    // supports it somewhat, else the held state, not a guess from pixels
    // without the hand.
    have_follow_ = s.allFinite() && area >= 20;
    follow_ = have_follow_ ? s : last_good_;
    report_follow = cfg_.follow_when_lost && have_follow_ && out.confidence >= cfg_.follow_min_confidence;
  } else {
    if (lost_) out.events.push_back("regained");
    if (cfg_.template_views) maybeAddViews(s, out);
    lost_ = false;
    have_follow_ = false;
    prev_state_ = state_;
    have_prev_ = true;
    state_ = s;
    last_good_ = s;
    // A re-searched finger jumped: no velocity from the jump.
    if (researched)
      for (int j : search_chains_[chain]) prev_state_.joints_rad[j] = state_.joints_rad[j];
    if (proposed_taken) prev_state_ = state_;  // a proposed state jumped: no velocity from it
  }
  out.state = out.lost && report_follow ? follow_ : state_;
  // Keypoint visibility: occluded when a link other than its own (or a
  // neighbour along its chain) is on top at its pixel.
  const Pose pose = forwardKinematics(model_, out.state);
  auto wfin = out.lost ? computeWarps(model_, level_cams_[0], out.state, cfg_.deformation, cfg_.pass_config.ramp_px, &plane_z_) : warps;
  for (const auto& name : model_.keypointNames()) {
    auto [link, p] = model_.keypoint(name);
    Eigen::Vector3d pc = pose.camera_T_link[link] * p;
    bool visible = false;
    if (pc.z() > 1) {
      Eigen::Vector2d w = pinhole_.project(pc);
      int top = topLinkAt(wfin, out.order, w, cfg_.pass_config.ramp_px);
      visible = top < 0 || top == link || model_.links[top].parent == link || model_.links[link].parent == top;
    }
    out.keypoint_visible.push_back(visible);
  }
  last_kp_visible_ = out.keypoint_visible;
  if (!obs0_.empty()) {
    // Agreement with the evidence at the output state, in frame pixels.
    const double to_frame = static_cast<double>(camera_.width) / work_camera_.width;
    std::vector<double> d;
    for (const auto& o : obs0_) {
      const Eigen::Vector3d p = pose.camera_T_link[o.link] * o.p_link;
      if (p.z() > 1) d.push_back((pinhole_.project(p) - o.px).norm() * to_frame);
    }
    out.evidence_keypoints = static_cast<int>(obs0_.size());
    if (!d.empty()) {
      std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
      out.evidence_px = d[d.size() / 2];
    }
    obs0_.clear();  // one frame's evidence
  }
  out.timings.total_ms = msSince(t_start);
  return out;
}

void Tracker::maybeAddViews(const HandState& s, const TrackOutput& out) {
  if (out.confidence < cfg_.view_min_confidence) return;
  const Pose pose = forwardKinematics(model_, s);
  std::vector<bool> add(model_.links.size(), false);
  bool any = false;
  const double cos_step = std::cos(cfg_.view_step_deg * M_PI / 180.0);
  for (size_t j = 0; j < model_.links.size(); ++j) {
    const auto& views = templates_.levels[0].views[j];
    if (views.empty() || static_cast<int>(views.size()) >= cfg_.max_views) continue;
    const double area = out.seg.area[j];
    if (area < 30 || out.seg.visible[j] < cfg_.view_min_visible * area) continue;
    Eigen::Vector3d dir = pose.camera_T_link[j].linear().transpose() * pose.camera_T_link[j].translation().normalized();
    double best = -2;
    for (const auto& v : views) best = std::max(best, v.view_dir_link.normalized().dot(dir));
    if (best < cos_step) add[j] = any = true;
  }
  if (!any) return;
  // The filtered frame is still the current one; its roi covers the hand.
  for (size_t l = 0; l < log_.size(); ++l)
    captureLevel(model_, level_cams_[l], s, cfg_.deformation, log_[l], out.order, cfg_.pass_config.ramp_px,
                 cfg_.capture, templates_.levels[l], &add, &plane_z_);
}

FrameRecord Tracker::record(const TrackOutput& out, int64_t frame, double t_s) const {
  FrameRecord r;
  r.frame = frame;
  r.t = t_s;
  r.state = stateToNamed(model_, out.state);
  const Pose pose = forwardKinematics(model_, out.state);
  auto names = model_.keypointNames();
  auto kp = keypoints3d(model_, pose);
  for (size_t k = 0; k < names.size(); ++k) {
    r.keypoints3d.emplace_back(names[k], kp[k]);
    Eigen::Vector2d px = kp[k].z() > 1 ? camera_.project(kp[k]) : Eigen::Vector2d(-1, -1);
    if (!px.allFinite()) px = Eigen::Vector2d(-1, -1);
    r.keypoints2d.emplace_back(names[k], px);
    r.keypoints_visible.emplace_back(names[k], k < out.keypoint_visible.size() && out.keypoint_visible[k]);
  }
  r.residual = std::isfinite(out.residual) ? out.residual : 0;
  for (int j : out.order) r.visibility_order.push_back(model_.links[j].name);
  r.iterations = out.iterations;
  r.ms = out.timings.total_ms;
  r.lost = out.lost;
  for (size_t j = 0; j < model_.links.size(); ++j) {
    LinkVisibility lv;
    const double a = j < out.seg.area.size() ? out.seg.area[j] : 0;
    lv.visible = a > 0 ? std::clamp(out.seg.visible[j] / a, 0.0, 1.0) : 0.0;
    if (a > 0)
      for (const auto& [k, hidden] : out.seg.occluders[j])
        if (hidden > 0.01 * a) lv.occluded_by.push_back(model_.links[k].name);
    if (j < out.seg.link_ii.size() && out.seg.visible[j] >= 20) lv.match = out.seg.linkConfidence(static_cast<int>(j));
    r.links.emplace_back(model_.links[j].name, lv);
  }
  r.extra["confidence"] = out.confidence;
  if (out.evidence_keypoints > 0) {
    r.extra["evidence_keypoints"] = out.evidence_keypoints;
    if (out.evidence_px >= 0) r.extra["evidence_px"] = out.evidence_px;
  }
  r.extra["filter_ms"] = out.timings.filter_ms;
  r.extra["pass_ms"] = out.timings.pass_ms;
  r.extra["solve_ms"] = out.timings.solve_ms;
  r.events = out.events;
  return r;
}

}  // namespace digiteyes
