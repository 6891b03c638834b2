// digiteyes detect: the hand detector alone (core/detect) on any source, one
// JSON line per frame: the 21 keypoints2d, presence, handedness and times; with
// a camera (--camera, --fov or a folder's camera.yaml) also the model fitted to
// the keypoints (state, keypoints3d), so that the detector alone can be scored
// by `digiteyes eval` beside the tracker.
//
// Options are parsed here and wired: the source (capture/), the session
// (core/session/detect_session: detection, fit, records, overlays, summary)
// and the pipeline (capture/pipeline.hpp: capture thread -> ring -> the
// detector on the pipeline's worker thread), as in `track`; a single image
// file is one frame.
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <optional>
#include <string>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "capture/pipeline.hpp"
#include "app/source_schemes.hpp"
#include "capture/line_sinks.hpp"
#include "capture/overlay_video.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"
#include "core/session/detect_session.hpp"

namespace digiteyes::app {

namespace {

struct DetectOpts {
  std::vector<std::string> out;  // --out, each a file or udp://HOST:PORT
  std::string source, camera, model, hand, overlay_dir, overlay_video, models;
  double fov = 0;
  double overlay_fps = 0;  // --overlay-fps; 0 = the source's, else OverlayVideo::kDefaultFps
  int max_frames = 0;
  bool no_track = false, no_fit = false, quiet = false, flip = false;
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
  session::DetectSessionConfig sc;
  sc.source = o.source;
  sc.detector = detectorConfig(o.models, o.flip);
  sc.detector.track = !o.no_track;
  sc.camera_path = o.camera.empty() ? folderFile(o.source, "camera.yaml") : o.camera;
  if (synth) sc.synth_camera = synth->camera();
  sc.fov = o.fov;
  sc.fit = !o.no_fit;
  sc.model_path = modelPathFor(o.model, synth.get(), o.source);  // a synth folder names its model
  sc.hand = o.hand;
  sc.out = o.out;
  sc.open_out = [](const std::string& spec) { return openLineSink(spec); };  // a file or udp://
  sc.overlay_dir = o.overlay_dir;
  sc.overlay_video = overlayVideoFor(o.overlay_video, o.overlay_fps, *source);
  sc.max_frames = o.max_frames;
  session::DetectSession session(std::move(sc));
  session.prepare();

  PipelineConfig pc;
  pc.handle_signals = true;
  pc.snapshot_image = false;
  using session::DetectStep;
  Pipeline<DetectStep>* self = nullptr;
  Pipeline<DetectStep> pipeline(
      std::move(source), pc, [&session](const Frame& f) { return session.process(f); },
      [&session, &self](const Snapshot<DetectStep>& s) {
        if (session.sink(s.result) && self) self->stop();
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
                 "The hand detector's networks: full or lite (MediaPipe Hands' 2022 landmark networks, "
                 "shipped), 2020 (the default, data/models/mediapipe-hands), or a folder holding "
                 "palm_detection.onnx and hand_landmark.onnx");
  c->add_flag("--detector-flip", o->flip, kDetectorFlipHelp);
  c->add_flag("--no-track", o->no_track, "Run the palm detector on every frame (no crop from the last landmarks)");
  c->add_flag("--no-fit", o->no_fit, "No 3D fit even with a camera");
  c->add_flag("--quiet", o->quiet, "No summary on stderr");
  c->callback([o, &run] { run = [o]() { return runDetect(*o); }; });
}

}  // namespace digiteyes::app
