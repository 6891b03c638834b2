// capture_probe: exercises a real source through the capture thread and ring
// (or the whole app pipeline) and checks what arrives. The VM tests run it
// against vivid and vimc (tests/vm/guest_checks.sh); it works on any camera.
//
//   capture_probe --source v4l2:/dev/video0 --width 640 --height 480 --format yuyv --frames 60
//       checks: sequence numbers and timestamps strictly increase, consecutive
//       frames differ (unless --static-ok), the size is as asked, none undecodable.
//   capture_probe --source ... --expect-error "unsupported size"
//       passes when opening fails with a message containing the text.
//   capture_probe --source ... --pipeline --frames 100 --out run.jsonl
//       the app pipeline with a trivial tracker (mean intensity) and a JSON-lines
//       sink; afterwards every line of run.jsonl must parse. --frames 0 runs
//       until the source ends; a source error exits 3 with its message.
//   capture_probe --suite --capture-node /dev/video0 --output-node /dev/video1 [--libcamera]
//       the VM's checks in one process (each process start costs seconds under
//       QEMU's emulation), one "@@RESULT <check> PASS|FAIL <message>" line each.
// Exit: 0 passed, 1 a check failed, 2 open failed, 3 the source failed mid-stream.
#include <atomic>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <memory>
#include <sstream>

#include <CLI/CLI.hpp>
#include <opencv2/core.hpp>

#include "capture/pipeline.hpp"
#include "capture/capture_thread.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"
#include "core/record.hpp"

