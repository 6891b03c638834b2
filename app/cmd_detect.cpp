// digiteyes detect: the hand detector alone (core/detect) on any source, one
// JSON line per frame: the 21 keypoints2d, presence, handedness and times; with
// a camera (--camera, --fov or a folder's camera.yaml) also the model fitted to
// the keypoints (state, keypoints3d), so that the detector alone can be scored
// by `digiteyes eval` beside the tracker.
//
// Frames go through the app pipeline (capture thread -> ring -> the detector
// on the pipeline's worker thread), as in `track`; a single image file is one
// frame.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "capture/pipeline.hpp"
#include "app/source_schemes.hpp"
#include "capture/line_sinks.hpp"
#include "capture/overlay_video.hpp"
#include "capture/source.hpp"
#include "core/detect/detection_fit.hpp"
#include "core/detect/draw_detection.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/error.hpp"
#include "core/output_file.hpp"
#include "core/kinematics.hpp"
#include "core/record.hpp"

namespace digiteyes::app {

namespace {

struct DetectOpts {
  std::vector<std::string> out;  // --out, each a file or udp://HOST:PORT
  std::string source, camera, model, hand, overlay_dir, overlay_video, models;
  double fov = 0;
  double overlay_fps = 0;  // --overlay-fps; 0 = the source's, else OverlayVideo::kDefaultFps
  int max_frames = 0;
  bool no_track = false, no_fit = false, quiet = false;
};

struct DetectStep {
  bool have = false;
  FrameRecord rec;
};

class DetectSession {
 public:
  DetectSession(const DetectOpts& o, std::unique_ptr<ImageSink> video) : o_(o), video_(std::move(video)) {}

  void prepare(const SyntheticSequence* synth) {
    detect::DetectorConfig dc = detectorConfig(o_.models);
    dc.track = !o_.no_track;
    detector_ = std::make_unique<detect::HandDetector>(dc);  // InputError naming a missing model
    std::error_code ec;
    std::string cam_path = o_.camera;
    if (cam_path.empty() && std::filesystem::is_directory(o_.source, ec) &&
        std::filesystem::exists(std::filesystem::path(o_.source) / "camera.yaml"))
      cam_path = (std::filesystem::path(o_.source) / "camera.yaml").string();
    if (!cam_path.empty() && !(o_.fov > 0)) file_camera_ = loadCamera(cam_path);
    if (synth && !file_camera_ && !(o_.fov > 0)) file_camera_ = synth->camera();
    fit_ = !o_.no_fit && (file_camera_ || o_.fov > 0);
    if (fit_) {
      // A synth folder names its model (model.yaml beside the frames).
      const std::string folder_model = folderFile(o_.source, "model.yaml");
      const std::string mp = !o_.model.empty()        ? o_.model
                             : synth                  ? synth->modelPath()
                             : !folder_model.empty()  ? folder_model
                                                      : defaultModelPath();
      model_ = loadModelForHand(mp, o_.hand);
    }
    writer_ = openLineSinks(o_.out, [](const std::string& spec) { return openLineSink(spec); });  // files, udp://
    if (!o_.overlay_dir.empty()) makeOutputFolder(o_.overlay_dir, "--overlay-dir");
  }

