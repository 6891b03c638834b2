// The run loop of `digiteyes live` (app/cmd_live.cpp registers the command).
// The wiring, in the one place it is written:
//
//   source --capture thread--> SPSC ring --tracker thread: LiveSession::process
//          --> latest-value slot (Snapshot<LiveResult>) --> main thread: View
//   main thread --CommandQueue (pose, capture, reset, freeze, auto-align, quit)--> tracker
//          thread, applied at the start of its next frame
//
// The main thread owns the window, the initialisation editor and the HUD; it
// reads snapshots and never waits for the tracker. The tracker thread owns the
// tracker and the hand detector (inside LiveSession) and never draws; the
// editor adopts a pose the detector found only from the session's answer slot
// (LiveSession::alignAnswer: a frozen file source publishes no snapshot).
//
// Shutdown order: q, Esc, closing the window or SIGINT -> kQuit (wakes a held
// file source; the rest of the ring passes through untracked) -> pipeline
// stop and wait (capture stops, the tracker drains and ends, sinks flush) ->
// the session's files close -> the window closes.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <opencv2/imgcodecs.hpp>

#include "app/common.hpp"
#include "app/live_view.hpp"
#include "core/draw.hpp"
#include "capture/pipeline.hpp"
#include "app/source_schemes.hpp"
#include "capture/line_sinks.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"
#include "core/kinematics.hpp"
#include "core/session/live_session.hpp"
#include "ui/init_editor.hpp"
#include "ui/text.hpp"
#include "ui/view.hpp"

namespace digiteyes::app {
using namespace digiteyes::session;  // LiveSession and its commands, results

namespace {

std::atomic<int> g_signal{0};  // SIGINT or SIGTERM received (0: none)
void onSignal(int sig) { g_signal.store(sig); }

// --record DIR, checked before the window opens: an empty or new folder that
// can be written (one line naming the folder otherwise). Returns true when it
// was made here (removed again at the end if nothing was recorded).
bool prepareRecordFolder(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code ec;
  // A recording mixed with an older one's frames would replay wrongly.
  if (fs::exists(dir, ec) && (!fs::is_directory(dir, ec) || !fs::is_empty(dir, ec)))
    throw InputError("--record " + dir + ": exists and is not an empty folder");
  const bool made = !fs::exists(dir, ec);
  if (made && !fs::create_directories(dir, ec))
    throw InputError("--record " + dir + ": cannot create the folder (" + ec.message() + ")");
  const std::string probe = (fs::path(dir) / ".digiteyes-write-test").string();
  bool ok = false;
  {
    std::ofstream f(probe);
    ok = static_cast<bool>(f << "x" << std::flush);
  }
  fs::remove(probe, ec);
  if (!ok) {
    if (made) fs::remove(dir, ec);
    throw InputError("--record " + dir + ": the folder is not writable");
  }
  return made;
}

// --save-dir given: made now, so that a folder that cannot be written is an
// error before the window opens (the default is made at the first `s`).
void prepareSaveFolder(const std::string& dir) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (!std::filesystem::is_directory(dir, ec))
    throw InputError("--save-dir " + dir + ": cannot create the folder" +
                     (ec ? " (" + ec.message() + ")" : std::string()));
}

// The first camera that can stream: V4L2 nodes in order, then libcamera.
std::string firstCamera() {
  for (const auto& node : listV4l2Nodes()) {
    V4l2DeviceInfo info = queryV4l2Device(node);
    if (info.is_capture && info.problem.empty()) return "v4l2:" + node;
  }
  std::string problem;
  if (!listLibcameras(&problem).empty()) return "libcamera:0";
  throw InputError(
      "no camera found (no V4L2 capture device, no libcamera camera); pass --source: an image "
      "folder, a video file, "
      "v4l2:/dev/videoN or synth:NAME");
}

std::string jsonEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) < 0x20) continue;
    o += c;
  }
  return o;
}

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4f", std::isfinite(v) ? v : 0.0);
  return b;
}

