#include "core/session/live_session.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>

#include <opencv2/imgcodecs.hpp>

#include "core/align_refine.hpp"
#include "core/detect/detection_fit.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/error.hpp"
#include "core/ik.hpp"
#include "core/init.hpp"
#include "core/kinematics.hpp"
#include "core/tracker.hpp"

namespace digiteyes::session {

void CommandQueue::push(LiveCommand c) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    queue_.push_back(std::move(c));
  }
  cv_.notify_one();
}

std::vector<LiveCommand> CommandQueue::takeAll() {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<LiveCommand> out(std::make_move_iterator(queue_.begin()),
                               std::make_move_iterator(queue_.end()));
  queue_.clear();
  return out;
}

void CommandQueue::waitFor(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait_for(lock, timeout, [&] { return !queue_.empty(); });
}

const char* livePhaseName(LivePhase p) { return p == LivePhase::kInit ? "init" : "track"; }

std::string stateJson(const HandModel& model, const HandState& s) {
  std::string j = "{\"state\": {";
  bool first = true;
  for (const auto& [name, v] : stateToNamed(model, s)) {
    char buf[96];
    // 17 digits: the file gives back the same doubles (replays are exact).
    std::snprintf(buf, sizeof buf, "%s\"%s\": %.17g", first ? "" : ", ", name.c_str(),
                  std::isfinite(v) ? v : 0.0);
    j += buf;
    first = false;
  }
  return j + "}}\n";
}

LiveSession::LiveSession(LiveSessionConfig cfg) : cfg_(std::move(cfg)) {
  if (!cfg_.tracker) cfg_.tracker = std::make_shared<const TrackerConfig>();
  // Made here, on main, before the tracker thread starts (a missing network
  // file is an error before the window opens); used on the tracker thread only.
  if (cfg_.detector) {
    detector_ = std::make_unique<detect::HandDetector>(cfg_.detector_config);
    evidence_.prepare(cfg_.detect_every, cfg_.detector_wait_ms,
                      cfg_.evidence_config.value_or(cfg_.detector_config));
  }
}
LiveSession::~LiveSession() = default;

std::vector<std::string> LiveSession::notices() const {
  std::lock_guard<std::mutex> lock(notices_mutex_);
  return notices_;
}

void LiveSession::setUp(const Frame& frame) {
  if (frame.image.empty())
    throw InputError("the first frame is unreadable" +
                     (frame.note.empty() ? std::string() : " (" + frame.note + ")"));
  const int w = frame.image.cols, h = frame.image.rows;
  HandModel model = loadModelForHand(cfg_.model_path, cfg_.hand);
  std::vector<std::string> notes;
  if (!cfg_.camera_path.empty()) {
    Camera c = loadCamera(cfg_.camera_path);
    if (c.width != w || c.height != h) {
      // Same aspect: the calibration scales; otherwise it belongs to another mode.
      if (std::abs(double(c.width) * h - double(c.height) * w) > 0.01 * w * h)
        throw InputError(cfg_.camera_path + ": calibrated for " + std::to_string(c.width) + "x" +
                         std::to_string(c.height) + " but the source delivers " +
                         std::to_string(w) + "x" + std::to_string(h));
      c = c.scaled(double(w) / c.width);
      notes.push_back("camera: " + cfg_.camera_path + " scaled to " + std::to_string(w) + "x" +
                      std::to_string(h));
    }
    camera_ = c;
  } else if (cfg_.camera && cfg_.camera->width == w && cfg_.camera->height == h) {
    camera_ = *cfg_.camera;
  } else {
    camera_ = cameraFromOptions("", cfg_.fov_deg, w, h);
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "no calibration: a %.0f deg field of view is assumed (--camera FILE)",
                  cfg_.fov_deg);
    notes.push_back(buf);
  }
  loaded_side_ = model.side;
  HandState start = HandState::rest(model);
  if (!cfg_.init_path.empty()) {
    const InitSpec spec = loadInit(cfg_.init_path);
    IkResult r = startFromInit(model, camera_, spec, cfg_.hand.empty() && !spec.hasState(), {}, cfg_.init_path);
    model = r.model;
    start = r.state;
  }
  model_ = std::make_shared<const HandModel>(std::move(model));
  set_up_ = true;
  align_at_start_ = cfg_.detector && cfg_.init_path.empty();
  out_ = openLineSinks(cfg_.out, cfg_.open_out);  // nullptr without --out
  {
    std::lock_guard<std::mutex> lock(notices_mutex_);
    notices_ = notes;
  }
  pose_ = start;
  frozen_ = !cfg_.live_source;  // a live camera settles first (auto exposure), then freezes
  settle_pending_ = cfg_.live_source;
  first_frame_time_ = std::chrono::steady_clock::now();
  frozen_image_ = frame.image.clone();
  frozen_index_ = frame.index;
  frozen_t_s_ = frame.t_ns * 1e-9;
  writeInitLine("start");
}