  DetectStep process(const Frame& frame) {
    DetectStep step;
    if (stopping_) return step;
    step.have = true;
    FrameRecord& r = step.rec;
    r.frame = frame.index;
    r.t = static_cast<double>(frame.t_ns) * 1e-9;
    if (frame.skipped || frame.image.empty()) {
      std::cerr << "digiteyes: warning: frame " << frame.index << " skipped: " << frame.note << "\n";
      r.skipped = true;
      r.lost = true;
      ++skipped_;
      return step;
    }
    if (fit_ && !cam_) {
      cam_ = file_camera_ ? *file_camera_ : cameraFromOptions("", o_.fov, frame.image.cols, frame.image.rows);
      if (cam_->width != frame.image.cols || cam_->height != frame.image.rows)
        throw InputError(o_.source + ": frames are " + std::to_string(frame.image.cols) + "x" +
                         std::to_string(frame.image.rows) + ", but the camera is " + std::to_string(cam_->width) +
                         "x" + std::to_string(cam_->height));
    }
    const detect::HandDetection d = detector_->detect(frame.image);
    const std::string why = detect::unusableReason(d, frame.image.cols, frame.image.rows);
    const bool ok = why.empty();
    r.lost = !ok;
    r.ms = d.ms;
    r.extra["presence"] = d.presence;
    r.extra["handedness"] = d.handedness;
    r.extra["palm_ms"] = d.palm_ms;
    r.extra["landmark_ms"] = d.landmark_ms;
    if (d.from_palm) r.events.push_back("palm detection (" + std::to_string(d.palms) + " palms)");
    if (!ok && d.found) {
      r.events.push_back("ignored: " + why);
      ++ignored_;
    }
    if (ok) {
      ++found_;
      const auto& names = keypointConvention();
      for (size_t i = 0; i < names.size(); ++i) r.keypoints2d.emplace_back(names[i], d.keypoints2d[i]);
      if (fit_) {
        const HandModel m = detect::modelForDetection(model_, d, !o_.hand.empty());
        const bool same_side = last_fit_ && last_side_ == m.side;
        IkResult fit = detect::fitDetection(m, *cam_, d, same_side ? &*last_fit_ : nullptr);
        if (fit.ok && fit.state.allFinite()) {
          last_fit_ = fit.state;
          last_side_ = m.side;
          for (const auto& [n, v] : stateToNamed(fit.model, fit.state)) r.state.emplace_back(n, v);
          const auto kp3 = keypoints3d(fit.model, forwardKinematics(fit.model, fit.state));
          const auto kn = fit.model.keypointNames();
          for (size_t i = 0; i < kn.size() && i < kp3.size(); ++i) r.keypoints3d.emplace_back(kn[i], kp3[i]);
          r.residual = fit.rms;
          r.extra["fit_rms_px"] = fit.rms;
        }
      }
    } else {
      last_fit_.reset();
    }
    ms_.add(d.ms);
    if (!o_.overlay_dir.empty() || video_) writeOverlay(frame, d, ok);
    return step;
  }

  bool sink(const Snapshot<DetectStep>& s) {
    if (!s.result.have) return false;
    if (writer_) writer_->write(s.result.rec);
    ++count_;
    if (o_.max_frames > 0 && count_ >= o_.max_frames) {
      stopping_ = true;
      return true;
    }
    return false;
  }
  // After a failure the lines written are kept, the video is discarded.
  void flush(bool failed) {
    if (video_) {
      if (failed)
        video_->discard();
      else
        video_->close();
    }
    if (writer_) writer_->close();
  }
  int64_t count() const { return count_; }
  std::string summary() const {
    char buf[400];
    std::snprintf(buf, sizeof buf,
                  "digiteyes: %lld frames, hand found in %lld, %lld skipped, %lld detections ignored (NaN or "
                  "outside the frame); detector %.1f ms/frame mean, %.1f median (OpenCV threads %d)\n",
                  static_cast<long long>(count_), static_cast<long long>(found_), static_cast<long long>(skipped_),
                  static_cast<long long>(ignored_), ms_.mean(), ms_.quantile(0.5), cv::getNumThreads());
    std::string s = buf;
    if (writer_ && !writer_->report().empty()) s += "digiteyes: --out " + writer_->report() + "\n";
    if (video_ && !video_->report().empty()) s += "digiteyes: --overlay-video " + video_->report() + "\n";
    return s;
  }

 private:
  void writeOverlay(const Frame& frame, const detect::HandDetection& d, bool ok) {
    cv::Mat ov;
    if (frame.image.channels() == 3)
      ov = frame.image.clone();
    else
      cv::cvtColor(frame.image, ov, cv::COLOR_GRAY2BGR);
    char status[200];
    std::snprintf(status, sizeof status, "frame %lld  %s  presence %.2f  %s %.2f  %.1f ms%s",
                  static_cast<long long>(frame.index), ok ? "hand" : "no hand", d.presence,
                  d.right() ? "right" : "left", d.handedness, d.ms, d.from_palm ? "  palm" : "");
    detect::HandDetection shown = d;
    shown.found = ok;
    detect::drawDetection(ov, shown, status);
    if (!o_.overlay_dir.empty()) {
      char name[64];
      std::snprintf(name, sizeof name, "/%06lld.png", static_cast<long long>(frame.index));
      writeImageFile(o_.overlay_dir + name, ov);
    }
    if (video_) video_->write(ov);
  }

