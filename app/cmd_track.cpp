// digiteyes track: the tracker headless on any source, one JSON line per frame.
//
// Every source goes through the app pipeline (app/pipeline.hpp), the same path
// as `digiteyes live`: a capture thread reads the source into the ring (files:
// blocking, every frame; cameras and synth:: latest-wins, drops counted), the
// tracker thread sets the tracker up on the first frame, tracks each frame and
// writes its line (with `latency_ms`, capture timestamp -> result published);
// main only waits, and on SIGINT/SIGTERM, --max-frames or a source error runs
// the pipeline's ordered shutdown, so the output ends with complete lines.
#include <algorithm>
#include <atomic>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "app/pipeline.hpp"
#include "app/source_cli.hpp"
#include "app/source_schemes.hpp"
#include "app/tracking_options.hpp"
#include "capture/source.hpp"
#include "core/detect/detector_worker.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/draw.hpp"
#include "core/error.hpp"
#include "core/output_file.hpp"
#include "core/ik.hpp"
#include "core/init.hpp"
#include "core/record.hpp"
#include "core/tracker.hpp"

namespace digiteyes::app {

namespace {

struct TrackOpts {
  std::string source, camera, model, hand, init, out, overlay_dir, templates_in, templates_out, size;
  double fov = 0;
  double stall_timeout_s = 5;  // live sources: no frame for this long ends the run
  int max_frames = 0;
  bool fit_shape = false;
  bool quiet = false;
  SourceCliOptions source_cli;  // --fps, --loop (shared with `live`)
  TrackingOptions tracking;
};

// Folder sequences made by `digiteyes synth` carry camera.yaml and truth.jsonl.
void progress(int64_t done, int total, double fps) {
  if (!isatty(STDERR_FILENO)) return;
  const int width = 30;
  const int filled = total > 0 ? static_cast<int>(std::min<int64_t>(width, done * width / total))
                               : static_cast<int>((done / 4) % (width + 1));
  std::fprintf(stderr, "\r[%-*s] %lld%s%s  %.1f frames/s ", width, std::string(filled, '#').c_str(),
               static_cast<long long>(done), total > 0 ? "/" : "", total > 0 ? std::to_string(total).c_str() : "",
               fps);
  std::fflush(stderr);
}

// One frame's outcome on the tracker thread; `have` is false for frames past
// --max-frames (still in the ring when the stop came), which write nothing.
struct TrackStep {
  bool have = false;
  FrameRecord rec;
};

// The tracker side: set up at the first frame, then one record per frame.
// Runs on the pipeline's tracker thread only (process and sink), apart from
// the constructor and finish(), which run on main.
class TrackSession {
 public:
  TrackSession(const TrackOpts& o, bool live) : o_(o), live_(live), cfg_(o.tracking.config()) {}

