// The tracker side of `digiteyes track`; see track_session.hpp.
#include "core/session/track_session.hpp"

#include <algorithm>
#include <cstdio>
#include <iostream>

#include <opencv2/imgproc.hpp>

#include "core/align_refine.hpp"
#include "core/draw.hpp"
#include "core/error.hpp"
#include "core/ik.hpp"
#include "core/output_file.hpp"
#include "core/templates.hpp"

namespace digiteyes::session {

TrackSession::TrackSession(TrackSessionConfig cfg) : o_(std::move(cfg)), cfg_(o_.tracker) {}
TrackSession::~TrackSession() = default;

void TrackSession::prepare() {
  model_ = loadModelForHand(o_.model_path, o_.hand);
  const bool synth_camera = o_.synth_camera && o_.camera_path.empty() && !(o_.fov > 0);
  if (!synth_camera) o_.synth_camera.reset();
  if (o_.camera_path.empty() && !o_.synth_camera && !(o_.fov > 0))
    throw InputError(
        "no camera: pass --camera FILE (OpenCV calibration YAML; `digiteyes calibrate` makes one) or --fov DEG");
  if (!o_.camera_path.empty() && !(o_.fov > 0)) file_camera_ = loadCamera(o_.camera_path);
  if (!o_.templates_out.empty()) OutputFile check(o_.templates_out);  // its folder exists, before any work
  if (o_.init == "detect" && !o_.detector)
    throw InputError("--init detect starts from the hand detector, but --detector is off");
  if (o_.detector) {
    // Loaded here, on main, so that a missing model file is an error before the source streams.
    detector_ = std::make_unique<detect::HandDetector>(o_.detector_config);
  }
  if (o_.init == "detect") {
    init_from_detector_ = true;
  } else if (!o_.init.empty()) {
    init_spec_ = loadInit(o_.init);
  } else if (o_.synth_start) {
    // A synth: source starts from its own first pose (as its folder's truth.jsonl would).
    init_named_ = *o_.synth_start;
    init_origin_ = o_.source + " frame 0";
  } else if (o_.truth_path.empty() && o_.detector) {
    init_from_detector_ = true;
  } else {
    if (o_.truth_path.empty())
      throw InputError(
          "no initial pose: pass --init FILE (state or keypoints JSON), or leave the hand detector on "
          "(--detector on) to start from the hand it finds");
    auto rec = readJsonLines(o_.truth_path);
    if (rec.empty()) throw InputError(o_.truth_path + ": no lines");
    init_named_ = std::map<std::string, double>(rec[0].state.begin(), rec[0].state.end());
    init_origin_ = o_.truth_path + ":1";
  }
  // Evidence on every N-th frame comes from a detector thread of its own (a
  // second detector, with networks of its own, --evidence-models: the first
  // starts and re-acquires on the tracker thread); not when its keypoints
  // would not be used (--evidence auto after a given pose).
  if (o_.detector && (init_from_detector_ || o_.guide.pose_start_trust != 0))
    evidence_.prepare(o_.detect_every, o_.detector_wait_ms, o_.evidence_config.value_or(o_.detector_config));
  else if (o_.detector && o_.evidence_config)
    detect::checkNetworkFiles(*o_.evidence_config);  // a missing one is named even when unused
  evidence_.setPeek(o_.peek);
  if (o_.tracker_threads_auto) cfg_.threads = automaticTrackerThreads(evidence_.threaded() && o_.peek);
  if (o_.refine_init && (init_from_detector_ || !o_.templates_in.empty()))
    throw InputError(init_from_detector_ ? "--refine-init refines a given start pose (--init FILE), not the detector's"
                                         : "--refine-init cannot go with --templates-in (captured at the pose as given)");
  if (init_from_detector_ && !o_.templates_in.empty())
    throw InputError("--templates-in needs the pose they were captured at: pass --init FILE");
  writer_ = openLineSinks(o_.out, o_.open_out);  // nullptr without --out
  if (!o_.overlay_dir.empty()) makeOutputFolder(o_.overlay_dir, "--overlay-dir");
}

TrackStep TrackSession::process(const Frame& frame) {
  TrackStep step;
  if (stopping_) return step;
  if (!guided_) setUp(frame);
  step.have = true;
  if (!guided_->started() && !frame.skipped && !frame.image.empty()) startFromDetector(frame);
  if (!guided_->started()) {
    // No hand yet (auto-initialisation): a lost line, no state.
    step.rec = detect::GuidedTracker::waitingRecord(frame.index, static_cast<double>(frame.t_ns) * 1e-9,
                                                    waiting_why_);
    step.rec.skipped = frame.skipped || frame.image.empty();
    ++lost_;
    ++waiting_;
    return step;
  }
  if (frame.skipped || frame.image.empty()) {
    // An unreadable frame: say so in its line, keep the state.
    std::cerr << "\ndigiteyes: warning: frame " << frame.index << " skipped: " << frame.note << "\n";
    step.rec = skippedFrameRecord(guided_->tracker(), frame);
    ++skipped_;
    return step;
  }
  if (frame.image.cols != cam_.width || frame.image.rows != cam_.height) {
    const size_t i = static_cast<size_t>(frame.index);
    const std::string file = i < o_.folder_files.size() ? " (" + o_.folder_files[i] + ")" : "";
    throw InputError(o_.source + ": frame " + std::to_string(frame.index) + file + " is " +
                     std::to_string(frame.image.cols) + "x" + std::to_string(frame.image.rows) +
                     ", but the camera is " + std::to_string(cam_.width) + "x" + std::to_string(cam_.height) +
                     ": every frame must have the camera's size");
  }
  try {
    const TrackOutput out = evidence_.track(*guided_, frame.image, frame.index, frame.t_ns);
    step.rec = guided_->record(out, frame.index, static_cast<double>(frame.t_ns) * 1e-9);
    tracker_ms_.add(out.timings.total_ms);
    if (out.lost) ++lost_;
    if (!o_.overlay_dir.empty() || o_.overlay_video) writeOverlay(frame, out, step.rec);
  } catch (const InputError& e) {
    throw InputError(o_.source + ": frame " + std::to_string(frame.index) + ": " + e.what());
  }
  return step;
}

bool TrackSession::sink(const TrackStep& step, double latency_ms, uint64_t drops) {
  if (!step.have) return false;
  FrameRecord rec = step.rec;
  rec.extra["latency_ms"] = latency_ms;
  if (o_.live) rec.extra["dropped"] = static_cast<double>(drops);
  if (writer_) writer_->write(rec);
  latency_ms_.add(latency_ms);
  ++count_;
  last_line_s_ = elapsed();
  if (o_.progress) o_.progress(count_, static_cast<double>(count_) / std::max(elapsed(), 1e-9));
  if (o_.max_frames > 0 && count_ >= o_.max_frames) {
    stopping_ = true;
    return true;
  }
  return false;
}

void TrackSession::flush(bool failed) {
  evidence_.stop();
  closeOutputs(writer_.get(), o_.overlay_video.get(), failed);
}

std::string TrackSession::summary(const RunFigures& ps) const {
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "digiteyes: %lld frames, %d lost, %d skipped; tracker %.2f ms/frame mean, %.2f median; %.1f "
                "frames/s\n",
                static_cast<long long>(count_), lost_, skipped_, tracker_ms_.mean(), tracker_ms_.quantile(0.5),
                static_cast<double>(count_) / std::max(ps.wall_s, 1e-9));
  std::string s = buf;
  if (o_.detector) {
    const std::string not_started =
        "did not start (" + (waiting_why_.empty() ? std::string("no frame") : "last frame: " + waiting_why_) + ")";
    std::snprintf(buf, sizeof buf,
                  "digiteyes: hand detector: %s; %d re-acquisitions; %d frames before the hand was found; "
                  "%d detections ignored (NaN or outside the frame), %d not used (they read the other hand); %lld "
                  "evidence detections, %.2f ms mean, %lld handed over ahead\n",
                  !init_from_detector_ ? (evidence_.threaded() ? "evidence (detector thread) and re-acquisition"
                                                               : "re-acquisition")
                  : !started()         ? not_started.c_str()
                  : evidence_.threaded() ? "started the tracker; evidence (detector thread)"
                                         : "started the tracker",
                  guided_ ? guided_->reacquisitions() : 0, waiting_, guided_ ? guided_->ignoredDetections() : 0,
                  guided_ ? guided_->otherHandDetections() : 0, static_cast<long long>(evidence_.detectionsUsed()), evidence_.detectionMeanMs(),
                  static_cast<long long>(evidence_.handedAhead()));
    s += buf;
    if (guided_ && guided_->recrops() > 0)
      s += "digiteyes: hand detector: " + std::to_string(guided_->recrops()) +
           " re-acquisition(s) read again where the hand was last tracked well (the first reading put it farther)\n";
    if (guided_ && guided_->sideSwitches() > 0)
      s += "digiteyes: hand detector: restarted " + std::to_string(guided_->sideSwitches()) +
           " time(s) as the other hand (the start's first detections mostly read it)\n";
    if (guided_ && guided_->started() && evidence_.threaded()) {
      const double t = guided_->trust();
      std::snprintf(buf, sizeof buf,
                    "digiteyes: evidence: detector trust %.2f%s; palm keypoints moved up to %.1f mm to this hand; "
                    "%d fingers re-fitted where they disagreed with it, %d finger-frames still disagreeing; "
                    "%d template refreshes\n",
                    std::max(t, 0.0), t < 0 ? " (undecided)" : "", guided_->shapeOffsetMaxMm(),
                    guided_->fingerRefits(), guided_->fingersDisagreeing(), guided_->templateRefreshes());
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
  if (!o_.live && ps.captured > 0) {
    // Files: what reading and decoding cost on the capture thread (beside the tracker, not in its time).
    std::snprintf(buf, sizeof buf, "digiteyes: source read+decode %.2f ms CPU/frame mean (capture thread)\n",
                  ps.read_ms / static_cast<double>(ps.captured));
    s += buf;
  }
  return s + outputsReport(writer_.get(), o_.overlay_video.get());
}

double TrackSession::elapsed() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
}

void TrackSession::setUp(const Frame& frame) {
  const auto setup_start = std::chrono::steady_clock::now();
  // A skipped frame's image holds no pixels of its own: never initialise on it.
  if (frame.skipped || frame.image.empty())
    throw InputError(o_.source + ": first frame is unreadable (" + frame.note + ")");
  if (file_camera_)
    cam_ = *file_camera_;
  else if (o_.synth_camera)
    cam_ = *o_.synth_camera;
  else
    cam_ = cameraFromOptions("", o_.fov, frame.image.cols, frame.image.rows);  // --fov wins over a folder's file
  detect::GuideConfig guide = o_.guide;
  guide.keep_side = !o_.hand.empty();
  guide.detect_every = 0;  // per-frame evidence comes from evidence_ (trackFrame)
  if (init_from_detector_) {
    if (o_.configure) o_.configure(cfg_, model_);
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
    IkResult r = startFromInit(model_, cam_, *init_spec_, o_.hand.empty(), ik, o_.init);
    model_ = r.model;
    init_state = r.state;
    if (!o_.quiet && !init_spec_->hasState())
      std::cerr << "digiteyes: fitted " << (model_.side == Side::Left ? "left" : "right") << " hand to " << o_.init
                << ", rms " << r.rms << (init_spec_->keypoints3d.empty() ? " px" : " mm") << "\n";
  } else {
    init_state = stateFromNamed(model_, init_named_, HandState::rest(model_), init_origin_);
  }
  if (o_.refine_init) {
    RefineResult r;
    try {
      r = refineAlignment(model_, cam_, frame.image, init_state);
    } catch (const InputError& e) {
      throw InputError(o_.source + ": frame " + std::to_string(frame.index) + ": --refine-init: " + e.what());
    }
    init_state = r.state;
    if (!o_.quiet) std::cerr << "digiteyes: --refine-init: " << r.report.summary() << "\n";
  }
  if (o_.configure) o_.configure(cfg_, model_);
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

void TrackSession::startFromDetector(const Frame& frame) {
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

void TrackSession::writeOverlay(const Frame& frame, const TrackOutput& out, const FrameRecord& rec) {
  cv::Mat ov = overlayCanvas(frame.image);
  char status_line[160];
  std::snprintf(status_line, sizeof status_line, "frame %lld  %s  residual %.2f  conf %.2f  %d it  %.1f ms",
                static_cast<long long>(frame.index), out.lost ? "LOST" : "tracking", out.residual, out.confidence,
                out.iterations, out.timings.total_ms);
  const std::vector<bool> disagrees = linksTheDetectorDisagreesWith(model_, rec);
  const std::string fingers = disagreeingFingers(model_, disagrees);
  drawTrackOverlay(ov, model_, cam_, out.state, out.order, out.lost,
                   fingers.empty() ? std::string(status_line)
                                   : std::string(status_line) + "\ndetector disagrees: " + fingers + " (dashed)",
                   disagrees);
  writeOverlayOut(ov, frame.index, o_.overlay_dir, o_.overlay_video.get());
}

}  // namespace digiteyes::session
