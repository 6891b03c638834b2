#include "app/live_session.hpp"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include <opencv2/imgcodecs.hpp>

#include "app/common.hpp"
#include "core/error.hpp"
#include "core/ik.hpp"
#include "core/init.hpp"
#include "core/tracker.hpp"

namespace digiteyes::app {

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
  HandModel model =
      loadModelForHand(cfg_.model_path.empty() ? defaultModelPath() : cfg_.model_path, cfg_.hand);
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
  HandState start = HandState::rest(model);
  if (!cfg_.init_path.empty()) {
    const InitSpec spec = loadInit(cfg_.init_path);
    IkResult r = initialState(model, camera_, spec, cfg_.hand.empty() && !spec.hasState());
    if (!r.ok)
      throw InputError(cfg_.init_path + ": the model could not be fitted to the keypoints");
    model = r.model;
    start = r.state;
  }
  model_ = std::make_shared<const HandModel>(std::move(model));
  TrackerConfig tcfg = *cfg_.tracker;
  if (cfg_.configure) cfg_.configure(tcfg, *model_);
  tracker_ = std::make_unique<Tracker>(*model_, camera_, tcfg);
  if (!cfg_.out_path.empty()) out_ = std::make_unique<JsonLinesWriter>(cfg_.out_path);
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

void LiveSession::writeInitLine(const std::string& event) {
  if (!out_ || !tracker_) return;
  TrackOutput o;
  o.state = pose_;
  FrameRecord rec = tracker_->record(o, frozen_index_, frozen_t_s_);
  rec.phase = "init";
  rec.links.clear();  // nothing is segmented before tracking
  rec.keypoints_visible.clear();
  rec.extra.clear();
  if (!event.empty()) rec.events.push_back(event);
  out_->write(rec);
}

void LiveSession::capture(const cv::Mat& image, int64_t index, double t_s, const HandState& s) {
  tracker_->initialise(image, s);
  templates_ = std::make_shared<const TemplateSet>(tracker_->templates());
  ++captures_;
  if (!cfg_.record_dir.empty() && captures_ == 1) {
    std::filesystem::create_directories(cfg_.record_dir);
    saveCamera(camera_, cfg_.record_dir + "/camera.yaml");
    std::ofstream f(cfg_.record_dir + "/init.json");
    f << stateJson(*model_, s);
    if (!f) throw InputError(cfg_.record_dir + "/init.json: cannot write");
    record_out_ = std::make_unique<JsonLinesWriter>(cfg_.record_dir + "/live.jsonl");
  }
  // Like `track`: the capture frame is the first frame tracked.
  TrackOutput out = tracker_->track(image);
  FrameRecord rec = tracker_->record(out, index, t_s);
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
  if (!cv::imwrite(path, image, {cv::IMWRITE_PNG_COMPRESSION, 1}))
    throw InputError(path + ": cannot write");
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
      pose_ = stateFromNamed(*model_, parseInit(stateJson(*model_, c.state), "capture").state,
                             HandState::rest(*model_), "capture");
      writeInitLine("capture");
      phase_ = LivePhase::kTrack;
      frozen_ = false;
      capture(frozen_image_, frozen_index_, frozen_t_s_, pose_);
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
    r.warps = computeWarps(*model_, pinhole, out->state, cfg_.tracker->deformation,
                           cfg_.tracker->pass_config.ramp_px, tracker_ ? &tracker_->planeOffsets() : nullptr);
  }
  return r;
}

LiveResult LiveSession::process(const Frame& frame) {
  if (!tracker_) setUp(frame);
  const bool have_frame = !frame.skipped && !frame.image.empty();
  for (const auto& c : commands_.takeAll()) apply(c, frame);
  // A frozen file source holds here until the ui says go (or quits): its next
  // frames wait in the ring, so none is lost. The frame shown when it froze has
  // been published already (hold_armed_). A live source runs on; the view holds.
  while (!quit_ && frozen_ && hold_armed_ && !cfg_.live_source) {
    commands_.waitFor(std::chrono::milliseconds(50));
    for (const auto& c : commands_.takeAll()) apply(c, frame);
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
    return resultFor(nullptr);
  }
  if (!have_frame) {
    // An unreadable frame: the line says so and the state is held, as in `track`.
    LiveResult r = resultFor(nullptr);
    TrackOutput held;
    held.state = tracker_->state();
    auto rec =
        std::make_shared<FrameRecord>(tracker_->record(held, frame.index, frame.t_ns * 1e-9));
    rec->skipped = true;
    rec->phase = "track";
    rec->links.clear();
    rec->keypoints_visible.clear();
    r.record = rec;
    return r;
  }
  TrackOutput out = tracker_->track(frame.image);
  LiveResult r = resultFor(&out);
  auto rec = std::make_shared<FrameRecord>(tracker_->record(out, frame.index, frame.t_ns * 1e-9));
  rec->phase = "track";
  r.record = rec;
  return r;
}

void LiveSession::sink(const LiveResult& result, const cv::Mat& image, double latency_ms,
                       uint64_t drops) {
  if (!result.record) return;
  FrameRecord rec = *result.record;
  rec.extra["latency_ms"] = latency_ms;
  rec.extra["dropped"] = double(drops);
  if (out_) out_->write(rec);
  recordFrame(image, rec);
}

void LiveSession::flush() {
  if (out_) out_->close();
  if (record_out_) record_out_->close();
}

}  // namespace digiteyes::app