  // What can be decided before the source streams (the model, the camera
  // file, the initial pose's file): errors come before a device is started.
  void prepare(const SyntheticSequence* synth) {
    // --model, else the synth: scenario's, else the model.yaml of a synth
    // folder (the model its truth is in), else the full hand.
    const std::string folder_model = folderFile(o_.source, "model.yaml");
    const std::string model_path = !o_.model.empty() ? o_.model
                                   : synth           ? synth->modelPath()
                                   : !folder_model.empty() ? folder_model
                                                           : defaultModelPath();
    model_ = loadModelForHand(model_path, o_.hand);
    cam_path_ = o_.camera.empty() ? folderFile(o_.source, "camera.yaml") : o_.camera;
    if (synth && o_.camera.empty() && !(o_.fov > 0)) synth_camera_ = synth->camera();
    if (cam_path_.empty() && !synth_camera_ && !(o_.fov > 0))
      throw InputError(
          "no camera: pass --camera FILE (OpenCV calibration YAML; `digiteyes calibrate` makes one) or --fov DEG");
    if (!cam_path_.empty() && !(o_.fov > 0)) file_camera_ = loadCamera(cam_path_);
    if (!o_.templates_out.empty()) OutputFile check(o_.templates_out);  // its folder exists, before any work
    use_detector_ = o_.tracking.detectorOn();
    if (o_.init == "detect" && !use_detector_)
      throw InputError("--init detect starts from the hand detector, but --detector is off");
    if (use_detector_) {
      // Loaded here, on main, so that a missing model file is an error before the source streams.
      detector_ = std::make_unique<detect::HandDetector>(detectorConfig(o_.tracking.detector_models));
    }
    if (o_.init == "detect") {
      init_from_detector_ = true;
    } else if (!o_.init.empty()) {
      init_spec_ = loadInit(o_.init);
    } else if (synth) {
      // A synth: source starts from its own first pose (as its folder's truth.jsonl would).
      const auto named = stateToNamed(synth->model(), synth->frame(0).state);
      init_named_ = std::map<std::string, double>(named.begin(), named.end());
      init_origin_ = o_.source + " frame 0";
    } else {
      std::string truth = folderFile(o_.source, "truth.jsonl");
      if (truth.empty() && use_detector_) {
        init_from_detector_ = true;
      } else {
        if (truth.empty())
          throw InputError(
              "no initial pose: pass --init FILE (state or keypoints JSON), or leave the hand detector on "
              "(--detector on) to start from the hand it finds");
        auto rec = readJsonLines(truth);
        if (rec.empty()) throw InputError(truth + ": no lines");
        init_named_ = std::map<std::string, double>(rec[0].state.begin(), rec[0].state.end());
        init_origin_ = truth + ":1";
      }
    }
    // Evidence on every N-th frame comes from a detector thread of its own (a
    // second detector: the first starts and re-acquires on the tracker
    // thread); not when its keypoints would not be used (--evidence auto after a given pose).
    if (use_detector_ && o_.tracking.detectEvery() > 0 && (init_from_detector_ || o_.tracking.poseStartTrust() != 0))
      worker_ = std::make_unique<detect::DetectorWorker>(
          std::make_unique<detect::HandDetector>(detectorConfig(o_.tracking.detector_models)));
    if (init_from_detector_ && !o_.templates_in.empty())
      throw InputError("--templates-in needs the pose they were captured at: pass --init FILE");
    if (std::filesystem::is_directory(o_.source)) folder_files_ = listImageFolder(o_.source);
    if (!o_.out.empty()) writer_ = std::make_unique<JsonLinesWriter>(o_.out);
    if (!o_.overlay_dir.empty()) makeOutputFolder(o_.overlay_dir, "--overlay-dir");
  }

