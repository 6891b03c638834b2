// Evaluation of a tracking output against ground truth (both JSON lines of
// design.md): per-DOF RMS and max error, 2D and 3D keypoint errors, lost
// frames and jitter, each keypoint measure split by the truth's
// keypoints_visible; a readable table, JSON, and PNG plots (plot.hpp).
// Pure functions; used by `digiteyes eval` and by tests.
#pragma once

#include <string>
#include <vector>

#include "core/record.hpp"

namespace digiteyes {

// Summary of a set of non-negative errors. Median and 95th percentile
// interpolate linearly between order statistics (numpy's default).
struct ErrorStats {
  int count = 0;
  double mean = 0, median = 0, p95 = 0, max = 0, rms = 0;
};
ErrorStats errorStats(std::vector<double> v);

struct DofError {
  std::string name;  // a joint, palm_tx/ty/tz, or palm_rotation (angle between the quaternions)
  std::string unit;  // "rad" or "mm"
  int count = 0;
  double rms = 0, max = 0;
};

struct SplitStats {
  ErrorStats all, visible, occluded;
};

// Per-frame values for the plots (NaN where a frame is lost or a value absent).
struct EvalSeries {
  std::vector<double> frame;
  std::vector<std::string> dof_names;                // as in EvalResult::dofs
  std::vector<std::vector<double>> truth, estimate;  // [dof][frame]; palm_rotation: 0 / the error
  std::vector<double> kp2d_visible, kp2d_occluded;   // mean 2D error per frame, px
  std::vector<double> kp3d_all;                      // mean 3D error per frame, mm
};

// A keypoint's systematic 2D offset from the truth, in the hand's own terms:
// the median over the evaluated frames of the offset's component along the
// bone into the keypoint (from its parent in design.md's 21-point convention:
// the wrist's from the wrist toward the middle MCP; the MCPs' and the thumb
// CMC's from the wrist; + = distal) and across it (+ = the bone's direction
// turned 90 degrees clockwise as the image is seen, x right and y down), each in percent
// of the truth's wrist-to-middle-MCP distance in that frame. A detector that
// reads a hand smaller than it is shows negative `along` on every finger
// joint; a tracker bent by it the same. Only for keypoints the truth has with
// their parent, the wrist and the middle MCP.
struct KeypointBias {
  std::string name;
  int count = 0;
  double along_pct = 0, across_pct = 0;
  double median_px = 0;  // the keypoint's median 2D error
};

struct EvalResult {
  std::string truth_path, track_path;
  int frames = 0;            // frames in both files
  int lost_frames = 0;       // track frames marked lost or skipped
  int evaluated_frames = 0;  // the others: errors are over these
  std::vector<DofError> dofs;
  SplitStats kp2d_px, kp3d_mm;
  std::vector<KeypointBias> kp2d_bias;  // in design.md's order; empty when the truth lacks the hand's axis
  // design.md keypoint names the track has and the truth lacks: not scored.
  std::vector<std::string> unscored_keypoints;
  SplitStats jitter_px;        // |k(f+1) - 2 k(f) + k(f-1)| of the track, px/frame^2
  SplitStats truth_jitter_px;  // the same of the truth (the motion's own acceleration)
  EvalSeries series;
};

// Matches the files line by line (the same `frame` numbers in the same order)
// and evaluates. Throws InputError naming the file and line for malformed
// lines, a truncated last line, different frame counts or numbers, DOF names
// that the truth does not have, and keypoint names that are neither the
// truth's nor design.md's (a design.md keypoint the truth lacks is listed in
// unscored_keypoints and not scored).
EvalResult evaluateFiles(const std::string& truth_path, const std::string& track_path);

// NumberedRecord, readNumberedJsonLines: core/record.hpp.
EvalResult evaluate(const std::vector<NumberedRecord>& truth, const std::string& truth_path,
                    const std::vector<NumberedRecord>& track, const std::string& track_path);

std::string formatEvalTable(const EvalResult& r);
std::string evalToJson(const EvalResult& r);  // pretty-printed, newline-terminated
// Writes joints.png, palm_translation.png, palm_rotation.png (when present),
// errors.png into `dir` (created); returns the paths written.
std::vector<std::string> writeEvalPlots(const EvalResult& r, const std::string& dir,
                                        const std::string& title_note = "");

}  // namespace digiteyes