FrameRecord LiveSession::poseRecord(const HandState& s, int64_t index, double t_s) const {
  // Tracker::record's fields for a pose alone (nothing is segmented before
  // tracking, and the tracker is made at the first capture).
  FrameRecord r;
  r.frame = index;
  r.t = t_s;
  r.state = stateToNamed(*model_, s);
  const auto names = model_->keypointNames();
  const auto kp = keypoints3d(*model_, forwardKinematics(*model_, s));
  for (size_t k = 0; k < names.size(); ++k) {
    r.keypoints3d.emplace_back(names[k], kp[k]);
    Eigen::Vector2d px = kp[k].z() > 1 ? camera_.project(kp[k]) : Eigen::Vector2d(-1, -1);
    if (!px.allFinite()) px = Eigen::Vector2d(-1, -1);
    r.keypoints2d.emplace_back(names[k], px);
  }
  return r;
}

void LiveSession::writeInitLine(const std::string& event) {
  if (!out_ || !set_up_) return;
  FrameRecord rec = poseRecord(pose_, frozen_index_, frozen_t_s_);
  rec.phase = "init";
  if (!event.empty()) rec.events.push_back(event);
  out_->write(rec);
}

detect::HandDetector* LiveSession::detector() {
  return guided_ ? guided_->detector() : detector_.get();
}

void LiveSession::publishAlign(const std::string& message) {
  align_.message = message;
  align_.model = model_;
  auto a = std::make_shared<const AlignAnswer>(align_);
  std::lock_guard<std::mutex> lock(align_mutex_);
  align_published_ = std::move(a);
}

std::shared_ptr<const AlignAnswer> LiveSession::alignAnswer() const {
  std::lock_guard<std::mutex> lock(align_mutex_);
  return align_published_;
}

void LiveSession::autoAlign(bool at_start) {
  ++align_.attempts;
  align_.ok = false;
  align_.frame = frozen_index_;
  // One HUD line each (a 640-pixel window holds about 85 characters).
  const std::string what = at_start ? "auto-align (start): " : "auto-align: ";
  detect::HandDetector* det = detector();
  if (!det) return publishAlign(what + "the hand detector is off (--detector off)");
  if (frozen_image_.empty()) return publishAlign(what + "no frame to align to yet");
  if (!frozen_) {
    // The frame aligned to stays on screen (as p would freeze it). A frozen
    // file source keeps holding the next frame (hold_armed_), so none is lost.
    frozen_ = true;
    hold_armed_ = false;
    settle_pending_ = false;
  }
  // The palm detector on this frame, whatever the detector saw before (a crop
  // from an earlier frame's landmarks would make the answer depend on history).
  det->reset();
  const detect::HandDetection d = det->detect(frozen_image_);
  const std::string why = detect::unusableReason(d, frozen_image_.cols, frozen_image_.rows);
  if (!why.empty())
    return publishAlign(what + why +
                        (at_start ? "; align by hand or press a" : "; the pose is unchanged"));
  if (const std::string doubt = detect::doubtfulStart(d, cfg_.guide.start_presence); !doubt.empty())
    return publishAlign(what + doubt + (at_start ? "; align by hand or press a" : "; the pose is unchanged"));
  // The side from the detector's handedness unless --hand said it, or
  // tracking has started (the tracker's model is then fixed).
  const bool keep_side = !cfg_.hand.empty() || guided_ != nullptr;
  HandModel m = detect::modelForDetection(*model_, d, keep_side);
  IkResult fit = detect::fitDetection(m, camera_, d);
  if (!m.palm_rotation_free && m.side == model_->side) {
    // The tracker holds this model's palm rotation: the one shown (the user's,
    // or --init's) is kept when the fit from it is the better one.
    IkResult from_shown = detect::fitDetection(m, camera_, d, &pose_);
    if (from_shown.ok && from_shown.state.allFinite() && (!fit.ok || from_shown.rms < fit.rms))
      fit = std::move(from_shown);
  }
  if (!fit.ok || !fit.state.allFinite())
    return publishAlign(what + "the model does not fit the detected keypoints; pose unchanged");
  if (const std::string refused = detect::fitRefusal(d, fit.rms, cfg_.guide.max_fit_share); !refused.empty())
    return publishAlign(what + refused + "; pose unchanged");
  const bool mirrored = m.side != model_->side;
  if (mirrored) model_ = std::make_shared<const HandModel>(std::move(m));
  pose_ = fit.state;
  align_.pose = pose_;
  ++align_.aligns;
  align_.ok = true;
  writeInitLine(at_start ? "auto-align-start" : "auto-align");
  char buf[240];
  std::snprintf(buf, sizeof buf, "auto-aligned%s: %s hand%s, presence %.2f, fit %.1f px%s",
                at_start ? " (start)" : "", model_->side == Side::Left ? "left" : "right",
                mirrored ? " (model mirrored)" : "", d.presence, fit.rms,
                mirrored ? "" : "; drag to correct");
  publishAlign(buf);
}