  // Tracker thread.
  TrackStep process(const Frame& frame) {
    TrackStep step;
    if (stopping_) return step;
    if (!guided_) setUp(frame);
    step.have = true;
    if (!guided_->started() && !frame.skipped && !frame.image.empty()) startFromDetector(frame);
    if (!guided_->started()) {
      // No hand yet (auto-initialisation): a lost line, no state.
      step.rec = detect::GuidedTracker::waitingRecord(
          frame.index, static_cast<double>(frame.t_ns) * 1e-9, waiting_why_);
      step.rec.skipped = frame.skipped || frame.image.empty();
      ++lost_;
      ++waiting_;
      return step;
    }
    if (frame.skipped || frame.image.empty()) {
      // An unreadable frame: say so in its line, keep the state.
      std::cerr << "\ndigiteyes: warning: frame " << frame.index << " skipped: " << frame.note << "\n";
      TrackOutput held_out;
      held_out.state = guided_->tracker().state();
      step.rec = guided_->tracker().record(held_out, frame.index, static_cast<double>(frame.t_ns) * 1e-9);
      step.rec.skipped = true;
      step.rec.links.clear();
      step.rec.keypoints_visible.clear();
      ++skipped_;
      return step;
    }
    if (frame.image.cols != cam_.width || frame.image.rows != cam_.height) {
      const size_t i = static_cast<size_t>(frame.index);
      const std::string file = i < folder_files_.size() ? " (" + folder_files_[i] + ")" : "";
      throw InputError(o_.source + ": frame " + std::to_string(frame.index) + file + " is " +
                       std::to_string(frame.image.cols) + "x" + std::to_string(frame.image.rows) +
                       ", but the camera is " + std::to_string(cam_.width) + "x" + std::to_string(cam_.height) +
                       ": every frame must have the camera's size");
    }
    try {
      TrackOutput out;
      if (worker_) {
        // Hand the frame to the detector thread; use its detection of this
        // frame if it is there (or arrives within --detector-wait), else the
        // newest of the last few frames through the motion model.
        const int every = o_.tracking.detectEvery();
        // Not trusted as evidence (after a given pose, --evidence auto): the
        // detector thread idles; the tracker thread's own detector re-acquires.
        const bool wanted = guided_->trust() != 0;
        if (wanted && tracked_ % every == 0) worker_->submit(frame.index, frame.image, guided_->nextRegion());
        // While the detector's trust is undecided, the detection of this very
        // frame is what it is judged on: waited for (a few frames after a start).
        const bool judge = guided_->wantsFreshDetection() && tracked_ % every == 0;
        const int wait_ms = judge ? std::max(o_.tracking.detector_wait_ms, 1000) : o_.tracking.detectorWaitMs(live_);
        auto r = wanted ? worker_->resultFor(frame.index, std::chrono::milliseconds(wait_ms)) : std::nullopt;
        if (!r && wanted) r = worker_->newest();
        if (r && frame.index - r->frame > 4) r.reset();  // too old to move
        out = guided_->trackFrame(frame.image, frame.index, r ? std::optional(r->detection) : std::nullopt,
                                  r ? r->frame : -1);
      } else {
        out = guided_->track(frame.image);
      }
      ++tracked_;
      step.rec = guided_->record(out, frame.index, static_cast<double>(frame.t_ns) * 1e-9);
      if (const auto& d = guided_->lastDetection()) detector_ms_.add(d->ms);
      tracker_ms_.add(out.timings.total_ms);
      if (out.lost) ++lost_;
      if (!o_.overlay_dir.empty()) writeOverlay(frame, out);
    } catch (const InputError& e) {
      throw InputError(o_.source + ": frame " + std::to_string(frame.index) + ": " + e.what());
    }
    return step;
  }

  // Tracker thread, after the result is published. Returns true when
  // --max-frames lines are written (the caller stops the pipeline).
  bool sink(const Snapshot<TrackStep>& s) {
    if (!s.result.have) return false;
    FrameRecord rec = s.result.rec;
    rec.extra["latency_ms"] = s.latency_ms;
    if (live_) rec.extra["dropped"] = static_cast<double>(s.drops);
    if (writer_) writer_->write(rec);
    latency_ms_.add(s.latency_ms);
    ++count_;
    last_line_s_ = elapsed();
    if (!o_.quiet) progress(count_, o_.max_frames, static_cast<double>(count_) / std::max(elapsed(), 1e-9));
    if (o_.max_frames > 0 && count_ >= o_.max_frames) {
      stopping_ = true;
      return true;
    }
    return false;
  }

