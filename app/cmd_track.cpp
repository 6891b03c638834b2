// digiteyes track: the tracker headless on any source, one JSON line per frame.
// Options are parsed here and wired: the source (capture/), the session
// (core/session/track_session: set-up, tracking, records, overlays, summary)
// and the pipeline (capture/pipeline.hpp).
//
// Every source goes through the pipeline, the same path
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

#include "app/commands.hpp"
#include "app/common.hpp"
#include "capture/pipeline.hpp"
#include "app/source_cli.hpp"
#include "app/source_schemes.hpp"
#include "app/tracking_options.hpp"
#include "capture/line_sinks.hpp"
#include "capture/overlay_video.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"
#include "core/kinematics.hpp"
#include "core/session/track_session.hpp"

namespace digiteyes::app {

namespace {

struct TrackOpts {
  std::vector<std::string> out;  // --out, each a file or udp://HOST:PORT
  std::string source, camera, model, hand, init, overlay_dir, overlay_video, templates_in, templates_out, size;
  double fov = 0;
  double overlay_fps = 0;      // --overlay-fps; 0 = the source's, else OverlayVideo::kDefaultFps
  double stall_timeout_s = 5;  // live sources: no frame for this long ends the run
  int max_frames = 0;
  bool fit_shape = false;
  bool no_detector_ahead = false;
  bool refine_init = false;
  bool quiet = false;
  SourceCliOptions source_cli;  // --fps, --loop (shared with `live`)
  TrackingOptions tracking;
};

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

session::RunFigures figures(const PipelineSummary& ps) {
  return {ps.wall_s, ps.dropped, ps.policy, ps.captured, ps.read_ms};
}

// The progress bar is on the terminal: a message must start on a new line.
bool progressShown(const TrackOpts& o) { return !o.quiet && isatty(STDERR_FILENO); }

int runTrack(const TrackOpts& o) {
  checkLineSinkSpecs(o.out);  // a bad udp:// URI or host before any work
  SourceOptions so;
  if (!o.size.empty()) {
    const cv::Size size = parseImageSize(o.size);  // the same WIDTHxHEIGHT rules as synth's and fit's
    so.width = size.width;
    so.height = size.height;
  }
  if (!(o.stall_timeout_s > 0 && o.stall_timeout_s <= 3600))
    throw InputError("--stall-timeout: expected seconds in (0, 3600], got " + std::to_string(o.stall_timeout_s));
  o.source_cli.apply(so);  // --fps
  // Folders: the gray conversion the tracker would do first (bit for bit the
  // same) done on the capture thread, beside the tracking; an overlay needs
  // the colour frames, and so does the hand detector (its networks see colour).
  so.gray = o.overlay_dir.empty() && o.overlay_video.empty() && !o.tracking.detectorOn();
  const std::string data_dir = dataPath("");
  const auto synth = synthSequenceFor(o.source, so, data_dir);
  std::unique_ptr<FrameSource> source = openAppSource(o.source, so, data_dir);
  const bool live = source->isLive();
  source = o.source_cli.wrap(std::move(source), !live || so.realtime, o.source, so, data_dir);  // --loop

  // Outputs never destroy inputs (the source folder or file, the files the run reads).
  const std::vector<std::string> inputs = {o.source, o.camera, o.model, o.init, o.templates_in,
                                           o.tracking.detector_models, o.tracking.evidence_models};
  for (const auto& out : o.out) refuseOverwritingInputs("--out", out, inputs);
  for (const auto& [opt, path] : {std::pair<const char*, const std::string&>{"--overlay-dir", o.overlay_dir},
                                  {"--overlay-video", o.overlay_video},
                                  {"--templates-out", o.templates_out}})
    refuseOverwritingInputs(opt, path, inputs);
  // Folder sequences made by `digiteyes synth` carry camera.yaml, model.yaml and truth.jsonl.
  session::TrackSessionConfig sc;
  sc.source = o.source;
  sc.live = live;
  if (std::filesystem::is_directory(o.source)) sc.folder_files = listImageFolder(o.source);
  sc.model_path = modelPathFor(o.model, synth.get(), o.source);
  sc.hand = o.hand;
  sc.camera_path = o.camera.empty() ? folderFile(o.source, "camera.yaml") : o.camera;
  if (synth) {
    sc.synth_camera = synth->camera();
    const auto named = stateToNamed(synth->model(), synth->frame(0).state);
    sc.synth_start = std::map<std::string, double>(named.begin(), named.end());
  }
  sc.fov = o.fov;
  sc.init = o.init;
  sc.truth_path = folderFile(o.source, "truth.jsonl");
  sc.fit_shape = o.fit_shape;
  sc.refine_init = o.refine_init;
  sc.quiet = o.quiet;
  sc.templates_in = o.templates_in;
  sc.templates_out = o.templates_out;
  sc.out = o.out;
  sc.open_out = [](const std::string& spec) { return openLineSink(spec); };  // a file or udp://
  sc.overlay_dir = o.overlay_dir;
  sc.overlay_video = overlayVideoFor(o.overlay_video, o.overlay_fps, *source);
  sc.max_frames = o.max_frames;
  sc.tracker = o.tracking.config();  // InputError on bad values
  sc.tracker_threads_auto = o.tracking.threads == 0;
  sc.configure = [&o](TrackerConfig& tc, const HandModel& m) { o.tracking.applyOrder(tc, m); };
  sc.detector = o.tracking.detectorOn();  // InputError unless on|off
  if (sc.detector) {
    sc.detector_config = detectorConfig(o.tracking.detector_models, o.tracking.detector_flip);
    sc.evidence_config =
        evidenceConfig(o.tracking.evidence_models, o.tracking.detector_models, o.tracking.detector_flip);
    sc.detect_every = o.tracking.detectEvery();  // InputError outside 0..1000
    sc.detector_wait_ms = o.tracking.detectorWaitMs(live);  // files wait for each frame's own detection
  }
  o.tracking.applyGuide(sc.guide);
  if (!o.quiet) sc.progress = [&o](int64_t n, double fps) { progress(n, o.max_frames, fps); };
  using session::TrackStep;
  Pipeline<TrackStep>* self = nullptr;
  // Files: the detector thread starts on coming frames (a blocking ring; a
  // live source's ring gives none).
  if (!o.no_detector_ahead)
    sc.peek = [&self](std::size_t ahead) { return self ? self->peekAhead(ahead) : nullptr; };
  session::TrackSession session(std::move(sc));
  session.prepare();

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
  Pipeline<TrackStep> pipeline(
      std::move(source), pc, [&session](const Frame& f) { return session.process(f); },
      [&session, &self](const Snapshot<TrackStep>& s) {
        if (session.sink(s.result, s.latency_ms, s.drops) && self) self->stop();
      },
      [&session, &self] { session.flush(self && self->failed()); });
  self = &pipeline;
  pipeline.start();  // throws InputError when the device cannot stream
  PipelineSummary summary = pipeline.wait();  // rethrows a tracker-thread failure (bad frame, disk full)

  if (session.count() == 0 && summary.error.empty() && summary.signal == 0)
    throw InputError(o.source + ": the source has no frames");
  if (!session.started() && summary.error.empty() && summary.signal == 0) {
    if (!o.quiet) std::cerr << session.summary(figures(summary));
    throw InputError(o.source + ": the hand detector found no hand to start from in " +
                     std::to_string(session.count()) + (session.count() == 1 ? " frame (" : " frames (last: ") +
                     session.waitingWhy() + "); pass --init FILE to start from a pose");
  }
  if (!summary.error.empty() && !told.load()) {
    std::lock_guard<std::mutex> lock(err_mutex);
    std::cerr << (progressShown(o) ? "\n" : "") << "digiteyes: error: " << summary.error << "\n";
  }
  if (!o.quiet) {
    if (isatty(STDERR_FILENO) && summary.error.empty()) std::fprintf(stderr, "\n");
    std::cerr << session.summary(figures(summary));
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
  c->add_flag("--refine-init", o->refine_init,
              "Take --init as rough: snap it onto the hand in the first frame before the templates are "
              "captured (as `live` does after a drag; docs/live-view.md)");
  c->add_option("--out", o->out,
                 "JSON lines output, one per frame (with latency_ms: capture -> result): a file, or udp://HOST:PORT "
                 "(one line per datagram); may be given more than once");
  c->add_option("--overlay-dir", o->overlay_dir, "Write each frame with the segmentation, templates and skeleton");
  auto* video = c->add_option("--overlay-video", o->overlay_video,
                              "The same overlay pictures as one video: FILE.mp4 (mp4v) or FILE.avi (MJPG)");
  c->add_option("--overlay-fps", o->overlay_fps, "--overlay-video's frame rate (default: the source's, else 30)")
      ->check(numberIn(0.001, 1000, "frames per second in (0, 1000]"))
      ->needs(video);
  c->add_option("--max-frames", o->max_frames, "Stop after N frames")
      ->check(numberIn(1, 1e9, "a number of frames, 1 or more", true));
  c->add_option("--size", o->size, "Cameras and synth: the capture size WIDTHxHEIGHT, 32 to 8192 px a side (default: 640x480 when offered)");
  c->add_option("--stall-timeout", o->stall_timeout_s,
                 "Cameras and synth: end the run with an error when no frame comes for this many seconds (default 5)");
  c->add_option("--templates-in", o->templates_in, "Load templates instead of capturing them from the first frame");
  c->add_option("--templates-out", o->templates_out, "Save the captured templates");
  c->add_flag("--quiet", o->quiet, "No progress or summary on stderr");
  c->add_flag("--no-detector-ahead", o->no_detector_ahead,
              "Files: hand a frame to the detector thread only when the tracker gets to it, not while it is on "
              "the frames before (the lines are the same; slower: tracker and detector take turns)");
  o->source_cli.add(*c);  // --fps, --loop
  o->tracking.add(*c);
  c->callback([o, &run] { run = [o]() { return runTrack(*o); }; });
}

}  // namespace digiteyes::app
