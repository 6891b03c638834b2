// core/session/detect_session: the worker side of `digiteyes detect`: the
// hand detector alone on each frame (21 keypoints, presence, handedness,
// times), with a camera also the model fitted to the keypoints (state,
// keypoints3d, scorable by `eval`), the JSON lines to a LineSink, the
// overlays (PNG folder, ImageSink video) and the summary. app/cmd_detect.cpp
// parses the options into a DetectSessionConfig and wires source, session and
// pipeline (capture/pipeline.hpp).
//
// Threads: the constructor, prepare(), flush() and summary() on main (flush
// after the pipeline's tracker thread has ended); process() and sink() on
// the pipeline's tracker thread only.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/bounded_sample.hpp"
#include "core/camera.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/frame.hpp"
#include "core/model.hpp"
#include "core/output_file.hpp"
#include "core/record.hpp"
#include "core/session/session_parts.hpp"
#include "core/state.hpp"

namespace digiteyes::session {

struct DetectSessionConfig {
  std::string source;                  // the source as given, for messages
  detect::DetectorConfig detector;     // the networks, and `track` (--no-track off)
  std::string camera_path;             // --camera, else the folder's camera.yaml ("" = none)
  std::optional<Camera> synth_camera;  // a synth: source's camera
  double fov = 0;                      // --fov (wins over a camera file)
  bool fit = true;                     // the 3D fit when there is a camera (--no-fit: off)
  std::string model_path;              // for the fit (decided by app)
  std::string hand;                    // --hand for the fit ("" = the detector's handedness)
  std::vector<std::string> out;        // --out, each a file or a URI
  LineSinkFactory open_out;            // one --out; empty: a JsonLinesWriter
  std::string overlay_dir;             // --overlay-dir ("" = none)
  std::unique_ptr<ImageSink> overlay_video;  // --overlay-video (nullptr = none)
  int max_frames = 0;
};

// One frame's outcome; `have` is false past --max-frames (nothing written).
struct DetectStep {
  bool have = false;
  FrameRecord rec;
};

class DetectSession {
 public:
  explicit DetectSession(DetectSessionConfig cfg);
  ~DetectSession();
  // The networks, the camera file, the model, the outputs: errors before the source streams.
  void prepare();
  DetectStep process(const Frame& frame);
  // Returns true when --max-frames lines are written (the caller stops the pipeline).
  bool sink(const DetectStep& step);
  // After a failure the lines written are kept, the video is discarded.
  void flush(bool failed);
  int64_t count() const { return count_; }
  std::string summary() const;

 private:
  void writeOverlay(const Frame& frame, const detect::HandDetection& d, bool ok);

  DetectSessionConfig o_;
  std::unique_ptr<detect::HandDetector> detector_;
  std::optional<Camera> file_camera_, cam_;
  bool fit_ = false;
  HandModel model_;
  std::optional<HandState> last_fit_;
  Side last_side_ = Side::Right;
  std::unique_ptr<LineSink> writer_;
  bool stopping_ = false;
  int64_t count_ = 0, found_ = 0, skipped_ = 0, ignored_ = 0;
  BoundedSample ms_;
};

}  // namespace digiteyes::session