  // Main thread, after the tracker thread has ended: the detector thread
  // stops (its last detection is dropped), then the files close.
  void flush() {
    if (worker_) worker_->stop();
    if (writer_) writer_->close();
  }
  int64_t count() const { return count_; }
  bool started() const { return guided_ && guided_->started(); }
  const std::string& waitingWhy() const { return waiting_why_; }
  std::string summary(const PipelineSummary& ps) {
    char buf[512];
    std::snprintf(buf, sizeof buf,
                  "digiteyes: %lld frames, %d lost, %d skipped; tracker %.2f ms/frame mean, %.2f median; %.1f "
                  "frames/s\n",
                  static_cast<long long>(count_), lost_, skipped_, tracker_ms_.mean(), tracker_ms_.quantile(0.5),
                  static_cast<double>(count_) / std::max(ps.wall_s, 1e-9));
    std::string s = buf;
    if (use_detector_) {
      std::snprintf(buf, sizeof buf,
                    "digiteyes: hand detector: %s; %d re-acquisitions; %d frames before the hand was found; "
                    "%d detections ignored (NaN or outside the frame); %lld evidence detections, %.2f ms mean\n",
                    !init_from_detector_ ? (worker_ ? "evidence (detector thread) and re-acquisition"
                                                    : "re-acquisition")
                    : !started()         ? "found no hand to start from"
                    : worker_            ? "started the tracker; evidence (detector thread)"
                                         : "started the tracker",
                    guided_ ? guided_->reacquisitions() : 0, waiting_, guided_ ? guided_->ignoredDetections() : 0,
                    static_cast<long long>(detector_ms_.count()), detector_ms_.mean());
      s += buf;
      if (guided_ && guided_->started() && worker_) {
        const double t = guided_->trust();
        std::snprintf(buf, sizeof buf,
                      "digiteyes: evidence: detector trust %.2f%s; palm keypoints moved up to %.1f mm to this hand\n",
                      std::max(t, 0.0), t < 0 ? " (undecided)" : "", guided_->shapeOffsetMaxMm());
        s += buf;
      }
    }
    if (latency_ms_.count() > 0) {
      std::snprintf(buf, sizeof buf,
                    "digiteyes: latency capture->result: mean %.2f ms, median %.2f, p95 %.2f, max %.2f; "
                    "%llu dropped by the ring (%s)\n",
                    latency_ms_.mean(), latency_ms_.quantile(0.5), latency_ms_.quantile(0.95), latency_ms_.max(),
                    static_cast<unsigned long long>(ps.dropped), ps.policy.c_str());
      s += buf;
    }
    if (count_ > 1 && last_line_s_ > 0) {
      // The steady rate: the one-off set-up (templates from the first frame) left out.
      std::snprintf(buf, sizeof buf, "digiteyes: set-up %.1f ms; after it %.1f frames/s\n", setup_ms_,
                    static_cast<double>(count_) / last_line_s_);
      s += buf;
    }
    if (!live_ && ps.captured > 0) {
      // Files: what reading and decoding cost on the capture thread (beside the tracker, not in its time).
      std::snprintf(buf, sizeof buf, "digiteyes: source read+decode %.2f ms CPU/frame mean (capture thread)\n",
                    ps.read_ms / static_cast<double>(ps.captured));
      s += buf;
    }
    return s;
  }

 private:
  double elapsed() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  }

  void setUp(const Frame& frame) {
    const auto setup_start = std::chrono::steady_clock::now();
    // A skipped frame's image holds no pixels of its own: never initialise on it.
    if (frame.skipped || frame.image.empty())
      throw InputError(o_.source + ": first frame is unreadable (" + frame.note + ")");
    if (file_camera_)
      cam_ = *file_camera_;
    else if (synth_camera_)
      cam_ = *synth_camera_;
    else
      cam_ = cameraFromOptions("", o_.fov, frame.image.cols, frame.image.rows);  // --fov wins over a folder's file
    detect::GuideConfig guide;
    guide.keep_side = !o_.hand.empty();
    guide.detect_every = 0;  // per-frame evidence comes from worker_ (trackFrame)
    guide.tolerance = o_.tracking.evidence_tolerance;
    guide.bias_rate = o_.tracking.evidence_bias_rate;
    guide.trust_frames = o_.tracking.trust_frames;
    guide.pose_start_trust = o_.tracking.poseStartTrust();
    guide.shape_rate = o_.tracking.shape_rate;
    guide.shape_fingers = o_.tracking.shape_fingers;
    guide.fit_palm_at_start = o_.tracking.fit_palm;
    guide.propose = o_.tracking.propose;
    if (init_from_detector_) {
      o_.tracking.applyOrder(cfg_, model_);
      guided_ = std::make_unique<detect::GuidedTracker>(model_, cam_, cfg_, std::move(detector_), guide);
      t0_ = std::chrono::steady_clock::now();
      setup_ms_ = std::chrono::duration<double, std::milli>(t0_ - setup_start).count();
      return;  // process() starts it on the first frame with a hand
    }
    HandState init_state;
    if (init_spec_) {
      IkOptions ik;
      ik.fit_shape = o_.fit_shape;
      ik.fit_palm = o_.fit_shape;  // the person's palm too (wrist point, finger anchors)
      IkResult r = initialState(model_, cam_, *init_spec_, o_.hand.empty(), ik);
      model_ = r.model;
      init_state = r.state;
      if (!r.ok) throw InputError(o_.init + ": the model could not be fitted to the keypoints");
      if (!o_.quiet && !init_spec_->hasState())
        std::cerr << "digiteyes: fitted " << (model_.side == Side::Left ? "left" : "right") << " hand to " << o_.init
                  << ", rms " << r.rms << (init_spec_->keypoints3d.empty() ? " px" : " mm") << "\n";
    } else {
      init_state = stateFromNamed(model_, init_named_, HandState::rest(model_), init_origin_);
    }
    o_.tracking.applyOrder(cfg_, model_);
    guided_ = std::make_unique<detect::GuidedTracker>(model_, cam_, cfg_, std::move(detector_), guide);
    if (!o_.templates_in.empty()) {
      TemplateSet loaded = loadTemplates(o_.templates_in);
      const Tracker probe(model_, cam_, cfg_);
      checkTemplatesFit(loaded, static_cast<int>(model_.links.size()), probe.workCamera().width,
                        probe.workCamera().height, std::clamp(cfg_.pyramid_levels, 1, 5), o_.templates_in);
      guided_->startWithTemplates(std::move(loaded), init_state);
    } else {
      try {
        guided_->start(frame.image, init_state);
      } catch (const InputError& e) {
        throw InputError(o_.source + ": frame " + std::to_string(frame.index) + ": " + e.what());
      }
    }
    if (!o_.templates_out.empty()) saveTemplates(guided_->tracker().templates(), o_.templates_out);
    t0_ = std::chrono::steady_clock::now();
    setup_ms_ = std::chrono::duration<double, std::milli>(t0_ - setup_start).count();
  }