  const DetectOpts& o_;
  std::unique_ptr<detect::HandDetector> detector_;
  std::optional<Camera> file_camera_, cam_;
  bool fit_ = false;
  HandModel model_;
  std::optional<HandState> last_fit_;
  Side last_side_ = Side::Right;
  std::unique_ptr<LineSink> writer_;
  std::unique_ptr<ImageSink> video_;  // --overlay-video
  bool stopping_ = false;
  int64_t count_ = 0, found_ = 0, skipped_ = 0, ignored_ = 0;
  BoundedSample ms_;
};

int runDetect(const DetectOpts& o) {
  checkLineSinkSpecs(o.out);  // a bad udp:// URI or host before any work
  if (o.max_frames < 0) throw InputError("--max-frames: expected a count >= 0, got " + std::to_string(o.max_frames));
  if (o.fov != 0 && !(o.fov > 1 && o.fov < 179))
    throw InputError("--fov: expected degrees in (1, 179), got " + std::to_string(o.fov));
  SourceOptions so;
  const std::string data_dir = dataPath("");
  const auto synth = synthSequenceFor(o.source, so, data_dir);
  std::unique_ptr<FrameSource> source = openAppSource(o.source, so, data_dir);
  // Outputs never destroy inputs (the source, the camera and model files).
  const std::vector<std::string> inputs = {o.source, o.camera, o.model, o.models};
  for (const auto& out : o.out) refuseOverwritingInputs("--out", out, inputs);
  refuseOverwritingInputs("--overlay-dir", o.overlay_dir, inputs);
  refuseOverwritingInputs("--overlay-video", o.overlay_video, inputs);
  std::unique_ptr<ImageSink> video;
  if (!o.overlay_video.empty()) video = std::make_unique<OverlayVideo>(o.overlay_video, overlayFps(o.overlay_fps, *source));
  DetectSession session(o, std::move(video));
  session.prepare(synth.get());

  PipelineConfig pc;
  pc.handle_signals = true;
  pc.snapshot_image = false;
  Pipeline<DetectStep>* self = nullptr;
  Pipeline<DetectStep> pipeline(
      std::move(source), pc, [&session](const Frame& f) { return session.process(f); },
      [&session, &self](const Snapshot<DetectStep>& s) {
        if (session.sink(s) && self) self->stop();
      },
      [&session, &self] { session.flush(self && self->failed()); });
  self = &pipeline;
  pipeline.start();
  PipelineSummary summary = pipeline.wait();
  if (session.count() == 0 && summary.error.empty() && summary.signal == 0)
    throw InputError(o.source + ": the source has no frames");
  if (!o.quiet) std::cerr << session.summary();
  if (!summary.error.empty()) {
    std::cerr << "digiteyes: error: " << summary.error << "\n";
    return 2;
  }
  if (summary.signal) return 128 + summary.signal;
  return 0;
}

}  // namespace

void addDetectCommand(CLI::App& app, Run& run) {
  auto o = std::make_shared<DetectOpts>();
  auto* c = app.add_subcommand("detect", "The hand detector alone: 21 keypoints per frame (MediaPipe Hands networks)");
  c->add_option("--source", o->source, "Image, image folder, video file, or URI (v4l2:/dev/video0, synth:NAME)")
      ->required();
  c->add_option("--camera", o->camera, "OpenCV calibration YAML: also fit the model in 3D (default: the folder's camera.yaml)");
  c->add_option("--fov", o->fov, "No calibration: horizontal field of view, degrees (also fits the model)")
      ->check(fovDegrees());
  c->add_option("--model", o->model, "Hand model YAML for the 3D fit (default: data/models/full-hand.yaml)");
  c->add_option("--hand", o->hand, "left or right for the fit (default: the detector's handedness)");
  c->add_option("--out", o->out, "JSON lines output, one per frame: a file, or udp://HOST:PORT (one line per datagram); "
                 "may be given more than once");
  c->add_option("--overlay-dir", o->overlay_dir, "Write each frame with the keypoints and the crop");
  auto* video = c->add_option("--overlay-video", o->overlay_video,
                              "The same overlay pictures as one video: FILE.mp4 (mp4v) or FILE.avi (MJPG)");
  c->add_option("--overlay-fps", o->overlay_fps, "--overlay-video's frame rate (default: the source's, else 30)")
      ->check(numberIn(0.001, 1000, "frames per second in (0, 1000]"))
      ->needs(video);
  c->add_option("--max-frames", o->max_frames, "Stop after N frames")
      ->check(numberIn(1, 1e9, "a number of frames, 1 or more", true));
  c->add_option("--detector-models", o->models,
                 "Folder holding palm_detection.onnx and hand_landmark.onnx (default: the shipped "
                 "data/models/mediapipe-hands)");
  c->add_flag("--no-track", o->no_track, "Run the palm detector on every frame (no crop from the last landmarks)");
  c->add_flag("--no-fit", o->no_fit, "No 3D fit even with a camera");
  c->add_flag("--quiet", o->quiet, "No summary on stderr");
  c->callback([o, &run] { run = [o]() { return runDetect(*o); }; });
}

}  // namespace digiteyes::app
