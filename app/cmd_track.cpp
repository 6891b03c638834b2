// digiteyes track: the tracker headless on any source, one JSON line per frame.
#include <filesystem>
#include <iostream>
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
  TrackingOptions tracking;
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
  SourceOptions so;
  auto source = openSource(o.source, so);
  source->start();
  Frame frame;
  auto status = source->read(frame, std::chrono::milliseconds(5000));
  if (status == ReadStatus::kEnd) throw InputError(o.source + ": the source has no frames");
  if (status == ReadStatus::kError) throw InputError(source->error());
  if (status == ReadStatus::kTimeout) throw InputError(o.source + ": no frame within 5 s");
  if (frame.image.empty()) throw InputError(o.source + ": first frame is unreadable (" + frame.note + ")");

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

  Tracker tracker(model, cam, cfg);
  if (!o.templates_in.empty()) {
    tracker.setState(init_state);
    tracker.setTemplates(loadTemplates(o.templates_in));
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
  std::vector<double> ms_all;
  auto t0 = std::chrono::steady_clock::now();
  HandState held = init_state;
  int64_t index = 0;
  while (true) {
    FrameRecord rec;
    if (frame.skipped || frame.image.empty()) {
      // An unreadable frame: say so in its line, keep the state.
      std::cerr << "\ndigiteyes: warning: frame " << frame.index << " skipped: " << frame.note << "\n";
      TrackOutput held_out;
      held_out.state = tracker.state();
      rec = tracker.record(held_out, frame.index, frame.t_ns * 1e-9);
      rec.skipped = true;
      rec.links.clear();
      rec.keypoints_visible.clear();
      ++skipped;
    } else {
      try {
        TrackOutput out = tracker.track(frame.image);
        rec = tracker.record(out, frame.index, frame.t_ns * 1e-9);
        ms_sum += out.timings.total_ms;
        ms_all.push_back(out.timings.total_ms);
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
    ++index;
    double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (!o.quiet) progress(count, total, count / std::max(el, 1e-9));
    if (o.max_frames > 0 && count >= o.max_frames) break;
    status = source->read(frame, std::chrono::milliseconds(5000));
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
                 count, lost, skipped, count ? ms_sum / std::max<size_t>(ms_all.size(), 1) : 0,
                 ms_all.empty() ? 0 : ms_all[ms_all.size() / 2], count / std::max(el, 1e-9));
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
  o->tracking.add(*c);
  c->callback([o, &run] { run = [o]() { return runTrack(*o); }; });
}

}  // namespace digiteyes::app