  // Automatic initialisation on this frame (tracker thread).
  void startFromDetector(const Frame& frame) {
    detect::HandDetection d;
    const std::string why = guided_->startFromDetector(frame.image, &d);
    if (!why.empty()) {
      waiting_why_ = why;
      if (!told_waiting_ && !o_.quiet) {
        std::cerr << "digiteyes: frame " << frame.index << ": " << why << "; waiting for a hand\n";
        told_waiting_ = true;
      }
      return;
    }
    model_ = guided_->model();
    if (!o_.quiet)
      std::cerr << "digiteyes: frame " << frame.index << ": started from the hand detector ("
                << (model_.side == Side::Left ? "left" : "right") << " hand, presence " << d.presence << ")\n";
    if (!o_.templates_out.empty()) saveTemplates(guided_->tracker().templates(), o_.templates_out);
  }

  void writeOverlay(const Frame& frame, const TrackOutput& out) {
    cv::Mat ov = frame.image.channels() == 3 ? frame.image.clone() : cv::Mat();
    if (ov.empty()) cv::cvtColor(frame.image, ov, cv::COLOR_GRAY2BGR);
    char status_line[160];
    std::snprintf(status_line, sizeof status_line, "frame %lld  %s  residual %.2f  conf %.2f  %d it  %.1f ms",
                  static_cast<long long>(frame.index), out.lost ? "LOST" : "tracking", out.residual, out.confidence,
                  out.iterations, out.timings.total_ms);
    drawTrackOverlay(ov, model_, cam_, out.state, out.order, out.lost, status_line);
    char name[64];
    std::snprintf(name, sizeof name, "/%06lld.png", static_cast<long long>(frame.index));
    writeImageFile(o_.overlay_dir + name, ov);
  }

