// digiteyes track: the tracker headless on any source, one JSON line per frame.
#include <atomic>
#include <csignal>
#include <filesystem>
#include <iostream>
#include <random>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "app/tracking_options.hpp"
#include "capture/source.hpp"
#include "core/draw.hpp"
#include "core/error.hpp"
#include "core/ik.hpp"
#include "core/init.hpp"
#include "core/record.hpp"
#include "core/tracker.hpp"

namespace digiteyes::app {

namespace {

struct TrackOpts {
  std::string source, camera, model, hand, init, out, overlay_dir, templates_in, templates_out;
  double fov = 0;
  int max_frames = 0;
  bool fit_shape = false;
  bool quiet = false;
  bool loop = false;
  TrackingOptions tracking;
};

// SIGINT/SIGTERM end the run after the current frame's line, so the output
// holds complete lines only and the summary is printed; SA_RESETHAND lets a
// second signal kill the default way.
std::atomic<int> g_stop_signal{0};
void onStopSignal(int sig) { g_stop_signal.store(sig, std::memory_order_relaxed); }
struct StopOnSignals {
  struct sigaction old_int {}, old_term {};
  StopOnSignals() {
    g_stop_signal.store(0);
    struct sigaction sa {};
    sa.sa_handler = onStopSignal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART | SA_RESETHAND;
    sigaction(SIGINT, &sa, &old_int);
    sigaction(SIGTERM, &sa, &old_term);
  }
  ~StopOnSignals() {
    sigaction(SIGINT, &old_int, nullptr);
    sigaction(SIGTERM, &old_term, nullptr);
  }
};

// Folder sequences made by `digiteyes synth` carry camera.yaml and truth.jsonl.
std::string siblingFile(const std::string& source, const std::string& name) {
  std::filesystem::path p(source);
  if (std::filesystem::is_directory(p) && std::filesystem::exists(p / name)) return (p / name).string();
  return "";
}

void progress(int done, int total, double fps) {
  if (!isatty(STDERR_FILENO)) return;
  const int width = 30;
  int filled = total > 0 ? std::min(width, done * width / total) : (done / 4) % (width + 1);
  std::fprintf(stderr, "\r[%-*s] %d%s%s  %.1f frames/s ", width, std::string(filled, '#').c_str(), done,
               total > 0 ? "/" : "", total > 0 ? std::to_string(total).c_str() : "", fps);
  std::fflush(stderr);
}

int runTrack(const TrackOpts& o) {
  TrackerConfig cfg = o.tracking.config();
  StopOnSignals stop_on_signals;
  SourceOptions so;
  auto source = openSource(o.source, so);
  source->start();
  Frame frame;
  // In 100 ms slices, so a signal is noticed promptly while a live source
  // waits; a source that gives nothing for 5 s has stalled.
  auto readNext = [&]() {
    for (int waited_ms = 100;; waited_ms += 100) {
      const ReadStatus st = source->read(frame, std::chrono::milliseconds(100));
      if (st != ReadStatus::kTimeout || g_stop_signal.load() != 0 || waited_ms >= 5000) return st;
    }
  };
  auto status = readNext();
  if (status == ReadStatus::kEnd) throw InputError(o.source + ": the source has no frames");
  if (status == ReadStatus::kError) throw InputError(source->error());
  if (status == ReadStatus::kTimeout) throw InputError(o.source + ": no frame within 5 s");
  // A skipped frame's image holds no pixels of its own: never initialise on it.
  if (frame.skipped || frame.image.empty())
    throw InputError(o.source + ": first frame is unreadable (" + frame.note + ")");

  std::string cam_path = o.camera.empty() ? siblingFile(o.source, "camera.yaml") : o.camera;
  if (cam_path.empty() && !(o.fov > 0))
    throw InputError("no camera: pass --camera FILE (OpenCV calibration YAML; `digiteyes calibrate` makes one) or --fov DEG");
  Camera cam = cam_path.empty() || o.fov > 0 ? cameraFromOptions("", o.fov, frame.image.cols, frame.image.rows)
                                             : loadCamera(cam_path);
  HandModel model = loadModelForHand(o.model.empty() ? defaultModelPath() : o.model, o.hand);

  // Initial state: --init, or the first truth line of a synthetic sequence.
  HandState init_state;
  std::string init_path = o.init;
  if (init_path.empty()) {
    std::string truth = siblingFile(o.source, "truth.jsonl");
    if (truth.empty()) throw InputError("no initial pose: pass --init FILE (state or keypoints JSON)");
    auto rec = readJsonLines(truth);
    if (rec.empty()) throw InputError(truth + ": no lines");
    std::map<std::string, double> named(rec[0].state.begin(), rec[0].state.end());
    init_state = stateFromNamed(model, named, HandState::rest(model), truth + ":1");
  } else {
    IkOptions ik;
    ik.fit_shape = o.fit_shape;
    IkResult r = initialState(model, cam, loadInit(init_path), o.hand.empty(), ik);
    model = r.model;
    init_state = r.state;
    if (!r.ok) throw InputError(init_path + ": the model could not be fitted to the keypoints");
    if (!o.quiet && !loadInit(init_path).hasState())
      std::cerr << "digiteyes: fitted " << (model.side == Side::Left ? "left" : "right") << " hand to "
                << init_path << ", rms " << r.rms << (loadInit(init_path).keypoints3d.empty() ? " px" : " mm") << "\n";
  }

  o.tracking.applyOrder(cfg, model);
  Tracker tracker(model, cam, cfg);
  if (!o.templates_in.empty()) {
    tracker.setState(init_state);
    TemplateSet loaded = loadTemplates(o.templates_in);
    checkTemplatesFit(loaded, static_cast<int>(model.links.size()), cam.width, cam.height,
                      std::clamp(cfg.pyramid_levels, 1, 5), o.templates_in);
    tracker.setTemplates(std::move(loaded));
  } else {
    tracker.initialise(frame.image, init_state);
  }
  if (!o.templates_out.empty()) saveTemplates(tracker.templates(), o.templates_out);

  std::unique_ptr<JsonLinesWriter> writer;
  if (!o.out.empty()) writer = std::make_unique<JsonLinesWriter>(o.out);
  if (!o.overlay_dir.empty()) std::filesystem::create_directories(o.overlay_dir);
  const int total = o.max_frames;
  int count = 0, lost = 0, skipped = 0;
  double ms_sum = 0;
  // Tracker times for the median: a uniform sample of fixed size (exact up to
  // kTimeSample frames), so memory stays flat on endless runs.
  constexpr size_t kTimeSample = 1 << 16;
  std::vector<double> ms_all;
  int64_t timed = 0;
  std::mt19937_64 sample_rng(1);
  auto addTime = [&](double ms) {
    ms_sum += ms;
    ++timed;
    if (ms_all.size() < kTimeSample) {
      ms_all.push_back(ms);
    } else {
      const auto k = std::uniform_int_distribution<int64_t>(0, timed - 1)(sample_rng);
      if (k < static_cast<int64_t>(kTimeSample)) ms_all[static_cast<size_t>(k)] = ms;
    }
  };
  // --loop: frame numbers and times continue across passes over the source.
  int64_t frame_offset = 0, t_offset_ns = 0, last_index = -1, last_t_ns = 0;
  auto t0 = std::chrono::steady_clock::now();
  while (true) {
    FrameRecord rec;
    if (frame.skipped || frame.image.empty()) {
      // An unreadable frame: say so in its line, keep the state.
      std::cerr << "\ndigiteyes: warning: frame " << frame.index << " skipped: " << frame.note << "\n";
      TrackOutput held_out;
      held_out.state = tracker.state();
      rec = tracker.record(held_out, frame.index + frame_offset, (frame.t_ns + t_offset_ns) * 1e-9);
      rec.skipped = true;
      rec.links.clear();
      rec.keypoints_visible.clear();
      ++skipped;
    } else {
      try {
        TrackOutput out = tracker.track(frame.image);
        rec = tracker.record(out, frame.index + frame_offset, (frame.t_ns + t_offset_ns) * 1e-9);
        addTime(out.timings.total_ms);
        if (out.lost) ++lost;
        if (!o.overlay_dir.empty()) {
          cv::Mat ov = frame.image.channels() == 3 ? frame.image.clone() : cv::Mat();
          if (ov.empty()) cv::cvtColor(frame.image, ov, cv::COLOR_GRAY2BGR);
          char status_line[160];
          std::snprintf(status_line, sizeof status_line, "frame %lld  %s  residual %.2f  conf %.2f  %d it  %.1f ms",
                        (long long)frame.index, out.lost ? "LOST" : "tracking", out.residual, out.confidence,
                        out.iterations, out.timings.total_ms);
          drawTrackOverlay(ov, model, cam, out.state, out.order, out.lost, status_line);
          char name[64];
          std::snprintf(name, sizeof name, "/%06lld.png", (long long)frame.index);
          if (!cv::imwrite(o.overlay_dir + name, ov)) throw InputError(o.overlay_dir + name + ": cannot write overlay");
        }
      } catch (const InputError& e) {
        throw InputError(o.source + ": frame " + std::to_string(frame.index) + ": " + e.what());
      }
    }
    if (writer) writer->write(rec);
    ++count;
    last_index = frame.index;
    last_t_ns = frame.t_ns;
    double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!o.quiet) progress(count, total, count / std::max(el, 1e-9));
    if (g_stop_signal.load() != 0) break;
    if (o.max_frames > 0 && count >= o.max_frames) break;
    status = readNext();
    if (status == ReadStatus::kEnd && o.loop && !source->isLive()) {
      source->stop();
      source = openSource(o.source, so);
      source->start();
      const int64_t period_ns = last_index > 0 ? last_t_ns / last_index : 33'333'333;
      frame_offset += last_index + 1;
      t_offset_ns += last_t_ns + period_ns;
      status = readNext();
    }
    if (g_stop_signal.load() != 0 && status != ReadStatus::kFrame) break;
    if (status == ReadStatus::kEnd) break;
    if (status == ReadStatus::kError) throw InputError(source->error());
    if (status == ReadStatus::kTimeout) throw InputError(o.source + ": no frame for 5 s (stalled source)");
  }
  source->stop();
  if (writer) writer->close();
  std::sort(ms_all.begin(), ms_all.end());
  double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!o.quiet) {
    if (isatty(STDERR_FILENO)) std::fprintf(stderr, "\n");
    std::fprintf(stderr, "digiteyes: %d frames, %d lost, %d skipped; tracker %.2f ms/frame mean, %.2f median; %.1f frames/s\n",
                 count, lost, skipped, timed ? ms_sum / static_cast<double>(timed) : 0,
                 ms_all.empty() ? 0 : ms_all[ms_all.size() / 2], count / std::max(el, 1e-9));
  }
  if (const int sig = g_stop_signal.load()) {
    // Said even with --quiet: the run did not reach the end of the source.
    std::fprintf(stderr, "digiteyes: interrupted by %s after %d frames; every frame up to there is in the output\n",
                 sig == SIGINT ? "SIGINT" : sig == SIGTERM ? "SIGTERM" : "a signal", count);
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
  c->add_option("--fov", o->fov, "No calibration: horizontal field of view, degrees");
  c->add_option("--model", o->model, "Hand model YAML (default: data/models/full-hand.yaml)");
  c->add_option("--hand", o->hand, "left or right (default: as fitted, or as in the model)");
  c->add_option("--init", o->init, "Initial pose JSON: state, keypoints3d or keypoints2d (default: the folder's truth.jsonl frame 0)");
  c->add_flag("--fit-shape", o->fit_shape, "With keypoints3d: fit the link lengths too");
  c->add_option("--out", o->out, "JSON lines output, one per frame");
  c->add_option("--overlay-dir", o->overlay_dir, "Write each frame with the segmentation, templates and skeleton");
  c->add_option("--max-frames", o->max_frames, "Stop after N frames");
  c->add_option("--templates-in", o->templates_in, "Load templates instead of capturing them from the first frame");
  c->add_option("--templates-out", o->templates_out, "Save the captured templates");
  c->add_flag("--quiet", o->quiet, "No progress or summary on stderr");
  c->add_flag("--loop", o->loop, "Files and folders: start again at the end (until --max-frames or a signal)");
  o->tracking.add(*c);
  c->callback([o, &run] { run = [o]() { return runTrack(*o); }; });
}

}  // namespace digiteyes::app
