// core/session/live_session: the tracker side of `digiteyes live`: the one object that owns the tracker
// (a detect::GuidedTracker: the layered-template Tracker with the hand
// detector beside it for re-acquisition; without --detector, the Tracker
// alone). The pipeline's tracker thread calls process() once per frame; the
// ui talks to it only through the command queue, whose commands are applied
// at the start of the next frame (or, while a file source is frozen, as soon
// as they arrive); and it answers with an immutable LiveResult that the
// pipeline publishes to its latest-value slot for the view.
//
// Phases: kInit shows a frozen frame while the user aligns the model (the ui
// sends the pose it is editing as kSetPose, so --out can follow it); kAutoAlign
// runs the hand detector on that frame and fits the model to it (the pose, and
// before the first capture the model's side, that the ui then adopts; it runs
// once by itself on the first frozen frame when the detector is on and no
// --init was given; its answer has a latest-value slot of its own,
// alignAnswer(), because a frozen file source publishes no snapshot until it
// moves on); kCapture captures the templates from the frame shown at
// the pose given, and tracking starts (like `track`, the capture frame is
// tracked first); kReset goes back to kInit on the newest frame.
// kFreeze/kUnfreeze pause: a file source then waits (back-pressure keeps every
// frame), a live source keeps running.
//
// Threads: the constructor (which loads the detector's networks, so that a
// missing file is an error before the window opens) and flush() run on main
// (flush after the pipeline's tracker thread has ended); process() and sink()
// on the tracker thread, which owns the detector from then on; commands(),
// notices() and alignAnswer() are thread-safe.
//
// No GL, window or capture code: app/live_view.cpp wires it to the pipeline
// (capture/pipeline.hpp) and the view (ui/). The shared parts with `track`
// (skipped frames, the start from an init file, the detector thread's
// evidence) are in session_parts.hpp.
#pragma once

#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/bounded_sample.hpp"
#include "core/camera.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/frame.hpp"
#include "core/init.hpp"
#include "core/model.hpp"
#include "core/record.hpp"
#include "core/session/session_parts.hpp"
#include "core/state.hpp"
#include "core/templates.hpp"
#include "core/warp.hpp"

namespace digiteyes {
struct TrackerConfig;
struct TrackOutput;
}  // namespace digiteyes
namespace digiteyes::detect {
class GuidedTracker;
class HandDetector;
}  // namespace digiteyes::detect