  const TrackOpts& o_;
  const bool live_;
  TrackerConfig cfg_;
  HandModel model_;
  std::string cam_path_;
  std::optional<Camera> file_camera_;
  std::optional<Camera> synth_camera_;
  std::optional<InitSpec> init_spec_;
  std::map<std::string, double> init_named_;
  std::string init_origin_;
  std::vector<std::string> folder_files_;
  std::unique_ptr<JsonLinesWriter> writer_;
  bool use_detector_ = false, init_from_detector_ = false;
  std::unique_ptr<detect::HandDetector> detector_;  // made on main, then handed to guided_ (tracker thread)
  std::unique_ptr<detect::DetectorWorker> worker_;  // the detector thread (--detect-every N >= 1)
  int64_t tracked_ = 0;
  // Tracker thread.
  Camera cam_;
  std::unique_ptr<detect::GuidedTracker> guided_;
  std::string waiting_why_;
  bool told_waiting_ = false;
  int waiting_ = 0;
  bool stopping_ = false;
  int64_t count_ = 0;
  int lost_ = 0, skipped_ = 0;
  BoundedSample tracker_ms_, latency_ms_, detector_ms_;  // bounded: flat memory on endless runs
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();  // set-up done
  double setup_ms_ = 0;        // the tracker's set-up on the first frame (templates)
  double last_line_s_ = 0;     // t0_ -> the last line written
};

// The progress bar is on the terminal: a message must start on a new line.
bool progressShown(const TrackOpts& o) { return !o.quiet && isatty(STDERR_FILENO); }

int runTrack(const TrackOpts& o) {
  SourceOptions so;
  if (!o.size.empty()) {
    int w = 0, h = 0;
    char tail = 0;
    if (std::sscanf(o.size.c_str(), "%dx%d%c", &w, &h, &tail) != 2 || w < 1 || h < 1 || w > 65536 || h > 65536)
      throw InputError("--size: expected WIDTHxHEIGHT in pixels, e.g. 640x480, got '" + o.size + "'");
    so.width = w;
    so.height = h;
  }
  if (!(o.stall_timeout_s > 0 && o.stall_timeout_s <= 3600))
    throw InputError("--stall-timeout: expected seconds in (0, 3600], got " + std::to_string(o.stall_timeout_s));
  o.source_cli.apply(so);  // --fps
  // Folders: the gray conversion the tracker would do first (bit for bit the
  // same) done on the capture thread, beside the tracking; an overlay needs
  // the colour frames, and so does the hand detector (its networks see colour).
  so.gray = o.overlay_dir.empty() && !o.tracking.detectorOn();
  const std::string data_dir = dataPath("");
  const auto synth = synthSequenceFor(o.source, so, data_dir);
  std::unique_ptr<FrameSource> source = openAppSource(o.source, so, data_dir);
  const bool live = source->isLive();
  source = o.source_cli.wrap(std::move(source), !live, o.source, so, data_dir);  // --loop

  // Outputs never destroy inputs (the source folder or file, the files the run reads).
  const std::vector<std::string> inputs = {o.source, o.camera, o.model, o.init, o.templates_in,
                                           o.tracking.detector_models};
  for (const auto& [opt, path] : {std::pair<const char*, const std::string&>{"--out", o.out},
                                  {"--overlay-dir", o.overlay_dir},
                                  {"--templates-out", o.templates_out}})
    refuseOverwritingInputs(opt, path, inputs);
  TrackSession session(o, live);
  session.prepare(synth.get());

  PipelineConfig pc;
  pc.handle_signals = true;    // SIGINT/SIGTERM: ordered shutdown, complete lines, summary
  pc.snapshot_image = false;   // no view: the sink needs the result only
  pc.capture.stall_timeout_s = o.stall_timeout_s;  // live sources only: a file read never times out
  std::atomic<bool> told{false};
  std::mutex err_mutex;
  pc.on_source_error = [&](const std::string& e) {
    // At once, not after the frame the tracker is on (device removal: the bound is a second).
    std::lock_guard<std::mutex> lock(err_mutex);
    std::cerr << (progressShown(o) ? "\n" : "") << "digiteyes: error: " << e << std::endl;
    told.store(true);
  };
  Pipeline<TrackStep>* self = nullptr;
  Pipeline<TrackStep> pipeline(
      std::move(source), pc, [&session](const Frame& f) { return session.process(f); },
      [&session, &self](const Snapshot<TrackStep>& s) {
        if (session.sink(s) && self) self->stop();
      },
      [&session] { session.flush(); });
  self = &pipeline;
  pipeline.start();  // throws InputError when the device cannot stream
  PipelineSummary summary = pipeline.wait();  // rethrows a tracker-thread failure (bad frame, disk full)

  if (session.count() == 0 && summary.error.empty() && summary.signal == 0)
    throw InputError(o.source + ": the source has no frames");
  if (!session.started() && summary.error.empty() && summary.signal == 0) {
    if (!o.quiet) std::cerr << session.summary(summary);
    throw InputError(o.source + ": the hand detector found no hand in " + std::to_string(session.count()) +
                     (session.count() == 1 ? " frame (" : " frames (") + session.waitingWhy() + "); pass --init FILE to start from a pose");
  }
  if (!summary.error.empty() && !told.load()) {
    std::lock_guard<std::mutex> lock(err_mutex);
    std::cerr << (progressShown(o) ? "\n" : "") << "digiteyes: error: " << summary.error << "\n";
  }
  if (!o.quiet) {
    if (isatty(STDERR_FILENO) && summary.error.empty()) std::fprintf(stderr, "\n");
    std::cerr << session.summary(summary);
  }
  if (!summary.error.empty()) {
    std::fprintf(stderr, "digiteyes: %s ended after %lld frames; every frame up to there is in the output\n",
                 o.source.c_str(), static_cast<long long>(session.count()));
    return 2;
  }
  if (const int sig = summary.signal) {
    // Said even with --quiet: the run did not reach the end of the source.
    std::fprintf(stderr, "digiteyes: interrupted by %s after %lld frames; every frame up to there is in the output\n",
                 sig == SIGINT ? "SIGINT" : sig == SIGTERM ? "SIGTERM" : "a signal",
                 static_cast<long long>(session.count()));
    return 128 + sig;
  }
  return 0;
}

}  // namespace

