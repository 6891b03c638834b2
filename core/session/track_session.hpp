// core/session/track_session: the tracker side of `digiteyes track`: set up
// at the first frame (the camera, the model, the start from an init file, a
// synth folder's truth or the hand detector, the templates), then one record
// per frame through the guided tracker (with the detector thread's evidence,
// session_parts.hpp), the overlays, the JSON lines to a LineSink, and the
// run's summary. app/cmd_track.cpp parses the options into a
// TrackSessionConfig and wires source, session and pipeline
// (capture/pipeline.hpp).
//
// Threads: the constructor, prepare(), flush() and summary() run on main
// (flush after the pipeline's tracker thread has ended); process() and sink()
// on the tracker thread only.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "core/bounded_sample.hpp"
#include "core/camera.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/frame.hpp"
#include "core/init.hpp"
#include "core/model.hpp"
#include "core/output_file.hpp"
#include "core/record.hpp"
#include "core/session/session_parts.hpp"
#include "core/tracker.hpp"

namespace digiteyes::session {

struct TrackSessionConfig {
  std::string source;                 // the source as given, for messages
  bool live = false;                  // a camera or synth: source (lines carry `dropped`)
  std::vector<std::string> folder_files;  // an image folder's files, to name a bad frame
  std::string model_path;             // decided by app (--model, the synth's, the folder's, the default)
  std::string hand;                   // --hand ("" = as fitted)
  std::string camera_path;            // --camera, else the folder's camera.yaml ("" = none)
  std::optional<Camera> synth_camera;  // a synth: source's camera (without --camera and --fov)
  double fov = 0;                     // --fov (wins over a folder's camera file)
  // The start: `init` is a file, "detect", or "" (then the synth: source's
  // first pose, else the folder's truth.jsonl, else the detector).
  std::string init;
  std::optional<std::map<std::string, double>> synth_start;  // a synth: source's frame 0
  std::string truth_path;             // a synth folder's truth.jsonl ("" = none)
  bool fit_shape = false;
  bool refine_init = false;           // --refine-init: the start pose snapped onto the first frame (core/align_refine)
  bool quiet = false;
  std::string templates_in, templates_out;
  std::vector<std::string> out;       // --out, each a file or a URI (none = no lines written)
  LineSinkFactory open_out;           // one --out; empty: a JsonLinesWriter
  std::string overlay_dir;            // --overlay-dir ("" = none)
  std::unique_ptr<ImageSink> overlay_video;  // --overlay-video (nullptr = none)
  int max_frames = 0;
  TrackerConfig tracker;
  // --threads 0: tracker.threads is chosen again here by
  // automaticTrackerThreads, which needs to know whether the detector thread
  // looks ahead (only the session does).
  bool tracker_threads_auto = false;
  // Completes the tracker's settings once the model is final (--order).
  std::function<void(TrackerConfig&, const HandModel&)> configure;
  bool detector = false;              // --detector on
  detect::DetectorConfig detector_config;   // starts and re-acquisitions (--detector-models)
  // The detector thread's networks (--evidence-models); nullopt: detector_config's.
  std::optional<detect::DetectorConfig> evidence_config;
  int detect_every = 0, detector_wait_ms = 0;
  // The pipeline's look at the coming frames (Pipeline::peekAhead, tracker
  // thread): the detector thread's look-ahead (EvidenceFeed); empty = none.
  EvidenceFeed::Peek peek;
  detect::GuideConfig guide;          // keep_side and detect_every are set here
  // Called after each line written (tracker thread): lines so far, their rate.
  std::function<void(int64_t lines, double fps)> progress;
};

// One frame's outcome on the tracker thread; `have` is false for frames past
// --max-frames (still in the ring when the stop came), which write nothing.
struct TrackStep {
  bool have = false;
  FrameRecord rec;
};

// The pipeline's figures the summary uses.
struct RunFigures {
  double wall_s = 0;
  uint64_t dropped = 0;
  std::string policy;
  int64_t captured = 0;
  double read_ms = 0;  // capture thread CPU in read()
};

class TrackSession {
 public:
  explicit TrackSession(TrackSessionConfig cfg);
  ~TrackSession();
  // What can be decided before the source streams (the model, the camera
  // file, the initial pose's file, the outputs): errors before a device starts.
  void prepare();
  // Tracker thread.
  TrackStep process(const Frame& frame);
  // Tracker thread, after the result is published. Returns true when
  // --max-frames lines are written (the caller stops the pipeline).
  bool sink(const TrackStep& step, double latency_ms, uint64_t drops);
  // Main thread, after the tracker thread has ended: the detector thread
  // stops (its last detection is dropped), then the outputs close. After a
  // failure (`failed`) the JSON lines written are kept, the video is discarded.
  void flush(bool failed = false);
  int64_t count() const { return count_; }
  bool started() const { return guided_ && guided_->started(); }
  const std::string& waitingWhy() const { return waiting_why_; }
  std::string summary(const RunFigures& ps) const;

 private:
  double elapsed() const;
  void setUp(const Frame& frame);
  void startFromDetector(const Frame& frame);
  void writeOverlay(const Frame& frame, const TrackOutput& out, const FrameRecord& rec);

  TrackSessionConfig o_;
  TrackerConfig cfg_;
  HandModel model_;
  std::optional<Camera> file_camera_;
  std::optional<InitSpec> init_spec_;
  std::map<std::string, double> init_named_;
  std::string init_origin_;
  std::unique_ptr<LineSink> writer_;
  bool init_from_detector_ = false;
  std::unique_ptr<detect::HandDetector> detector_;  // made on main, then handed to guided_ (tracker thread)
  EvidenceFeed evidence_;                           // the detector thread (--detect-every N >= 1)
  // Tracker thread.
  Camera cam_;
  std::unique_ptr<detect::GuidedTracker> guided_;
  std::string waiting_why_;
  bool told_waiting_ = false;
  int waiting_ = 0;
  bool stopping_ = false;
  int64_t count_ = 0;
  int lost_ = 0, skipped_ = 0;
  BoundedSample tracker_ms_, latency_ms_;  // bounded: flat memory on endless runs
  std::chrono::steady_clock::time_point t0_ = std::chrono::steady_clock::now();  // set-up done
  double setup_ms_ = 0;     // the tracker's set-up on the first frame (templates)
  double last_line_s_ = 0;  // t0_ -> the last line written
};

}  // namespace digiteyes::session