HandState LiveSession::asInitFile(const HandState& s) const {
  return stateFromNamed(*model_, parseInit(stateJson(*model_, s), "capture").state, HandState::rest(*model_),
                        "capture");
}

void LiveSession::capture(const cv::Mat& image, int64_t index, double t_s, const HandState& s,
                          bool detector_pose) {
  if (!guided_) {
    // The model is final now: auto-alignment mirrors it only before tracking.
    TrackerConfig tcfg = *cfg_.tracker;
    if (cfg_.configure) cfg_.configure(tcfg, *model_);
    detect::GuideConfig guide = cfg_.guide;
    guide.keep_side = true;  // re-acquisition never mirrors the model the ui shows
    guide.detect_every = 0;  // per-frame evidence comes from evidence_ (the detector thread)
    guided_ = std::make_unique<detect::GuidedTracker>(*model_, camera_, std::move(tcfg),
                                                      std::move(detector_), guide);
  }
  guided_->start(image, s, detector_pose);
  templates_ = std::make_shared<const TemplateSet>(guided_->tracker().templates());
  ++captures_;
  if (capture_start_ns_ < 0) capture_start_ns_ = steadyNowNs();
  if (!cfg_.record_dir.empty() && captures_ == 1) {
    std::filesystem::create_directories(cfg_.record_dir);
    saveCamera(camera_, cfg_.record_dir + "/camera.yaml");
    std::ofstream f(cfg_.record_dir + "/init.json");
    f << stateJson(*model_, s);
    if (!f) throw InputError(cfg_.record_dir + "/init.json: cannot write");
    record_out_ = std::make_unique<JsonLinesWriter>(cfg_.record_dir + "/live.jsonl");
    if (model_->side != loaded_side_) {
      const char* side = model_->side == Side::Left ? "left" : "right";
      std::cerr << "digiteyes: --record: the model was mirrored to the " << side
                << " hand found; replay with --hand " << side << "\n";
    }
  }
  // Like `track`: the capture frame is the first frame tracked.
  TrackOutput out = trackFrame(image, index, static_cast<int64_t>(std::llround(t_s * 1e9)));
  countTracked(out.lost);
  FrameRecord rec = guided_->record(out, index, t_s);  // with the detector's view (detector_agrees, presence)
  rec.phase = "track";
  rec.events.insert(rec.events.begin(), "capture");
  if (out_) out_->write(rec);
  recordFrame(image, rec);
}