void addTrackCommand(CLI::App& app, Run& run) {
  auto o = std::make_shared<TrackOpts>();
  auto* c = app.add_subcommand("track", "Track a hand through a video, image folder or camera, headless");
  c->add_option("--source", o->source, "Image folder, video file, or URI (v4l2:/dev/video0, libcamera:0, synth:NAME)")->required();
  c->add_option("--camera", o->camera, "OpenCV calibration YAML (default: the folder's camera.yaml)");
  c->add_option("--fov", o->fov, "No calibration: horizontal field of view, degrees")->check(fovDegrees());
  c->add_option("--model", o->model, "Hand model YAML (default: data/models/full-hand.yaml)");
  c->add_option("--hand", o->hand, "left or right (default: as fitted, or as in the model)");
  c->add_option("--init", o->init,
                 "Initial pose JSON: state, keypoints3d or keypoints2d; or `detect`: from the hand detector "
                 "(default: a synth folder's truth.jsonl frame 0, else the detector)");
  c->add_flag("--fit-shape", o->fit_shape,
              "With keypoints: fit the hand's shape too (3D: link lengths; 2D and 3D: the wrist point and the "
              "finger anchors in the palm)");
  c->add_option("--out", o->out, "JSON lines output, one per frame (with latency_ms: capture -> result)");
  c->add_option("--overlay-dir", o->overlay_dir, "Write each frame with the segmentation, templates and skeleton");
  c->add_option("--max-frames", o->max_frames, "Stop after N frames")
      ->check(numberIn(1, 1e9, "a number of frames, 1 or more", true));
  c->add_option("--size", o->size, "Cameras and synth:: capture size WIDTHxHEIGHT (default: 640x480 when offered)");
  c->add_option("--stall-timeout", o->stall_timeout_s,
                 "Cameras and synth:: end the run with an error when no frame comes for this many seconds (default 5)");
  c->add_option("--templates-in", o->templates_in, "Load templates instead of capturing them from the first frame");
  c->add_option("--templates-out", o->templates_out, "Save the captured templates");
  c->add_flag("--quiet", o->quiet, "No progress or summary on stderr");
  o->source_cli.add(*c);  // --fps, --loop
  o->tracking.add(*c);
  c->callback([o, &run] { run = [o]() { return runTrack(*o); }; });
}

}  // namespace digiteyes::app