namespace {

using namespace digiteyes;

struct Outcome {
  int code = 0;  // exit-code meaning, see the file comment
  std::string message;
};
Outcome pass(const std::string& m) { return {0, m}; }
Outcome failed(const std::string& m) { return {1, m}; }

struct CaptureCheck {
  std::string source;
  SourceOptions options;
  int frames = 60;
  double timeout_s = 60;
  bool static_ok = false;
  std::string expect_in_description;
};

// Opens the source; on failure returns the message in `error`.
std::unique_ptr<FrameSource> tryOpen(const std::string& uri, const SourceOptions& so, std::string& error) {
  try {
    return openSource(uri, so);
  } catch (const InputError& e) {
    error = e.what();
    return nullptr;
  }
}

Outcome runCapture(const CaptureCheck& c) {
  std::string error;
  auto src = tryOpen(c.source, c.options, error);
  if (!src) return {2, "open failed: " + error};
  const std::string desc = src->description();
  std::cout << "opened: " << desc << std::endl;
  if (!c.expect_in_description.empty() && desc.find(c.expect_in_description) == std::string::npos)
    return failed("'" + desc + "' does not contain '" + c.expect_in_description + "'");
  const int w = src->width(), h = src->height();
  FrameRing ring(2, src->isLive() ? RingPolicy::kLatestWins : RingPolicy::kBlocking, [&](CapturedFrame& s) {
    if (w > 0) s.frame.image.create(h, w, CV_8UC3);
  });
  CaptureThread capture(std::move(src), ring, CaptureThreadConfig{});
  try {
    capture.start();
  } catch (const InputError& e) {
    return {2, std::string("start failed: ") + e.what()};
  }
  const auto t0 = std::chrono::steady_clock::now();
  int64_t got = 0, skipped = 0, identical = 0, seq_bad = 0, t_bad = 0, size_bad = 0;
  uint64_t first_seq = 0, last_seq = 0, seq_gaps = 0;
  int64_t first_t = 0, last_t = 0;
  double max_latency_ms = 0;
  cv::Mat prev;
  std::string end_note;
  bool ended = false;
  while (c.frames == 0 || got < c.frames) {
    if (std::chrono::steady_clock::now() - t0 > std::chrono::duration<double>(c.timeout_s)) break;
    CapturedFrame* cf = ring.waitFront(std::chrono::milliseconds(200));
    if (!cf) continue;
    const Frame& f = cf->frame;
    if (f.end_of_stream) {
      end_note = f.note;
      ended = true;
      ring.pop();
      break;
    }
    max_latency_ms = std::max(max_latency_ms, static_cast<double>(steadyNowNs() - cf->capture_ns) * 1e-6);
    if (f.skipped) ++skipped;
    if (c.options.width > 0 && (f.image.cols != c.options.width || f.image.rows != c.options.height)) ++size_bad;
    if (got > 0) {
      if (f.sequence <= last_seq) ++seq_bad;
      if (f.t_ns <= last_t) ++t_bad;
      seq_gaps += f.sequence - last_seq - 1;
      if (!f.skipped && prev.size() == f.image.size() && cv::norm(prev, f.image, cv::NORM_L1) == 0) ++identical;
    } else {
      first_seq = f.sequence;
      first_t = f.t_ns;
    }
    last_seq = f.sequence;
    last_t = f.t_ns;
    f.image.copyTo(prev);
    ++got;
    ring.pop();
  }
  ring.cancel();  // we stop consuming: the end marker must not wait for room
  capture.stop();
  const CaptureStats st = capture.stats();
  const double span_s = static_cast<double>(last_t - first_t) * 1e-9;
  char buf[400];
  std::snprintf(buf, sizeof buf,
                "%lld frames (sequence %llu..%llu, %llu skipped by the driver, %llu dropped by the ring), %.1f fps "
                "by timestamps, max latency %.1f ms, %lld undecodable, %lld unchanged",
                static_cast<long long>(got), static_cast<unsigned long long>(first_seq),
                static_cast<unsigned long long>(last_seq), static_cast<unsigned long long>(seq_gaps),
                static_cast<unsigned long long>(st.drops), got > 1 && span_s > 0 ? (got - 1) / span_s : 0.0,
                max_latency_ms, static_cast<long long>(skipped), static_cast<long long>(identical));
  const std::string stats = buf;
  std::cout << stats << std::endl;
  if (ended && !end_note.empty()) return {3, "error: " + end_note};
  if (c.frames > 0 && got < c.frames)
    return failed("got " + std::to_string(got) + " of " + std::to_string(c.frames) + " frames" +
                  (ended ? " (stream ended)" : " (timeout)"));
  if (seq_bad) return failed(std::to_string(seq_bad) + " sequence numbers did not increase; " + stats);
  if (t_bad) return failed(std::to_string(t_bad) + " timestamps did not increase; " + stats);
  if (identical && !c.static_ok) return failed(std::to_string(identical) + " frames unchanged; " + stats);
  if (size_bad) return failed(std::to_string(size_bad) + " frames of the wrong size; " + stats);
  if (skipped) return failed(std::to_string(skipped) + " frames undecodable; " + stats);
  return pass(desc + ": " + stats);
}

Outcome expectError(const std::string& uri, const SourceOptions& so, const std::string& text) {
  std::string error;
  auto src = tryOpen(uri, so, error);
  if (src) return failed("opened " + src->description() + ", expected an error mentioning '" + text + "'");
  if (error.find(text) == std::string::npos) return failed("the error '" + error + "' does not mention '" + text + "'");
  return pass(error);
}

Outcome checkJsonLines(const std::string& path, int min_lines) {
  try {
    auto recs = readJsonLines(path);  // throws on a truncated or unparsable line
    for (size_t i = 1; i < recs.size(); ++i)
      if (recs[i].frame <= recs[i - 1].frame)
        return failed(path + ": frame numbers do not increase at line " + std::to_string(i + 1));
    if (static_cast<int>(recs.size()) < min_lines)
      return failed(path + ": " + std::to_string(recs.size()) + " lines, fewer than " + std::to_string(min_lines));
    return pass(path + ": " + std::to_string(recs.size()) + " complete lines");
  } catch (const InputError& e) {
    return failed(e.what());
  }
}

struct PipelineCheck {
  std::string source;
  SourceOptions options;
  int frames = 100;  // 0 = until the source ends
  std::string out;
  std::string ready_file;  // created once ready_after frames are written
  int ready_after = 0;
};

Outcome runPipeline(const PipelineCheck& c) {
  std::string error;
  auto src = tryOpen(c.source, c.options, error);
  if (!src) return {2, "open failed: " + error};
  std::cout << "opened: " << src->description() << std::endl;
  std::unique_ptr<JsonLinesWriter> writer;
  if (!c.out.empty()) writer = std::make_unique<JsonLinesWriter>(c.out);
  PipelineConfig pc;
  pc.snapshot_image = false;
  int64_t written = 0;  // tracker thread only
  Pipeline<FrameRecord>* self = nullptr;
  Pipeline<FrameRecord> pipeline(
      std::move(src), pc,
      [](const Frame& f) {
        FrameRecord r;
        r.frame = f.index;
        r.t = static_cast<double>(f.t_ns) * 1e-9;
        r.residual = f.skipped ? 0 : cv::mean(f.image)[0];
        r.skipped = f.skipped;
        return r;
      },
      [&](const Snapshot<FrameRecord>& s) {
        FrameRecord r = s.result;
        r.extra["latency_ms"] = s.latency_ms;
        if (writer) writer->write(r);
        ++written;
        if (written == c.ready_after && !c.ready_file.empty()) std::fclose(std::fopen(c.ready_file.c_str(), "w"));
        if (written == c.frames && self) self->stop();
      },
      [&] {
        if (writer) writer->close();
      });
  self = &pipeline;
  try {
    pipeline.start();
  } catch (const InputError& e) {
    return {2, std::string("start failed: ") + e.what()};
  }
  PipelineSummary s = pipeline.wait();
  std::printf("pipeline ended at monotonic %.3f s\n", static_cast<double>(steadyNowNs()) * 1e-9);
  std::cout << s.text();
  std::string stats = s.text();
  for (char& ch : stats)
    if (ch == '\n') ch = ';';
  if (!c.out.empty()) {
    Outcome lines = checkJsonLines(c.out, 1);
    if (lines.code) return failed("output not valid: " + lines.message);
    if (!s.error.empty()) return {3, "error: " + s.error + " (" + lines.message + ")"};
  }
  if (!s.error.empty()) return {3, "error: " + s.error};
  if (c.frames > 0 && s.processed < c.frames)
    return failed("processed " + std::to_string(s.processed) + " of " + std::to_string(c.frames) + " frames");
  if (s.latency.count != s.processed) return failed("latency not measured for every frame");
  if (!c.out.empty()) {
    Outcome lines = checkJsonLines(c.out, c.frames);
    if (lines.code) return lines;
  }
  return pass(stats);
}

int report(const Outcome& o) {
  std::cout << (o.code == 0 ? "PASS: " : o.code == 1 ? "FAIL: " : "") << o.message << std::endl;
  return o.code;
}

// The VM's in-process checks; see guest_checks.sh for the ones that need
// their own process (device listing, device removal).
int runSuite(const std::string& cap, const std::string& out_node, bool libcamera) {
  int fails = 0;
  auto result = [&](const std::string& name, const Outcome& o) {
    std::string m = o.message;
    for (char& ch : m)
      if (ch == '\n') ch = ' ';
    std::cout << "@@RESULT " << name << " " << (o.code == 0 ? "PASS" : "FAIL") << " " << m << std::endl;
    if (o.code) ++fails;
  };
  auto step = [](const std::string& name) {
    std::printf("probe: [%.2f s] %s\n", static_cast<double>(steadyNowNs()) * 1e-9, name.c_str());
    std::fflush(stdout);
  };
  SourceOptions vga;
  vga.width = 640;
  vga.height = 480;
  vga.fps = 25;

  step("v4l2_yuyv_60");
  CaptureCheck yuyv{"v4l2:" + cap, vga, 60, 60, false, "640x480 YUYV"};
  yuyv.options.format = "yuyv";
  result("v4l2_yuyv_60", runCapture(yuyv));

  step("v4l2_mjpeg_fallback");
  std::string notes;
  CaptureCheck mjpeg{"v4l2:" + cap, vga, 10, 60, false, "YUYV"};
  mjpeg.options.format = "mjpeg";
  mjpeg.options.log = [&](const std::string& m) {
    std::cout << "note: " << m << std::endl;
    notes += m + " ";
  };
  Outcome o = runCapture(mjpeg);
  if (o.code == 0 && notes.find("MJPG not offered") == std::string::npos)
    o = failed("captured, but no note that MJPG was not offered (notes: '" + notes + "')");
  else if (o.code == 0)
    o = pass(notes + "| " + o.message);
  result("v4l2_mjpeg_fallback", o);

  if (libcamera) {
    step("libcamera_vimc_30");
    SourceOptions lc;  // vimc's pipeline needs widths that are multiples of 3 x its sensor's
    lc.width = 960;
    lc.height = 540;
    result("libcamera_vimc_30", runCapture({"libcamera:0", lc, 30, 120, true, "960x540"}));
  }

  step("pipeline_vivid_100");
  result("pipeline_vivid_100", runPipeline({"v4l2:" + cap, vga, 100, "/tmp/pipeline.jsonl", "", 0}));

  step("errors");
  result("error_no_device", expectError("v4l2:/dev/video42", {}, "v4l2:/dev/video42: no such device"));
  if (out_node.empty())
    result("error_not_capture", failed("vivid's output node is missing (VIVID_ARGS should have node_types=0x101)"));
  else
    result("error_not_capture", expectError("v4l2:" + out_node, {}, "v4l2:" + out_node + ": not a video capture device"));
  SourceOptions odd;
  odd.width = 1000;
  odd.height = 700;
  result("error_unsupported_size", expectError("v4l2:" + cap, odd, "v4l2:" + cap + ": unsupported size 1000x700"));
  step("suite done");
  return fails ? 1 : 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"capture_probe: capture from a source and check what arrives"};
  std::string source, format, expect_error, expect_description, out, check_jsonl, ready_file, cap_node, out_node;
  int width = 0, height = 0, frames = 60, min_lines = 1, ready_after = 0;
  double fps = 0, timeout_s = 60;
  bool pipeline = false, static_ok = false, suite = false, libcamera = false;
  app.add_option("--source", source, "Source URI");
  app.add_option("--width", width);
  app.add_option("--height", height);
  app.add_option("--fps", fps);
  app.add_option("--format", format, "yuyv, mjpeg, nv12, grey");
  app.add_option("--frames", frames, "Frames to capture (0 = until the source ends)");
  app.add_option("--timeout", timeout_s, "Seconds before giving up");
  app.add_option("--expect-error", expect_error, "Pass when opening fails with this text");
  app.add_option("--expect-description", expect_description, "Text the negotiated description must contain");
  app.add_flag("--static-ok", static_ok, "Allow consecutive identical frames (still test patterns)");
  app.add_flag("--pipeline", pipeline, "Run the app pipeline instead of the bare capture thread");
  app.add_option("--out", out, "JSON-lines output (pipeline)");
  app.add_option("--ready-file", ready_file, "Pipeline: create this file once --ready-after frames are written");
  app.add_option("--ready-after", ready_after);
  app.add_option("--check-jsonl", check_jsonl, "Only check that every line of this file parses");
  app.add_option("--min-lines", min_lines);
  app.add_flag("--suite", suite, "Run the VM's in-process checks");
  app.add_option("--capture-node", cap_node, "Suite: vivid's capture node");
  app.add_option("--output-node", out_node, "Suite: vivid's output node");
  app.add_flag("--libcamera", libcamera, "Suite: include the libcamera (vimc) check");
  CLI11_PARSE(app, argc, argv);

  if (suite) return runSuite(cap_node.empty() ? "/dev/video0" : cap_node, out_node, libcamera);
  if (!check_jsonl.empty()) return report(checkJsonLines(check_jsonl, min_lines));
  SourceOptions so;
  so.width = width;
  so.height = height;
  so.fps = fps;
  so.format = format;
  so.log = [](const std::string& m) { std::cout << "note: " << m << std::endl; };
  if (!expect_error.empty()) return report(expectError(source, so, expect_error));
  try {
    if (pipeline) return report(runPipeline({source, so, frames, out, ready_file, ready_after}));
    return report(runCapture({source, so, frames, timeout_s, static_ok, expect_description}));
  } catch (const InputError& e) {
    std::cout << "error: " << e.what() << std::endl;
    return 2;
  }
}