namespace digiteyes::session {

struct LiveCommand {
  enum class Type { kSetPose, kCapture, kReset, kFreeze, kUnfreeze, kAutoAlign, kQuit };
  Type type = Type::kSetPose;
  HandState state;  // kSetPose, kCapture, kReset: the pose the ui shows
  // kAutoAlign: detect the hand on the frame shown (frozen first, if it was
  // live), fit the model; the answer comes in LiveSession::alignAnswer().
};

// ui -> tracker thread. push() takes a short lock and never waits for the tracker.
class CommandQueue {
 public:
  void push(LiveCommand c);
  std::vector<LiveCommand> takeAll();
  // Waits until a command arrives or `timeout` passes (tracker thread).
  void waitFor(std::chrono::milliseconds timeout);

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::deque<LiveCommand> queue_;  // guarded by mutex_
};

enum class LivePhase { kInit, kTrack };
const char* livePhaseName(LivePhase p);

// What the tracker thread publishes for one frame (in a pipeline Snapshot,
// which carries the frame itself). Immutable once published.
struct LiveResult {
  LivePhase phase = LivePhase::kInit;
  bool frozen = false;
  cv::Mat shown;  // the frame to show instead of the snapshot's (the frozen one); shared buffer
  int64_t shown_index = -1;  // its frame index
  bool tracked = false;      // this frame went through the tracker
  HandState state;           // tracked, or the pose of the last kSetPose
  bool lost = false;
  double residual = 0, confidence = 0;
  int iterations = 0;
  std::vector<int> order;
  std::vector<LinkWarp> warps;
  std::vector<bool> keypoint_visible;
  double tracker_ms = 0;                         // the tracker's time for this frame
  std::shared_ptr<const TemplateSet> templates;  // the captured set (nullptr before)
  std::shared_ptr<const HandModel> model;        // decided at the first frame
  Camera camera;                                 // decided at the first frame
  std::shared_ptr<const FrameRecord> record;     // the JSON line of a tracked frame (for the sink)
  uint64_t commands_applied = 0;  // commands seen so far: the ui knows when its commands landed
  uint64_t captures = 0;          // template captures so far
  int reacquisitions = 0;         // tracking restarted from the detector so far
  int64_t tracked_frames = 0;     // frames tracked so far (the capture frame included)
  // Frames tracked per second over about the last second of tracking (the
  // time the source was held frozen left out); 0 before two frames.
  double track_fps = 0;
  // What the refinement of the captured pose did (core/align_refine), one HUD
  // line; empty before a capture or with --no-refine.
  std::string refine_message;
  bool refine_accepted = false;  // refined, or kept because it was on the hand already (not a warning)
};

// What the auto-alignments did (kAutoAlign, and the one at the start), as of
// the last attempt. Immutable once published.
struct AlignAnswer {
  uint64_t attempts = 0;  // so far
  uint64_t commands = 0;  // kAutoAlign commands applied so far (the ui knows when its own landed)
  uint64_t aligns = 0;    // successes so far
  bool ok = false;        // the last attempt found a hand and fitted the model
  std::string message;    // what it did, one HUD line
  int64_t frame = -1;     // the frame it ran on
  HandState pose;         // the last success's pose, for `model` (the ui's editor adopts both)
  std::shared_ptr<const HandModel> model;  // mirrored to the detected hand before the first capture
};

struct LiveSessionConfig {
  std::string model_path;  // required (app decides: --model, the synth's, the folder's, the default)
  std::string hand, init_path, camera_path;
  std::optional<Camera> camera;  // used when camera_path is empty (a synth: source's camera)
  double fov_deg = 60;
  bool camera_from_folder = false;  // camera_path was found beside the frames, not given
  bool live_source = false;
  double settle_s = 0.5;   // live: show frames this long before freezing (auto exposure)
  std::vector<std::string> out;  // --out, each a path or a URI
  std::function<std::unique_ptr<LineSink>(const std::string&)> open_out;  // one --out; empty: a JsonLinesWriter
  std::string record_dir;  // --record
  std::shared_ptr<const TrackerConfig> tracker;  // required
  // Completes the tracker's settings once the model is final (the visibility
  // order of --order needs it); runs on the tracker thread at the first
  // capture (an auto-alignment before it may mirror the model).
  std::function<void(TrackerConfig&, const HandModel&)> configure;
  // --detector on: auto-alignment (kAutoAlign; at the start without --init)
  // and re-acquisition while tracking. Off: the pure method, as before.
  bool detector = false;
  detect::DetectorConfig detector_config;  // the networks (--detector-models, else the shipped ones)
  // The detector thread's networks (--evidence-models); nullopt: detector_config's.
  std::optional<detect::DetectorConfig> evidence_config;
  // Keypoint evidence from a detector thread on every N-th tracked frame
  // (--detect-every, session_parts.hpp EvidenceFeed); 0 = none.
  int detect_every = 0, detector_wait_ms = 0;
  // The guided tracker's evidence settings (pose_start_trust: --evidence;
  // the alignment the user captures at is a given pose); keep_side is set here.
  detect::GuideConfig guide;
  // A capture refines the pose given (a drag, --init) from the frame first
  // (core/align_refine); the detector's own alignment (a, not dragged since)
  // is refined too when refine_detector_pose. --no-refine: neither.
  bool refine = true;
  bool refine_detector_pose = false;
};

class LiveSession {
 public:
  explicit LiveSession(LiveSessionConfig cfg);
  ~LiveSession();

