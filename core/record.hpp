// One frame of tracking output (or ground truth) in the JSON-lines form of
// design.md, with a writer that only ever leaves complete lines and a reader
// whose errors name the file and line. Used by track, synth and eval.
#pragma once

#include <cstdio>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

namespace digiteyes {

struct LinkVisibility {
  double visible = 1.0;                  // fraction of the link's template area visible
  std::vector<std::string> occluded_by;  // link names
  // Normalised correlation of the image and the link's template over its
  // visible pixels (-1..1); absent where too little of the link is visible.
  std::optional<double> match;
  // With a trusted hand detector on the frame: false where the link's finger
  // lies farther from the detector's keypoints than the guided tracker
  // accepts (GuideConfig::finger_disagreement); absent otherwise.
  std::optional<bool> detector_agrees;
};

struct FrameRecord {
  int64_t frame = 0;
  double t = 0;  // seconds
  std::vector<std::pair<std::string, double>> state;
  std::vector<std::pair<std::string, Eigen::Vector2d>> keypoints2d;
  std::vector<std::pair<std::string, Eigen::Vector3d>> keypoints3d;
  double residual = 0;
  std::vector<std::string> visibility_order;
  int iterations = 0;
  double ms = 0;
  bool lost = false;
  std::vector<std::pair<std::string, LinkVisibility>> links;
  std::vector<std::pair<std::string, bool>> keypoints_visible;
  bool skipped = false;           // written only when true
  std::string phase;              // written only when non-empty ("init", "track")
  std::map<std::string, double> extra;  // further numbers (latency_ms, confidence, ...)
  std::vector<std::string> events;      // e.g. occlusion events; written when non-empty

  double stateValue(const std::string& name, double fallback = 0) const;
  const Eigen::Vector2d* keypoint2d(const std::string& name) const;
  const Eigen::Vector3d* keypoint3d(const std::string& name) const;
};

// One line of JSON, no trailing newline. Non-finite numbers are a programming
// error upstream; they are written as null so the line stays valid JSON.
std::string toJsonLine(const FrameRecord& r);
// Throws InputError "<origin>: <what>" (origin is typically "file:line").
FrameRecord parseJsonLine(const std::string& line, const std::string& origin);
// Reads a whole file; a truncated (unterminated or unparsable) line is an error
// naming the file and line.
std::vector<FrameRecord> readJsonLines(const std::string& path);
// The same, with each record's line number (for messages that name the line).
struct NumberedRecord {
  int line = 0;
  FrameRecord record;
};
std::vector<NumberedRecord> readNumberedJsonLines(const std::string& path);

// Where JSON lines go, one complete line per write: a file (JsonLinesWriter
// below) or one datagram per line (capture/udp_sink.hpp, `--out
// udp://HOST:PORT`). Thread-bound: one thread writes, close() after the last.
class LineSink {
 public:
  virtual ~LineSink() = default;
  void write(const FrameRecord& r) { writeRaw(toJsonLine(r)); }
  virtual void writeRaw(const std::string& json_line) = 0;  // one line, without its newline
  virtual void close() = 0;
  // The name given (--out's path or URI), for messages.
  virtual const std::string& name() const = 0;
  // A line for the run's summary ("" = nothing to say): lines dropped, send errors.
  virtual std::string report() const { return ""; }
};

// Several sinks as one (`--out FILE --out udp://HOST:PORT`): each line to
// each, in the order given; its report joins theirs.
class LineTee : public LineSink {
 public:
  explicit LineTee(std::vector<std::unique_ptr<LineSink>> sinks);
  void writeRaw(const std::string& json_line) override;
  void close() override;  // closes every sink, then rethrows the first failure
  const std::string& name() const override { return name_; }
  std::string report() const override;

 private:
  std::vector<std::unique_ptr<LineSink>> sinks_;
  std::string name_;
};

// Appends complete lines to a file, flushing each; write failures (disk full)
// throw InputError naming the file. A file the writer created and never wrote
// a line to is removed when it closes (a run that failed before its first
// line leaves no empty output behind). Thread-bound.
class JsonLinesWriter : public LineSink {
 public:
  explicit JsonLinesWriter(const std::string& path);
  ~JsonLinesWriter();
  JsonLinesWriter(const JsonLinesWriter&) = delete;
  JsonLinesWriter& operator=(const JsonLinesWriter&) = delete;
  void writeRaw(const std::string& json_line) override;
  void close() override;
  const std::string& name() const override { return path_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::FILE* f_ = nullptr;
  bool created_ = false;  // the file did not exist before: removed if the run ends with nothing in it
  bool wrote_ = false;
};

// --out's sinks: `open_one` for each spec (empty: a JsonLinesWriter on the
// path; capture/line_sinks.hpp's openLineSink also takes udp://), a LineTee
// when there are several; InputError when a spec is given twice.
std::unique_ptr<LineSink> openLineSinks(const std::vector<std::string>& specs,
                                        const std::function<std::unique_ptr<LineSink>(const std::string&)>& open_one);

}  // namespace digiteyes