// Test mode's machine-readable lines on stdout, one JSON object each.
class TestReport {
 public:
  explicit TestReport(bool on) : on_(on) {}
  bool on() const { return on_; }
  void line(const std::string& json) {
    if (!on_) return;
    std::fwrite(json.data(), 1, json.size(), stdout);
    std::fputc('\n', stdout);
    std::fflush(stdout);
  }
  void mapping(const char* event, const ui::View& v) {
    if (!on_) return;
    const ui::ViewMapping m = v.mapping();
    const Eigen::Vector2i pos = v.windowPosition(), size = v.windowSize();
    std::ostringstream o;
    o << "{\"event\":\"" << event << "\",\"window_pos\":[" << pos.x() << "," << pos.y()
      << "],\"window_size\":[" << size.x() << "," << size.y() << "],\"framebuffer_size\":["
      << m.framebuffer_width << "," << m.framebuffer_height
      << "],\"framebuffer_per_window\":" << num(m.framebuffer_per_window) << ",\"image_size\":["
      << m.image_width << "," << m.image_height << "],\"scale\":" << num(m.scale) << ",\"offset\":["
      << num(m.offset.x()) << "," << num(m.offset.y()) << "]"
      << ",\"rule\":\"image = ((window + 0.5) * framebuffer_per_window - offset) / scale - 0.5\""
      << ",\"gl_renderer\":\"" << jsonEscape(v.glRenderer()) << "\",\"gl_version\":\""
      << jsonEscape(v.glVersion()) << "\",\"debug_output\":" << (v.debugOutput() ? "true" : "false")
      << "}";
    line(o.str());
  }

 private:
  bool on_;
};

std::string drawnJson(int64_t seq, const std::string& phase, int64_t frame, const ui::DrawReport& r,
                      const HandModel& model, const HandState& s) {
  std::ostringstream o;
  o << "{\"event\":\"drawn\",\"seq\":" << seq << ",\"phase\":\"" << phase
    << "\",\"frame\":" << frame << ",\"brightness\":" << num(r.frame_brightness)
    << ",\"keypoints\":{";
  for (size_t k = 0; k < r.keypoints.size(); ++k)
    o << (k ? "," : "") << "\"" << r.keypoints[k].first << "\":[" << num(r.keypoints[k].second.x())
      << "," << num(r.keypoints[k].second.y()) << "]";
  o << "},\"links\":{";
  for (size_t i = 0; i < r.links.size(); ++i) {
    const auto& l = r.links[i];
    o << (i ? "," : "") << "\"" << l.name << "\":{\"rank\":" << l.rank << ",\"rgb\":["
      << int(std::lround(255 * l.boundary_rgb.x())) << ","
      << int(std::lround(255 * l.boundary_rgb.y())) << ","
      << int(std::lround(255 * l.boundary_rgb.z())) << "],\"tint\":[" << num(l.tint_rgba.x()) << ","
      << num(l.tint_rgba.y()) << "," << num(l.tint_rgba.z()) << "," << num(l.tint_rgba.w())
      << "],\"template\":" << (l.template_drawn ? "true" : "false") << ",\"poly\":[";
    for (size_t k = 0; k < l.poly.size(); ++k)
      o << (k ? "," : "") << "[" << num(l.poly[k].x()) << "," << num(l.poly[k].y()) << "]";
    o << "]}";
  }
  o << "},\"state\":{";
  bool first = true;
  for (const auto& [name, v] : stateToNamed(model, s)) {
    o << (first ? "" : ",") << "\"" << name << "\":" << num(v);
    first = false;
  }
  o << "}}";
  return o.str();
}

std::string timeStamp() {
  std::time_t t = std::time(nullptr);
  std::tm tm{};
  localtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y%m%d-%H%M%S", &tm);
  return b;
}

// Rolling rate of events per second over the last second or so.
class RateMeter {
 public:
  void tick(int64_t count_now) {
    const auto now = std::chrono::steady_clock::now();
    if (count0_ < 0) {
      count0_ = count_now;
      t0_ = now;
      return;
    }
    const double dt = std::chrono::duration<double>(now - t0_).count();
    if (dt >= 1.0 || (!measured_ && dt >= 0.25)) {
      measured_ = true;  // a first figure after a quarter of a second, not 0 for a second
      rate_ = (count_now - count0_) / dt;
      count0_ = count_now;
      t0_ = now;
    }
  }
  double rate() const { return rate_; }

 private:
  int64_t count0_ = -1;
  std::chrono::steady_clock::time_point t0_;
  double rate_ = 0;
  bool measured_ = false;
};

// The help, two short lines so that a 640-pixel window holds it.
const std::vector<const char*> kInitHelp = {
    "drag palm: move | drag finger: bend | scroll, +/-: distance | a: auto-align",
    "right-drag: rotate (shift: roll) | space: track | p: freeze | r: reset | s: save | q: quit"};