  CommandQueue& commands() { return commands_; }
  // Tracker thread: one frame. Throws InputError on bad input (camera size, init file).
  LiveResult process(const Frame& frame);
  // Tracker thread, after publishing: writes the frame's JSON lines (and, with
  // --record, the frame). `image` is the frame's pixels.
  void sink(const LiveResult& result, const cv::Mat& image, double latency_ms, uint64_t drops);
  // Main thread, after the tracker thread ended: closes the files.
  void flush();
  // Notices for the HUD decided at set-up (camera from a default field of view...).
  // Valid after the first result.
  std::vector<std::string> notices() const;
  // The last auto-alignment's answer (nullptr before the first attempt). Any thread.
  std::shared_ptr<const AlignAnswer> alignAnswer() const;
  // Tracker thread: how long, ms, the session held a file or synth: source
  // frozen between two steady-clock times (ns): left out of latencies and rates.
  double heldMs(int64_t from_ns, int64_t to_ns) const;
  // Main thread, after flush(): the tracked frames' count, rate and latency
  // (time held frozen left out), a few lines for the terminal.
  std::string summary() const;
  int64_t trackedFrames() const { return tracked_; }

 private:
  void setUp(const Frame& frame);
  void apply(const LiveCommand& c, const Frame& frame);
  LiveResult step(const Frame& frame, bool have_frame);
  void autoAlign(bool at_start);
  void publishAlign(const std::string& message);
  TrackOutput trackFrame(const cv::Mat& image, int64_t index, int64_t t_ns);
  detect::HandDetector* detector();
  FrameRecord poseRecord(const HandState& s, int64_t index, double t_s) const;
  void capture(const cv::Mat& image, int64_t index, double t_s, const HandState& s, bool detector_pose);
  // Through the init file's form and back (what `track --init DIR/init.json` reads).
  HandState asInitFile(const HandState& s) const;
  void writeInitLine(const std::string& event);
  void recordFrame(const cv::Mat& image, const FrameRecord& rec);
  LiveResult resultFor(const TrackOutput* out) const;
  void countTracked(bool lost);
  double trackingClockS() const;  // seconds since the first capture, held time left out

  LiveSessionConfig cfg_;
  CommandQueue commands_;
  // Tracker-thread state.
  std::shared_ptr<const HandModel> model_;
  Side loaded_side_ = Side::Right;  // the model's side as loaded (--model, --hand)
  Camera camera_;
  std::unique_ptr<detect::HandDetector> detector_;  // until the first capture; then guided_'s
  std::unique_ptr<detect::GuidedTracker> guided_;   // made at the first capture (the side is final)
  bool set_up_ = false;
  LivePhase phase_ = LivePhase::kInit;
  bool frozen_ = false;
  bool hold_armed_ = false;      // frozen and the frame shown then is published: hold the next
  bool settle_pending_ = false;  // live: freeze once the camera has run settle_s
  bool quit_ = false;
  cv::Mat frozen_image_;
  int64_t frozen_index_ = -1;
  double frozen_t_s_ = 0;
  HandState pose_;
  std::shared_ptr<const TemplateSet> templates_;
  std::string refine_message_;  // the last capture's refinement, for the HUD
  bool refine_accepted_ = false;
  uint64_t commands_applied_ = 0, captures_ = 0;
  bool align_at_start_ = false;  // the detector on, no --init: auto-align the first frozen frame
  AlignAnswer align_;            // the next answer to publish
  int reacquisitions_seen_ = 0;
  std::optional<std::chrono::steady_clock::time_point> first_frame_time_;
  EvidenceFeed evidence_;  // the detector thread (--detect-every N >= 1)
  std::unique_ptr<LineSink> out_;
  std::unique_ptr<JsonLinesWriter> record_out_;
  int64_t recorded_ = 0;
  // Holds of a frozen file or synth: source (steady ns), and what was tracked.
  std::vector<std::pair<int64_t, int64_t>> held_ns_;
  int64_t held_total_ns_ = 0;
  int64_t capture_start_ns_ = -1;  // the first capture
  int64_t tracked_ = 0, lost_ = 0, skipped_ = 0;
  double last_tracked_s_ = 0;         // trackingClockS() at the last tracked frame
  std::deque<double> recent_track_s_;  // trackingClockS() of the frames of the last second
  double track_fps_ = 0;
  BoundedSample latency_ms_;  // tracked frames, capture -> result, held time left out
  mutable std::mutex notices_mutex_;
  std::vector<std::string> notices_;  // guarded by notices_mutex_
  mutable std::mutex align_mutex_;
  std::shared_ptr<const AlignAnswer> align_published_;  // guarded by align_mutex_
};

// {"state": {...}} (the --init format) for a state.
std::string stateJson(const HandModel& model, const HandState& s);

}  // namespace digiteyes::session