void LiveSession::recordFrame(const cv::Mat& image, const FrameRecord& rec_in) {
  if (!record_out_ || image.empty()) return;
  char name[64];
  std::snprintf(name, sizeof name, "/%06lld.png", static_cast<long long>(recorded_));
  const std::string path = cfg_.record_dir + name;
  bool written = false;
  try {
    written = cv::imwrite(path, image, {cv::IMWRITE_PNG_COMPRESSION, 1});
  } catch (const cv::Exception&) {
    written = false;
  }
  // Ends the run (the view stops at once and says why): a recording with a
  // hole would not replay.
  if (!written) throw InputError("--record: " + path + ": cannot write the frame; recording stopped");
  FrameRecord rec = rec_in;
  rec.extra["source_frame"] = double(rec.frame);
  rec.frame = recorded_;
  record_out_->write(rec);
  ++recorded_;
}

void LiveSession::apply(const LiveCommand& c, const Frame& frame) {
  ++commands_applied_;
  const bool have_frame = !frame.skipped && !frame.image.empty();
  switch (c.type) {
    case LiveCommand::Type::kSetPose:
      pose_ = c.state;
      if (phase_ == LivePhase::kInit) writeInitLine("");
      break;
    case LiveCommand::Type::kCapture: {
      if (phase_ != LivePhase::kInit) break;
      // Through the init file's form and back: the pose captured is then bit
      // for bit the one `track --init DIR/init.json` reads from the recording.
      pose_ = asInitFile(c.state);
      // The detector's alignment taken as it was (no drag since): a start from the
      // detector, as `track --init detect` (its keypoints are then evidence).
      bool detector_pose = align_.ok && align_.pose.joints_rad.size() == pose_.joints_rad.size();
      if (detector_pose)
        detector_pose = stateDifference(*model_, align_.pose, pose_).cwiseAbs().maxCoeff() < 1e-6;
      refine_message_.clear();
      refine_accepted_ = false;
      std::vector<std::string> events = {"capture"};
      std::map<std::string, double> figures;
      if (cfg_.refine && (!detector_pose || cfg_.refine_detector_pose)) {
        // The pose given is rough: snapped onto the hand in this frame before
        // the templates are taken from it (core/align_refine).
        RefineResult r;
        try {
          r = refineAlignment(*model_, camera_, frozen_image_, pose_);
        } catch (const InputError& e) {
          r.state = r.candidate = pose_;
          r.report.reason = e.what();
        }
        refine_message_ = r.report.summary();
        refine_accepted_ = r.report.accepted || r.report.already_aligned;
        events.push_back(r.report.accepted ? "refine" : "refine-refused");
        figures = {{"refine_moved_px", r.report.moved_px},
                   {"refine_rotated_deg", r.report.rotated_deg},
                   {"refine_scale", r.report.scale},
                   {"refine_max_keypoint_px", r.report.max_keypoint_px},
                   {"refine_score_before", r.report.score_before},
                   {"refine_score_after", r.report.score_after},
                   {"refine_contrast", r.report.contrast},
                   {"refine_ms", r.report.ms}};
        if (r.report.accepted) pose_ = asInitFile(r.state);
        std::cerr << "digiteyes: capture: " << refine_message_ << "\n";
      }
      if (out_) {
        FrameRecord rec = poseRecord(pose_, frozen_index_, frozen_t_s_);
        rec.phase = "init";
        rec.events = events;
        for (const auto& [k, v] : figures) rec.extra[k] = v;
        out_->write(rec);
      }
      phase_ = LivePhase::kTrack;
      frozen_ = false;
      capture(frozen_image_, frozen_index_, frozen_t_s_, pose_, detector_pose);
      break;
    }
    case LiveCommand::Type::kReset:
      phase_ = LivePhase::kInit;
      pose_ = c.state;
      frozen_ = true;
      hold_armed_ = false;
      if (have_frame) {
        frozen_image_ = frame.image.clone();
        frozen_index_ = frame.index;
        frozen_t_s_ = frame.t_ns * 1e-9;
      }
      writeInitLine("reset");
      break;
    case LiveCommand::Type::kFreeze:
      // In initialisation the frame kept is the one on screen when p was pressed.
      frozen_ = true;
      hold_armed_ = false;
      settle_pending_ = false;
      break;
    case LiveCommand::Type::kUnfreeze:
      frozen_ = false;
      settle_pending_ = false;
      break;
    case LiveCommand::Type::kAutoAlign:
      ++align_.commands;
      align_at_start_ = false;
      if (phase_ == LivePhase::kInit) {
        autoAlign(false);
      } else {
        ++align_.attempts;
        align_.ok = false;
        publishAlign("auto-align: only before tracking (r goes back to initialisation)");
      }
      break;
    case LiveCommand::Type::kQuit:
      quit_ = true;
      break;
  }
}