const std::vector<const char*> kTrackHelp = {
    "p: pause | r: re-initialise | s: save screenshot, templates and state | q: quit"};

}  // namespace

int runLiveView(const LiveViewOptions& o, std::shared_ptr<const TrackerConfig> tracker_cfg,
                std::function<void(TrackerConfig&, const HandModel&)> configure) {
  if (!(o.fov > 1 && o.fov < 179)) throw InputError("--fov: expected degrees in (1, 179)");
  checkLineSinkSpecs(o.out);  // a bad udp:// URI or host before the window opens
  const std::string uri = o.source.empty() ? firstCamera() : o.source;
  // Outputs never destroy inputs (as in track): refused before the window opens.
  const std::vector<std::string> inputs = {uri, o.camera, o.model, o.init};
  for (const auto& out : o.out) refuseOverwritingInputs("--out", out, inputs);
  refuseOverwritingInputs("--record", o.record, inputs);
  refuseOverwritingInputs("--save-dir", o.save_dir, inputs);
  SourceOptions so;
  o.source_options.apply(so);  // --fps
  const std::string data_dir = dataPath("");
  // A synth: source brings its camera and model (as a folder from `synth` brings camera.yaml).
  const auto synth = synthSequenceFor(uri, so, data_dir);
  auto source = openAppSource(uri, so, data_dir);
  // A camera streams on its own clock (the newest frame wins; initialisation
  // freezes the view, not the camera). A file, a folder or a synth: source
  // (a camera's stand-in, paced at its rate) is played frame by frame: it
  // holds still while initialising and plays on from the frozen frame.
  const bool live = source->isLive() && !synth;
  source = o.source_options.wrap(std::move(source), !live || so.realtime, uri, so, data_dir);  // --loop
  const std::string description = source->description();
  std::cerr << "digiteyes: live view of " << description
            << (live ? " (live)" : " (every frame; held while initialising)") << "\n";

  LiveSessionConfig sc;
  // --model, else a synth: source's, else a synth folder's model.yaml (as track).
  sc.model_path = modelPathFor(o.model, synth.get(), uri);
  if (synth) sc.camera = synth->camera();
  sc.hand = o.hand;
  sc.init_path = o.init;
  sc.camera_path = o.camera.empty() ? folderFile(uri, "camera.yaml") : o.camera;
  sc.fov_deg = o.fov;
  sc.live_source = live;
  sc.out = o.out;
  sc.open_out = [](const std::string& spec) { return openLineSink(spec); };  // a file or udp://
  sc.record_dir = o.record;
  sc.tracker = std::move(tracker_cfg);
  sc.configure = std::move(configure);
  sc.detector = o.detector;
  if (o.detector) {
    sc.detector_config = detectorConfig(o.detector_models, o.detector_flip);
    sc.evidence_config = evidenceConfig(o.evidence_models, o.detector_models, o.detector_flip);
  }
  sc.detect_every = o.detect_every;
  sc.detector_wait_ms = o.detector_wait_ms;
  sc.guide = o.guide;
  sc.refine = o.refine;
  if (o.save_dir.empty()) throw InputError("--save-dir: empty folder name");
  if (o.save_dir_given) prepareSaveFolder(o.save_dir);
  const bool record_made = !o.record.empty() && prepareRecordFolder(o.record);
  struct RemoveIfEmpty {
    std::string dir;
    ~RemoveIfEmpty() {
      std::error_code ec;
      if (!dir.empty() && std::filesystem::is_empty(dir, ec)) std::filesystem::remove(dir, ec);
    }
  } remove_unused_record{record_made ? o.record : std::string()};
  LiveSession session(sc);

  PipelineConfig pc;
  pc.handle_signals = false;  // the view handles SIGINT: it quits like q does
  pc.snapshot_image = true;   // the view draws from the snapshot's own copy
  if (!live) {
    // Every frame, in order (a synth: source too: it waits while held).
    pc.policy = RingPolicy::kBlocking;
    pc.ring_capacity = 4;
    // A synth: source at a slow --fps is no stalled camera.
    if (so.fps > 0) pc.capture.stall_timeout_s = std::max(pc.capture.stall_timeout_s, 3 / so.fps);
  }
  // The time the session held the source frozen is no latency.
  pc.latency_excluded_ms = [&session](int64_t a, int64_t b) { return session.heldMs(a, b); };
  Pipeline<LiveResult> pipeline(
      std::move(source), pc, [&session](const Frame& f) { return session.process(f); },
      [&session](const Snapshot<LiveResult>& s) {
        session.sink(s.result, s.frame.image, s.latency_ms, s.drops);
      });
  g_signal.store(0);
  auto old_int = std::signal(SIGINT, onSignal);
  auto old_term = std::signal(SIGTERM, onSignal);
  struct RestoreSignals {
    void (*i)(int);
    void (*t)(int);
    ~RestoreSignals() {
      std::signal(SIGINT, i);
      std::signal(SIGTERM, t);
    }
  } restore_signals{old_int, old_term};
  // However this function ends (an error too), the tracker thread must not be
  // left holding a frozen file source, or the pipeline's shutdown would wait on it.
  struct QuitOnExit {
    LiveSession& s;
    ~QuitOnExit() { s.commands().push({LiveCommand::Type::kQuit, {}}); }
  } quit_on_exit{session};
  pipeline.start();

  // The shutdown order of the file comment; `summary` off where an error follows.
  auto finish = [&](bool summary_text) {
    session.commands().push({LiveCommand::Type::kQuit, {}});
    pipeline.stop();
    PipelineSummary summary = pipeline.wait();  // rethrows a tracker-thread failure
    session.flush();
    if (summary_text) {
      // Rates and latencies of the tracked frames only (the pipeline's would
      // count the initialisation and the time held frozen).
      std::fprintf(stderr,
                   "digiteyes: source %s (%s): %lld frames captured, %lld processed, %llu dropped, %lld "
                   "undecodable\n",
                   summary.source.c_str(), summary.policy.c_str(), static_cast<long long>(summary.captured),
                   static_cast<long long>(summary.processed), static_cast<unsigned long long>(summary.dropped),
                   static_cast<long long>(summary.skipped));
      std::cerr << session.summary();
    }
    if (!summary.error.empty()) throw InputError(summary.error);
  };

  // The session decides the camera and the model at the first frame.
  std::shared_ptr<const Snapshot<LiveResult>> snap;
  const auto t_wait = std::chrono::steady_clock::now();
  while (!(snap = pipeline.latest())) {
    if (const int sig = g_signal.load()) {
      finish(false);
      return 128 + sig;
    }
    if (pipeline.done()) {
      finish(false);
      throw InputError(uri + ": the source ended before its first frame");
    }
    if (std::chrono::steady_clock::now() - t_wait > std::chrono::seconds(15)) {
      finish(false);
      throw InputError(uri + ": no frame within 15 s");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  // The model may change once before tracking: an auto-alignment mirrors it
  // to the hand the detector saw (the editor is then made anew for it).
  std::shared_ptr<const HandModel> model = snap->result.model;
  const Camera camera = snap->result.camera;
  std::vector<std::string> notices = session.notices();
  for (const auto& n : notices) std::cerr << "digiteyes: " << n << "\n";

  ui::ViewConfig vc;
  vc.title = "digiteyes live - " + description;
  {
    // The top bar holds the tracking HUD with the whole visibility order
    // wrapped (status, rates, residual, the order's lines, a message, the
    // capture's refinement, the notices): nothing of it is cut off.
    std::string order = "order:";
    for (const auto& l : model->links) order += " " + l.name;
    const float text_w = float(std::min(camera.width, vc.max_width)) - 12;
    const int order_lines = int(ui::wrapHudLines({{order, {}}}, text_w).size());
    vc.top_bar_px = ui::hudBarPx(5 + order_lines + int(notices.size()));
  }
  vc.image_width = camera.width;
  vc.image_height = camera.height;
  vc.test_mode = o.test_mode;
  if (o.window_pos.size() == 2) vc.x = o.window_pos[0], vc.y = o.window_pos[1];
  std::unique_ptr<ui::View> view_owner;
  try {
    view_owner = std::make_unique<ui::View>(vc);
  } catch (...) {
    finish(false);
    throw;
  }
  ui::View& view = *view_owner;
  TestReport report(o.test_mode);

  std::optional<ui::InitEditor> editor_slot;
  editor_slot.emplace(*model, camera, snap->result.state);
  ui::InitEditor* editor = &*editor_slot;
  std::shared_ptr<const AlignAnswer> align;  // the last auto-alignment's answer seen
  uint64_t aligns_seen = 0, align_requests = 0;
  bool pose_sent_while_aligning = false;
  int reacquisitions_seen = 0;
  enum class UiPhase { kInit, kCapturing, kTrack };
  UiPhase phase = UiPhase::kInit;
  bool paused = false;      // tracking: the view holds `held`
  bool frozen_init = true;  // initialisation: the session shows a frozen frame
  std::shared_ptr<const Snapshot<LiveResult>> held;
  uint64_t captures_wanted = 0;
  bool ended = false, reported_end = false;
  bool save_next = false;
  int saves = 0;
  std::string flash;
  auto flash_until = std::chrono::steady_clock::now();
  int64_t draws = 0, seq = 0;
  RateMeter view_rate;
  std::string last_hud;
  std::string last_signature;
  std::string reported_phase;
  auto last_draw = std::chrono::steady_clock::now() - std::chrono::seconds(1);
  bool dirty = true;
  bool pose_dirty = false;
  int quit_code = 0;

  // An `a` whose answer has not come yet.
  auto aligning = [&] { return align_requests > (align ? align->commands : 0); };
  auto sendPose = [&] {
    session.commands().push({LiveCommand::Type::kSetPose, editor->state()});
    pose_dirty = false;
    if (aligning()) pose_sent_while_aligning = true;
  };
  auto setFlash = [&](const std::string& text) {
    flash = text;
    flash_until = std::chrono::steady_clock::now() + std::chrono::seconds(4);
    dirty = true;
  };

  report.mapping("ready", view);
  while (!view.shouldClose()) {
    if (g_signal.load() != 0) break;
    // The tracker thread failed (a --record or --out write, a bad frame): the
    // run ends now and finish() says why, not an END OF STREAM until q.
    if (pipeline.failed()) break;
    const auto events = view.poll(dirty ? 0.0 : 1.0 / 120);
    const ui::ViewMapping map = view.mapping();
    auto shown_snap = (phase == UiPhase::kTrack && paused && held) ? held : pipeline.latest();
    if (shown_snap != snap) dirty = true;
    snap = shown_snap;
    const LiveResult& res = snap->result;
    if (phase == UiPhase::kCapturing && res.captures >= captures_wanted &&
        res.phase == LivePhase::kTrack) {
      phase = UiPhase::kTrack;
      dirty = true;
    }
    if (auto ans = session.alignAnswer(); ans && ans != align) {
      align = ans;
      dirty = true;
      if (report.on())
        report.line(std::string("{\"event\":\"auto_align\",\"ok\":") +
                    (align->ok ? "true" : "false") + ",\"frame\":" + std::to_string(align->frame) +
                    ",\"message\":\"" + jsonEscape(align->message) + "\"}");
      if (align->model != model) {
        // Mirrored to the detected hand (before the first capture only).
        model = align->model;
        editor_slot.emplace(*model, camera, align->pose);
        editor = &*editor_slot;
      }
      if (align->aligns != aligns_seen) {
        aligns_seen = align->aligns;
        if (phase == UiPhase::kInit) {
          // The detector's pose becomes the editor's (and what r goes back to);
          // dragging corrects it from there.
          editor->setState(align->pose);
          editor->setStart(align->pose);
          // A pose sent while the detector ran landed after its answer: send this one.
          if (pose_sent_while_aligning) sendPose();
        }
      }
      pose_sent_while_aligning = false;
    }
    if (res.reacquisitions != reacquisitions_seen) {
      reacquisitions_seen = res.reacquisitions;
      setFlash("lost, and re-acquired from the hand detector (" +
               std::to_string(res.reacquisitions) + " so far)");
    }
    bool quit = false;
    for (const auto& e : events) {
      dirty = true;
      const Eigen::Vector2d px = map.windowToImage(e.cursor);
      switch (e.type) {
        case ui::InputEvent::Type::kResize:
          report.mapping("view", view);
          break;
        case ui::InputEvent::Type::kMouseDown:
          if (phase == UiPhase::kInit) {
            ui::Pick p = editor->press(e.button, px, (e.mods & GLFW_MOD_SHIFT) != 0);
            if (report.on())
              report.line("{\"event\":\"press\",\"kind\":\"" +
                          std::string(ui::dragKindName(p.kind)) + "\",\"what\":\"" + p.what +
                          "\",\"image\":[" + num(px.x()) + "," + num(px.y()) + "]}");
          }
          break;
        case ui::InputEvent::Type::kMouseMove:
          if (phase == UiPhase::kInit && editor->move(px)) pose_dirty = true;
          break;
        case ui::InputEvent::Type::kMouseUp:
          if (phase == UiPhase::kInit && editor->dragging()) {
            editor->move(px);
            editor->release();
            sendPose();
            if (report.on())
              report.line("{\"event\":\"release\",\"image\":[" + num(px.x()) + "," + num(px.y()) +
                          "]}");
          }
          break;
        case ui::InputEvent::Type::kScroll:
          if (phase == UiPhase::kInit && editor->scroll(e.scroll)) pose_dirty = true;
          break;
        case ui::InputEvent::Type::kKey:
          switch (e.key) {
            case GLFW_KEY_Q:
            case GLFW_KEY_ESCAPE:
              quit = true;
              break;
            case GLFW_KEY_EQUAL:
            case GLFW_KEY_KP_ADD:
            case GLFW_KEY_MINUS:
            case GLFW_KEY_KP_SUBTRACT:
              if (phase == UiPhase::kInit &&
                  editor->scroll(e.key == GLFW_KEY_EQUAL || e.key == GLFW_KEY_KP_ADD ? 1 : -1))
                pose_dirty = true;
              break;
            case GLFW_KEY_SPACE:
              if (phase != UiPhase::kInit) break;
              if (ended) {
                setFlash("end of stream: no frames left to track");
                break;
              }
              if (aligning()) {
                // Its pose (or model) would land after the capture.
                setFlash("auto-align still running: press space when it is done");
                break;
              }
              editor->release();
              captures_wanted = res.captures + 1;
              session.commands().push({LiveCommand::Type::kCapture, editor->state()});
              phase = UiPhase::kCapturing;
              paused = false;
              break;
            case GLFW_KEY_P:
              if (phase == UiPhase::kTrack) {
                paused = !paused;
                held = paused ? snap : nullptr;
                session.commands().push(
                    {paused ? LiveCommand::Type::kFreeze : LiveCommand::Type::kUnfreeze, {}});
              } else if (phase == UiPhase::kInit) {
                frozen_init = !res.frozen;
                session.commands().push(
                    {frozen_init ? LiveCommand::Type::kFreeze : LiveCommand::Type::kUnfreeze, {}});
              }
              break;
            case GLFW_KEY_R:
              if (phase == UiPhase::kInit) {
                editor->reset();
                sendPose();
              } else {
                // Back to initialisation from the pose last shown.
                HandState s = snap->result.state;
                editor->setState(s);
                editor->setStart(s);
                session.commands().push({LiveCommand::Type::kReset, s});
                phase = UiPhase::kInit;
                paused = false;
                held = nullptr;
              }
              break;
            case GLFW_KEY_S:
              save_next = true;
              break;
            case GLFW_KEY_A:
              // The tracker thread detects and fits; the answer comes in alignAnswer().
              if (phase == UiPhase::kInit) {
                editor->release();
                ++align_requests;
                session.commands().push({LiveCommand::Type::kAutoAlign, {}});
              }
              break;
            default:
              break;
          }
          break;
      }
    }
    if (quit) break;
    // Poses go to the tracker thread at most once per drawn frame.
    if (pose_dirty) sendPose();

    if (!ended && pipeline.done()) {
      ended = true;
      dirty = true;
    }
    if (ended && !reported_end) {
      reported_end = true;
      report.line("{\"event\":\"end_of_stream\",\"frame\":" + std::to_string(snap->frame.index) +
                  "}");
      if (o.exit_at_end) break;
    }
    const auto now = std::chrono::steady_clock::now();
    if (now - last_draw > std::chrono::milliseconds(250)) dirty = true;  // HUD rates
    if (!dirty && !save_next) continue;

    // ---- the scene ----
    ui::Scene scene;
    scene.model = model.get();
    scene.camera = camera;
    scene.templates = res.templates;
    const bool show_editor = phase != UiPhase::kTrack;
    int64_t shown_index = snap->frame.index;
    if (show_editor) {
      const bool init_frame = res.phase == LivePhase::kInit && !res.shown.empty();
      scene.frame.image = init_frame ? res.shown : snap->frame.image;
      shown_index = init_frame ? res.shown_index : snap->frame.index;
      scene.frame_brightness = res.frozen ? 0.85f : 1.0f;
      scene.state = editor->state();
      const Eigen::Vector2d cur = map.windowToImage(view.cursor());
      if (phase == UiPhase::kInit) {
        const ui::Pick hover = editor->dragging() ? editor->drag() : editor->pickAt(cur);
        scene.highlight_link = hover.kind == ui::DragKind::kBendFinger ? hover.link : -1;
        scene.highlight_keypoint = hover.keypoint;
      }
    } else {
      scene.frame.image = snap->frame.image;
      scene.state = res.state;
      scene.order = res.order;
      scene.warps = res.warps;
      scene.keypoint_visible = res.keypoint_visible;
      if (res.record) scene.link_disagrees = linksTheDetectorDisagreesWith(*model, *res.record);
    }
    scene.frame.format =
        scene.frame.image.channels() == 1 ? ui::PixelFormat::kGrey : ui::PixelFormat::kBgr;
    scene.frame.width = scene.frame.image.cols;
    scene.frame.height = scene.frame.image.rows;
    scene.frame.id = shown_index;

    // ---- the HUD ----
    view_rate.tick(draws);
    ui::Hud hud;
    const cv::Vec4f white(1, 1, 1, 1), yellow(1, 0.85f, 0.3f, 1), red(1, 0.3f, 0.25f, 1),
        green(0.5f, 1, 0.5f, 1);
    char buf[512];
    std::string phase_name;
    if (phase == UiPhase::kInit) {
      std::snprintf(buf, sizeof buf, "INITIALISING: align the model with the hand (frame %lld%s)",
                    static_cast<long long>(shown_index), res.frozen ? ", frozen" : ", live");
      hud.top.push_back({buf, yellow});
      phase_name = "init";
    } else if (phase == UiPhase::kCapturing) {
      hud.top.push_back({"capturing templates...", yellow});
      phase_name = "capturing";
    } else {
      const bool lost = res.lost;
      std::snprintf(buf, sizeof buf, "%s frame %lld%s",
                    lost ? "LOST - press r to re-initialise:" : "TRACKING",
                    static_cast<long long>(snap->frame.index),
                    paused ? "  (paused: p resumes)" : "");
      hud.top.push_back({buf, lost ? red : green});
      // Fingers the trusted detector disagrees with (drawn dashed), on the status line.
      const std::string fingers = disagreeingFingers(*model, scene.link_disagrees);
      if (!lost && !fingers.empty()) {
        hud.top.back().text += " - detector disagrees: " + fingers + " (dashed)";
        hud.top.back().rgba = yellow;
      }
      phase_name = "track";
    }
    if (ended) hud.top.back().text += "   END OF STREAM";
    if (phase == UiPhase::kTrack) {
      std::snprintf(
          buf, sizeof buf,
          "tracker %.1f ms/frame, %.1f frames/s | view %.0f fps | dropped %llu | latency %.0f ms",
          res.tracker_ms, res.track_fps, view_rate.rate(),
          static_cast<unsigned long long>(snap->drops), snap->latency_ms);
      hud.top.push_back({buf, white});
      std::snprintf(buf, sizeof buf, "residual %.3f | confidence %.2f | order:", res.residual,
                    res.confidence);
      std::string order = buf;
      for (int j : res.order) order += " " + model->links[j].name;
      hud.top.push_back({order, white});
    } else {
      std::snprintf(buf, sizeof buf, "view %.0f fps | source: %s | dropped %llu", view_rate.rate(),
                    live ? "live, newest frame wins" : "every frame, held while frozen",
                    static_cast<unsigned long long>(snap->drops));
      hud.top.push_back({buf, white});
    }
    if (phase == UiPhase::kTrack && !res.refine_message.empty())
      hud.top.push_back({"capture: " + res.refine_message, res.refine_accepted ? green : yellow});
    if (phase == UiPhase::kInit && aligning())
      hud.top.push_back({"auto-align: running the hand detector...", yellow});
    else if (phase == UiPhase::kInit && align)
      hud.top.push_back({align->message, align->ok ? green : yellow});
    if (now < flash_until) hud.top.push_back({flash, yellow});
    for (const auto& n : notices) hud.top.push_back({n, yellow});
    const cv::Vec4f help_rgba(0.8f, 0.8f, 0.8f, 1);
    for (const char* h : phase == UiPhase::kTrack ? kTrackHelp : kInitHelp)
      hud.bottom.push_back({h, help_rgba});

    cv::Mat shot;
    const ui::DrawReport drawn = view.draw(scene, hud, save_next ? &shot : nullptr);
    ++draws;
    last_draw = now;
    dirty = false;
    if (report.on()) {
      if (phase_name != reported_phase) {
        report.line("{\"event\":\"phase\",\"phase\":\"" + phase_name +
                    "\",\"frame\":" + std::to_string(shown_index) + "}");
        reported_phase = phase_name;
      }
      std::string hud_text;
      for (const auto& l : drawn.hud_top) hud_text += l + "\n";
      if (hud_text != last_hud) {
        // The top bar as drawn (wrapped), and how many lines did not fit.
        last_hud = hud_text;
        std::string j = "{\"event\":\"hud\",\"phase\":\"" + phase_name + "\",\"top\":[";
        for (size_t i = 0; i < drawn.hud_top.size(); ++i)
          j += (i ? ",\"" : "\"") + jsonEscape(drawn.hud_top[i]) + "\"";
        j += "],\"dropped\":" + std::to_string(drawn.hud_top_dropped) +
             ",\"track_fps\":" + num(res.track_fps) +
             ",\"tracked_frames\":" + std::to_string(res.tracked_frames) + "}";
        report.line(j);
      }
      std::string sig = phase_name + std::to_string(shown_index) + stateJson(*model, scene.state);
      for (int j : scene.order) sig += std::to_string(j) + ",";
      if (sig != last_signature) {
        last_signature = sig;
        report.line(drawnJson(seq++, phase_name, shown_index, drawn, *model, scene.state));
      }
    }
    if (save_next) {
      save_next = false;
      // Into --save-dir (default out/live, made at the first save). A save
      // that fails is told (terminal and HUD); the run goes on.
      const std::string base = (std::filesystem::path(o.save_dir) /
                                ("digiteyes-" + timeStamp() + "-" + std::to_string(++saves)))
                                   .string();
      std::string saved = base + "-view.png", tpl, failure;
      try {
        std::error_code ec;
        std::filesystem::create_directories(o.save_dir, ec);
        if (!std::filesystem::is_directory(o.save_dir, ec))
          throw InputError(o.save_dir + ": cannot create the folder");
        if (!cv::imwrite(base + "-view.png", shot)) throw InputError(base + "-view.png: cannot write");
        std::ofstream f(base + "-state.json");
        f << stateJson(*model, scene.state);
        if (!f.flush()) throw InputError(base + "-state.json: cannot write");
        saved += ", " + base + "-state.json";
        if (res.templates) {
          tpl = base + "-templates.yml.gz";
          saveTemplates(*res.templates, tpl);
          saved += ", " + tpl;
        }
      } catch (const std::exception& e) {
        failure = e.what();
      }
      if (failure.empty()) {
        std::cerr << "digiteyes: saved " << saved << "\n";
        setFlash("saved " + saved);
        report.line("{\"event\":\"saved\",\"screenshot\":\"" + jsonEscape(base + "-view.png") +
                    "\",\"state\":\"" + jsonEscape(base + "-state.json") + "\",\"templates\":\"" +
                    jsonEscape(tpl) + "\"}");
      } else {
        std::cerr << "digiteyes: s: not saved: " << failure << "\n";
        setFlash("not saved: " + failure);
        report.line("{\"event\":\"save_failed\",\"message\":\"" + jsonEscape(failure) + "\"}");
      }
    }
  }

  finish(true);
  const int gl_errors = view.glErrors();
  report.line("{\"event\":\"exit\",\"gl_errors\":" + std::to_string(gl_errors) + "}");
  if (o.test_mode && gl_errors > 0) {
    std::cerr << "digiteyes: test mode: " << gl_errors << " OpenGL error(s) during the run\n";
    quit_code = 4;
  } else if (const int sig = g_signal.load()) {
    // As `track`: the run did not end by itself; 128 + the signal.
    std::fprintf(stderr,
                 "digiteyes: interrupted by %s after %lld frames tracked; every frame up to there is in "
                 "the output\n",
                 sig == SIGINT ? "SIGINT" : sig == SIGTERM ? "SIGTERM" : "a signal",
                 static_cast<long long>(session.trackedFrames()));
    quit_code = 128 + sig;
  }
  return quit_code;
}

}  // namespace digiteyes::app
