// core/session: what the `track` session (track_session.hpp), the `live`
// session (live_session.hpp) and the `detect` session share, written once: the line of a frame the
// source could not decode, the start pose from an init file, and the hand-over
// of frames to the detector thread for keypoint evidence (--detect-every).
// Runs on the pipeline's tracker thread (EvidenceFeed::prepare on main).
#pragma once

#include <cstdint>
#include <functional>
#include <deque>
#include <map>
#include <optional>
#include <memory>
#include <string>

#include <opencv2/core/mat.hpp>

#include "core/camera.hpp"
#include "core/frame.hpp"
#include "core/ik.hpp"
#include "core/init.hpp"
#include "core/model.hpp"
#include "core/output_file.hpp"
#include "core/record.hpp"
#include "core/state.hpp"
#include "core/tracker.hpp"

#include "core/detect/palm_decode.hpp"

namespace digiteyes::detect {
class DetectorWorker;
class GuidedTracker;
struct DetectorConfig;
}  // namespace digiteyes::detect

namespace digiteyes::session {

// Opens one --out: a path or a URI (app binds capture's openLineSink; empty = a file).
using LineSinkFactory = std::function<std::unique_ptr<LineSink>(const std::string& spec)>;

// A frame the source could not decode: its line holds the tracker's state,
// marked skipped, without visibility (nothing was segmented).
FrameRecord skippedFrameRecord(const Tracker& tracker, const Frame& frame);

// The picture an overlay is drawn on: a copy of the frame, in colour.
cv::Mat overlayCanvas(const cv::Mat& frame);
// An overlay picture out: DIR/NNNNNN.png (frame index) when `dir` is given,
// and the next frame of `video` when there is one.
void writeOverlayOut(const cv::Mat& overlay, int64_t index, const std::string& dir, ImageSink* video);

// The end of a run's outputs: the video completed (or, after a failure,
// discarded: none is left), then the lines closed (kept either way).
void closeOutputs(LineSink* lines, ImageSink* video, bool failed);
// Their lines for the summary ("digiteyes: --out ...", "--overlay-video
// ..."), each newline-terminated; "" when they have nothing to say.
std::string outputsReport(const LineSink* lines, const ImageSink* video);

// The model and state an init file's spec gives (a state, or the model fitted
// to its keypoints); InputError "PATH: the model could not be fitted to the
// keypoints" when the fit fails.
IkResult startFromInit(const HandModel& model, const Camera& camera, const InitSpec& spec,
                       bool try_both_hands, const IkOptions& ik, const std::string& path);

// Keypoint evidence from a detector thread of its own (a second detector; the
// guided tracker's own starts and re-acquires on the tracker thread). On every
// `every`-th tracked frame the frame is handed over (copied; latest wins);
// the tracker uses the detection of the frame it tracks if it has arrived
// (waiting at most `wait_ms`; 0 = never; kWaitWithinFramePeriod: as long as
// the frame periods of a cycle leave after the tracker's own time, below),
// else the newest of the last 4 frames moved through the motion model, else
// none. every = 0: no thread, the guided tracker tracks alone.
//
// Look-ahead (files: setPeek, the pipeline's blocking ring): on the frame
// it tracks, the feed also hands over the coming turns up to kLookahead
// places ahead that the capture thread has decoded, in the frames' order
// (never past a turn decided only at its own call), so that the detector
// works on them while the tracker is on the frames before them
// (without it the tracker waits for every detection: tracker and detector
// take turns). Every hand-over, ahead or not, is decided kLookahead frames
// before its own (whether the detector is wanted, and its crop: the
// tracker's state then), so the lines do not depend on which of the two
// happened; the detector keeps kLookahead + 1 frames waiting, so none is
// replaced.
//
// kWaitWithinFramePeriod (cameras, by default): a camera delivers a frame
// every period p (measured from the frames' capture times, the median of the
// last 9 intervals); the tracker takes t ms of its own per frame (a running
// mean); on a turn it waits for this frame's detection at most
// N (p - t) - 2 ms (N = `every`): the N frames of a cycle then take at most
// the N periods in which the camera delivers them (the frames that come
// while it waits are held by the ring, and the N - 1 frames without a
// detection catch up), so the tracker keeps the camera's rate (it never
// falls to the detector's); a detection later than that is used on the next
// frames through the motion model. (It was p - t - 2 until 2026-12-25: with
// the full landmark network on 2 cores most detections then came too late;
// docs/detection.md "Two networks", as a camera.)
constexpr int kWaitWithinFramePeriod = -1;
// That wait, in whole ms within 0..1000: N (p - t) - 2 (0 when not finite).
int cycleWaitBudgetMs(double period_ms, double own_ms, int every);

class EvidenceFeed {
 public:
  EvidenceFeed();
  ~EvidenceFeed();
  // Main thread, before the pipeline starts (a missing network file is an
  // error before any frame): starts the detector thread when every >= 1.
  void prepare(int every, int wait_ms, const detect::DetectorConfig& detector);
  bool threaded() const { return worker_ != nullptr; }
  // Before the pipeline starts (with prepare): the pipeline's peekAhead, for
  // the look-ahead above; empty = none (cameras).
  using Peek = std::function<const Frame*(std::size_t ahead)>;
  void setPeek(Peek peek) { peek_ = std::move(peek); }
  static constexpr int kLookahead = 2;
  // Tracker thread: one frame through `guided` (started); `t_ns` is the
  // frame's capture time (Frame::t_ns).
  TrackOutput track(detect::GuidedTracker& guided, const cv::Mat& image, int64_t index, int64_t t_ns = 0);
  // After the tracker thread has ended: the detector thread stops (a
  // detection in hand is finished and dropped).
  void stop();
  // Detections the tracker took as evidence (each counted once, however many
  // frames used it through the motion model) and their mean wall time.
  int64_t detectionsUsed() const { return used_; }
  // Frames handed over ahead of the tracker (the look-ahead).
  int64_t handedAhead() const { return ahead_; }
  double detectionMeanMs() const { return used_ > 0 ? used_ms_ / static_cast<double>(used_) : 0.0; }

 private:
  std::unique_ptr<detect::DetectorWorker> worker_;
  int every_ = 0, wait_ms_ = 0;
  int64_t tracked_ = 0;
  // The hand-over of tracked frame n, decided on frame n - kLookahead.
  struct Handover {
    bool wanted = false;
    std::optional<detect::HandRect> region;
    bool done = false;  // handed over ahead already
  };
  Peek peek_;
  std::map<int64_t, Handover> planned_;  // by tracked-frame count
  int64_t ahead_ = 0;
  // kWaitWithinFramePeriod: the frames' capture-time intervals and the tracker's own ms per frame.
  int64_t last_t_ns_ = -1;
  std::deque<double> intervals_ms_;
  double own_ms_ = -1;
  int waitBudgetMs() const;
  int64_t last_used_frame_ = -1, used_ = 0;
  double used_ms_ = 0;
};

}  // namespace digiteyes::session