LiveResult LiveSession::resultFor(const TrackOutput* out) const {
  LiveResult r;
  r.phase = phase_;
  r.frozen = frozen_;
  r.model = model_;
  r.camera = camera_;
  r.templates = templates_;
  r.commands_applied = commands_applied_;
  r.captures = captures_;
  r.reacquisitions = guided_ ? guided_->reacquisitions() : 0;
  r.tracked_frames = tracked_;
  r.track_fps = track_fps_;
  r.refine_message = refine_message_;
  r.refine_accepted = refine_accepted_;
  r.state = pose_;
  if (phase_ == LivePhase::kInit) {
    r.shown = frozen_image_;
    r.shown_index = frozen_index_;
  }
  if (out) {
    r.tracked = true;
    r.state = out->state;
    r.lost = out->lost;
    r.residual = out->residual;
    r.confidence = out->confidence;
    r.iterations = out->iterations;
    r.order = out->order;
    r.keypoint_visible = out->keypoint_visible;
    r.tracker_ms = out->timings.total_ms;
    Camera pinhole = camera_;
    pinhole.k1 = pinhole.k2 = pinhole.p1 = pinhole.p2 = pinhole.k3 = 0;
    // The outlines where the tracker has its template planes (on the skin).
    r.warps = computeWarps(
        *model_, pinhole, out->state, cfg_.tracker->deformation, cfg_.tracker->pass_config.ramp_px,
        guided_ && guided_->started() ? &guided_->tracker().planeOffsets() : nullptr);
  }
  return r;
}

double LiveSession::heldMs(int64_t from_ns, int64_t to_ns) const {
  int64_t held = 0;
  for (const auto& [a, b] : held_ns_) held += std::max<int64_t>(0, std::min(b, to_ns) - std::max(a, from_ns));
  return static_cast<double>(held) * 1e-6;
}

double LiveSession::trackingClockS() const {
  if (capture_start_ns_ < 0) return 0;
  // The holds overlapping the tracking only (the first capture is applied
  // while the initialisation's hold is still open).
  const int64_t now = steadyNowNs();
  return static_cast<double>(now - capture_start_ns_) * 1e-9 - heldMs(capture_start_ns_, now) * 1e-3;
}

void LiveSession::countTracked(bool lost) {
  ++tracked_;
  if (lost) ++lost_;
  last_tracked_s_ = trackingClockS();
  // The rate over about the last second of tracking (two frames at least).
  recent_track_s_.push_back(last_tracked_s_);
  while (recent_track_s_.size() > 2 && recent_track_s_.front() < last_tracked_s_ - 1.0)
    recent_track_s_.pop_front();
  const double span = recent_track_s_.back() - recent_track_s_.front();
  if (recent_track_s_.size() >= 2 && span > 0)
    track_fps_ = static_cast<double>(recent_track_s_.size() - 1) / span;
}

std::string LiveSession::summary() const {
  char buf[400];
  std::snprintf(buf, sizeof buf,
                "digiteyes: %lld frames tracked, %lld lost, %lld skipped; %.1f frames/s over %.1f s of "
                "tracking (time held frozen, initialisation included, left out: %.1f s)\n",
                static_cast<long long>(tracked_), static_cast<long long>(lost_),
                static_cast<long long>(skipped_),
                last_tracked_s_ > 0 && tracked_ > 1 ? static_cast<double>(tracked_ - 1) / last_tracked_s_ : 0.0,
                last_tracked_s_, static_cast<double>(held_total_ns_) * 1e-9);
  std::string s = buf;
  if (latency_ms_.count() > 0) {
    std::snprintf(buf, sizeof buf,
                  "digiteyes: latency capture->result over the tracked frames: mean %.2f ms, median %.2f, "
                  "p95 %.2f, max %.2f (%lld frames; time held frozen left out)\n",
                  latency_ms_.mean(), latency_ms_.quantile(0.5), latency_ms_.quantile(0.95), latency_ms_.max(),
                  static_cast<long long>(latency_ms_.count()));
    s += buf;
  }
  return s + outputsReport(out_.get(), nullptr);
}

