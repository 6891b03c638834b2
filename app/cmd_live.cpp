// digiteyes live: registers the command; the run loop is app/live_view.cpp.
// (Separate files: the tracker's options need core/tracker.hpp, the loop the
// window and GL headers.)
#include <memory>

#include "app/commands.hpp"
#include "app/common.hpp"
#include "app/live_view.hpp"
#include "app/tracking_options.hpp"
#include "core/tracker.hpp"

namespace digiteyes::app {

namespace {
struct LiveCommandOptions {
  LiveViewOptions view;
  TrackingOptions tracking;
  bool no_refine = false;
};
}  // namespace

void addLiveCommand(CLI::App& app, Run& run) {
  auto all = std::make_shared<LiveCommandOptions>();
  LiveViewOptions* o = &all->view;
  auto* c = app.add_subcommand(
      "live", "Track a hand live in a window: click-drag initialisation, template overlays");
  c->add_option("--source", o->source,
                "Camera or file URI (v4l2:/dev/video0, libcamera:0, an image folder, a video file, "
                "synth:NAME); "
                "default: the first camera found");
  c->add_option("--camera", o->camera,
                "OpenCV calibration YAML (default: the folder's camera.yaml, else --fov)");
  c->add_option("--fov", o->fov, "Without a calibration: horizontal field of view, degrees")
      ->check(fovDegrees())
      ->capture_default_str();
  c->add_option("--model", o->model, "Hand model YAML (default: data/models/full-hand.yaml)");
  c->add_option("--hand", o->hand, "left or right (default: as in the model)");
  c->add_option(
      "--init", o->init,
      "Start initialisation from this pose (JSON: state or keypoints; `s` saves one); "
      "default: the hand detector's fit to the first frame (a: again), else the model's pose");
  c->add_option(
      "--out", o->out,
      "JSON lines, one per tracked frame and one per initialisation step (\"phase\": \"init\"): a file, "
      "or udp://HOST:PORT (one line per datagram); may be given more than once");
  c->add_option("--record", o->record,
                "Record the tracked frames, camera.yaml, init.json and live.jsonl into DIR "
                "(replay: digiteyes track "
                "--source DIR --init DIR/init.json)");
  auto* save_dir =
      c->add_option("--save-dir", o->save_dir, "Where `s` writes the screenshot, templates and state")
          ->capture_default_str();
  c->add_flag("--test-mode", o->test_mode,
              "For scripts: GL debug output, fail (exit 4) on any GL error, JSON events on stdout");
  c->add_flag("--exit-at-end", o->exit_at_end,
              "Quit when a file source ends (default: keep showing the last frame)");
  c->add_option("--window-pos", o->window_pos, "Window position X Y")->expected(2);
  c->add_flag("--no-refine", all->no_refine,
                                "A capture (space) takes the pose as aligned; default: a dragged or --init pose "
                                "is first snapped onto the hand in the frame (docs/live-view.md)");
  o->source_options.add(*c);  // --fps, --loop: the options and code of `track`
  all->tracking.add(*c);
  c->callback([all, save_dir, &run] {
    all->view.save_dir_given = save_dir->count() > 0;
    all->view.refine = !all->no_refine;
    run = [all]() {
      all->view.detector = all->tracking.detectorOn();  // InputError unless on|off
      all->view.detector_models = all->tracking.detector_models;
      all->view.evidence_models = all->tracking.evidence_models;
      all->view.detector_flip = all->tracking.detector_flip;
      if (all->view.detector) {
        all->view.detect_every = all->tracking.detectEvery();  // InputError outside 0..1000
        all->view.detector_wait_ms = all->tracking.detectorWaitMs(true);  // within the frame period, as a camera
        all->tracking.applyGuide(all->view.guide);  // InputError on a bad --evidence
      }
      auto cfg = std::make_shared<const TrackerConfig>(
          all->tracking.config());  // InputError on bad values
      return runLiveView(all->view, cfg, [all](TrackerConfig& tc, const HandModel& m) {
        all->tracking.applyOrder(tc, m);  // as `track` does, once the model is known
      });
    };
  });
}

}  // namespace digiteyes::app