LiveResult LiveSession::process(const Frame& frame) {
  if (!set_up_) setUp(frame);
  const bool have_frame = !frame.skipped && !frame.image.empty();
  if (frame.skipped && !quit_)
    std::cerr << "digiteyes: warning: frame " << frame.index << " skipped: " << frame.note << "\n";
  for (const auto& c : commands_.takeAll()) apply(c, frame);
  // A frozen file or synth: source holds here until the ui says go (or quits):
  // its next frames wait in the ring, so none is lost. The frame shown when it
  // froze has been published already (hold_armed_). A camera runs on; the view
  // holds. The time held is left out of latencies and rates (heldMs).
  if (!quit_ && frozen_ && hold_armed_ && !cfg_.live_source) {
    const int64_t t0 = steadyNowNs();
    while (!quit_ && frozen_ && hold_armed_) {
      commands_.waitFor(std::chrono::milliseconds(50));
      for (const auto& c : commands_.takeAll()) apply(c, frame);
    }
    const int64_t t1 = steadyNowNs();
    held_ns_.emplace_back(t0, t1);
    held_total_ns_ += t1 - t0;
  }
  LiveResult r = step(frame, have_frame);
  if (frozen_) hold_armed_ = true;
  return r;
}

LiveResult LiveSession::step(const Frame& frame, bool have_frame) {
  if (quit_) return resultFor(nullptr);  // shutting down: the rest passes through untouched
  if (phase_ == LivePhase::kInit) {
    if (settle_pending_) {
      const double age_s =
          std::chrono::duration<double>(std::chrono::steady_clock::now() - *first_frame_time_)
              .count();
      if (age_s >= cfg_.settle_s) {
        settle_pending_ = false;
        frozen_ = true;
        hold_armed_ = false;
      }
    }
    if ((!frozen_ || frozen_image_.empty()) && have_frame) {
      frozen_image_ = frame.image.clone();
      frozen_index_ = frame.index;
      frozen_t_s_ = frame.t_ns * 1e-9;
    }
    if (align_at_start_ && frozen_ && !frozen_image_.empty()) {
      align_at_start_ = false;
      autoAlign(true);
    }
    return resultFor(nullptr);
  }
  if (!have_frame) {
    // An unreadable frame: the line says so and the state is held, as in `track`.
    LiveResult r = resultFor(nullptr);
    auto rec = std::make_shared<FrameRecord>(skippedFrameRecord(guided_->tracker(), frame));
    rec->phase = "track";
    r.record = rec;
    ++skipped_;
    return r;
  }
  TrackOutput out = trackFrame(frame.image, frame.index, frame.t_ns);
  countTracked(out.lost);
  LiveResult r = resultFor(&out);
  auto rec =
      std::make_shared<FrameRecord>(guided_->record(out, frame.index, frame.t_ns * 1e-9));
  rec->phase = "track";
  r.record = rec;
  return r;
}

TrackOutput LiveSession::trackFrame(const cv::Mat& image, int64_t index, int64_t t_ns) {
  TrackOutput out = evidence_.track(*guided_, image, index, t_ns);
  if (guided_->reacquisitions() != reacquisitions_seen_) {
    // Re-acquired from the detector: the templates were captured anew.
    reacquisitions_seen_ = guided_->reacquisitions();
    templates_ = std::make_shared<const TemplateSet>(guided_->tracker().templates());
  }
  return out;
}

void LiveSession::sink(const LiveResult& result, const cv::Mat& image, double latency_ms,
                       uint64_t drops) {
  if (!result.record) return;
  FrameRecord rec = *result.record;
  if (result.tracked) latency_ms_.add(latency_ms);
  rec.extra["latency_ms"] = latency_ms;
  rec.extra["dropped"] = double(drops);
  if (out_) out_->write(rec);
  recordFrame(image, rec);
}

void LiveSession::flush() {
  evidence_.stop();
  if (out_) out_->close();
  if (record_out_) record_out_->close();
}

}  // namespace digiteyes::session
