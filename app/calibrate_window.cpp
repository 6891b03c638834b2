#include "app/calibrate_window.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>
#include <thread>

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "ui/calibrate_view.hpp"
#include "ui/view.hpp"

namespace digiteyes::app {

using namespace calib;

namespace {

using Clock = std::chrono::steady_clock;

enum Command : int { kNone = 0, kFinish = 1, kCalibrateNow = 2 };
enum class Phase { kCollecting, kCalibrating, kDone };

// Between the worker and the main thread; everything under `mutex`.
struct Shared {
  std::mutex mutex;
  std::condition_variable drawn_cv;               // drawn_seq grew, or main_gone
  std::shared_ptr<const CalibrationStep> latest;  // newest step with an image
  int64_t latest_seq = -1, drawn_seq = -1;        // steps with an image, counted from 0
  std::string log;                                // stdout lines not yet printed
  Phase phase = Phase::kCollecting;
  int views = 0;
  std::string taken_label;  // of the newest view
  Clock::time_point taken_at = Clock::now() - std::chrono::hours(1);
  std::string notice;
  Clock::time_point notice_until = Clock::now();
  std::string summary;
  std::exception_ptr error;
  std::string error_text;
  // The window failed or its loop ended in an error: nobody prints the log, and
  // nothing is calibrated (the user saw no window, or it went away).
  bool main_gone = false;
};

ui::BoardState boardState(const FrameVerdict& v) {
  if (v.unreadable || !v.detection.found) return ui::BoardState::kNone;
  switch (v.verdict) {
    case ViewVerdict::Accepted:
      return ui::BoardState::kTaken;
    case ViewVerdict::Moving:
      return ui::BoardState::kMoving;
    case ViewVerdict::Blurred:
      return ui::BoardState::kBlurred;
    case ViewVerdict::TooSimilar:
      return ui::BoardState::kTooSimilar;
    case ViewVerdict::Full:
      return ui::BoardState::kFull;
    case ViewVerdict::NoBoard:
      break;
  }
  return ui::BoardState::kNone;
}

std::string jsonText(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) >= 0x20) o += c;
  }
  return o + "\"";
}

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3f", std::isfinite(v) ? v : 0.0);
  return b;
}

void event(bool on, const std::string& json) {
  if (!on) return;
  std::cout << json << std::endl;
}

// The worker: frames until the source ends, enough views, or a command; then finish.
void work(const CalibrateWindowOptions& o, const CalibrationStepFn& step,
          const CalibrationFinishFn& finish, Shared& sh, std::atomic<int>& command) {
  try {
    const std::function<bool()> cancelled = [&] { return command.load() == kFinish; };
    for (;;) {
      auto st = std::make_shared<CalibrationStep>();
      const bool more = step(*st, cancelled);
      {
        std::lock_guard<std::mutex> lock(sh.mutex);
        sh.log += st->log;
        st->log.clear();
        if (st->verdict.verdict == ViewVerdict::Accepted && !st->unreadable &&
            st->views > sh.views) {
          sh.taken_label = st->label;
          sh.taken_at = Clock::now();
          sh.notice = "view " + std::to_string(st->views) + " taken (" + st->label + ")";
          sh.notice_until = Clock::now() + std::chrono::seconds(2);
        }
        sh.views = st->views;
        if (!st->image.empty()) {
          sh.latest = st;
          ++sh.latest_seq;
        }
      }
      if (o.every_frame) {
        // A file: the window shows every frame; wait until it has drawn this one.
        std::unique_lock<std::mutex> lock(sh.mutex);
        sh.drawn_cv.wait(lock, [&] {
          return sh.drawn_seq >= sh.latest_seq || sh.main_gone || command.load() == kFinish;
        });
      }
      if (!more) break;
      const int cmd = command.load();
      if (cmd == kFinish) break;
      if (cmd == kCalibrateNow) {
        if (st->views >= o.min_views) break;
        command.store(kNone);
        std::lock_guard<std::mutex> lock(sh.mutex);
        sh.notice = "need " + std::to_string(o.min_views - st->views) + " more view(s) (have " +
                    std::to_string(st->views) + ", --min-views " + std::to_string(o.min_views) +
                    ")";
        sh.notice_until = Clock::now() + std::chrono::seconds(3);
      }
    }
    {
      std::lock_guard<std::mutex> lock(sh.mutex);
      sh.phase = Phase::kCalibrating;
    }
    // The main thread stays off stdout from here until kDone: wait for it to
    // have printed the last lines.
    for (;;) {
      {
        std::lock_guard<std::mutex> lock(sh.mutex);
        if (sh.main_gone) {
          std::cout << sh.log;
          sh.log.clear();
        }
        if (sh.log.empty()) break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    {
      std::lock_guard<std::mutex> lock(sh.mutex);
      if (sh.main_gone) {
        sh.phase = Phase::kDone;
        return;
      }
    }
    std::cout.flush();
    std::string summary = finish();
    std::cout.flush();
    std::lock_guard<std::mutex> lock(sh.mutex);
    sh.summary = summary;
    sh.phase = Phase::kDone;
  } catch (const std::exception& e) {
    std::cout.flush();
    std::lock_guard<std::mutex> lock(sh.mutex);
    sh.error = std::current_exception();
    sh.error_text = e.what();
    sh.phase = Phase::kDone;
  }
}

}  // namespace

int runCalibrateWindow(const CalibrateWindowOptions& o, const CalibrationStepFn& step,
                       const CalibrationFinishFn& finish) {
  Shared sh;
  std::atomic<int> command{kNone};
  std::thread worker(work, std::cref(o), std::cref(step), std::cref(finish), std::ref(sh),
                     std::ref(command));
  struct Join {
    std::thread& t;
    std::atomic<int>& c;
    Shared& s;
    ~Join() {
      c.store(kFinish);
      {
        std::lock_guard<std::mutex> lock(s.mutex);
        s.main_gone = true;
      }
      s.drawn_cv.notify_all();
      if (t.joinable()) t.join();
    }
  } join{worker, command, sh};

  // The worker prints only once it is past collecting and its log is empty, both
  // seen under the mutex; so the main thread prints under it, and only then.
  auto flushLog = [&] {
    std::lock_guard<std::mutex> lock(sh.mutex);
    if (!sh.log.empty()) std::cout << sh.log << std::flush;
    sh.log.clear();
  };
  auto say = [&](const std::string& json) {
    std::lock_guard<std::mutex> lock(sh.mutex);
    if (o.test_mode && sh.phase != Phase::kCalibrating) std::cout << json << std::endl;
  };

  // The window opens at the first frame, when its size is known.
  std::shared_ptr<const CalibrationStep> shown;
  for (;;) {
    flushLog();
    {
      std::lock_guard<std::mutex> lock(sh.mutex);
      shown = sh.latest;
      if (shown || sh.phase == Phase::kDone) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  if (!shown) {  // no frame at all: the worker's verdict is the command's
    worker.join();
    flushLog();
    if (sh.error) std::rethrow_exception(sh.error);
    return 0;
  }

  ui::ViewConfig vc;
  vc.title = o.title;
  vc.image_width = shown->image.cols;
  vc.image_height = shown->image.rows;
  vc.test_mode = o.test_mode;
  if (o.window_pos.size() == 2) vc.x = o.window_pos[0], vc.y = o.window_pos[1];
  // When no window opens, `join` stops the worker without calibrating.
  std::unique_ptr<ui::View> view;
  try {
    view = std::make_unique<ui::View>(vc);
  } catch (const InputError& e) {
    throw InputError(std::string(e.what()) + "; `calibrate --no-window` runs without one");
  }
  if (!o.test_shots.empty()) std::filesystem::create_directories(o.test_shots);
  {
    const ui::ViewMapping m = view->mapping();
    const Eigen::Vector2i pos = view->windowPosition();
    std::ostringstream j;
    j << "{\"event\":\"ready\",\"window_pos\":[" << pos.x() << "," << pos.y()
      << "],\"framebuffer_size\":[" << m.framebuffer_width << "," << m.framebuffer_height
      << "],\"image_size\":[" << m.image_width << "," << m.image_height
      << "],\"scale\":" << num(m.scale) << ",\"offset\":[" << num(m.offset.x()) << ","
      << num(m.offset.y()) << "],\"gl_renderer\":" << jsonText(view->glRenderer()) << "}";
    say(j.str());
  }

  int64_t drawn_index = -2, seq = 0, shots = 0;
  std::string last_shot_key;
  bool done_drawn = false;
  Clock::time_point done_at;
  auto last_draw = Clock::now() - std::chrono::seconds(1);
  for (;;) {
    bool key_pressed = false;
    bool pending = false;  // a step not drawn yet: no waiting for events
    {
      std::lock_guard<std::mutex> lock(sh.mutex);
      pending = sh.latest_seq > sh.drawn_seq;
    }
    for (const auto& e : view->poll(pending ? 0.0 : 1.0 / 60)) {
      if (e.type != ui::InputEvent::Type::kKey) continue;
      key_pressed = true;
      if (e.key == GLFW_KEY_Q || e.key == GLFW_KEY_ESCAPE) {
        command.store(kFinish);
        say("{\"event\":\"key\",\"command\":\"finish\"}");
      } else if (e.key == GLFW_KEY_C && command.load() == kNone) {
        command.store(kCalibrateNow);
        say("{\"event\":\"key\",\"command\":\"calibrate\"}");
      }
    }
    if (view->shouldClose()) command.store(kFinish);  // closing the window finishes too
    if (command.load() == kFinish) sh.drawn_cv.notify_all();
    flushLog();

    ui::CalibrateDisplay d;
    Phase phase;
    std::string summary, error_text;
    int64_t shown_seq = -1;
    {
      std::lock_guard<std::mutex> lock(sh.mutex);
      shown = sh.latest;
      shown_seq = sh.latest_seq;
      phase = sh.phase;
      summary = sh.summary;
      error_text = sh.error_text;
      d.since_taken_s = std::chrono::duration<double>(Clock::now() - sh.taken_at).count();
      if (Clock::now() < sh.notice_until) d.notice = sh.notice;
    }
    const auto now = Clock::now();
    if (phase == Phase::kDone && done_drawn &&
        (key_pressed || view->shouldClose() ||
         now - done_at > std::chrono::milliseconds(o.test_mode ? 300 : 2000)))
      break;
    const bool fresh = shown->index != drawn_index;
    if (!fresh && phase == Phase::kCollecting && now - last_draw < std::chrono::milliseconds(50))
      continue;  // the flash fades and notices expire at 20 Hz

    const CalibrationStep& st = *shown;
    d.frame.image = st.image;
    d.frame.format = st.image.channels() == 1 ? ui::PixelFormat::kGrey : ui::PixelFormat::kBgr;
    d.frame.width = st.image.cols;
    d.frame.height = st.image.rows;
    d.frame.id = st.index;
    d.label = st.label;
    d.pattern = o.pattern;
    d.sequence = o.sequence;
    if (st.verdict.detection.found) d.corners = st.verdict.detection.corners;
    d.state = boardState(st.verdict);
    d.views = st.views;
    d.min_views = o.min_views;
    d.max_views = o.max_views;
    d.coverage = st.coverage.corners_per_cell;
    d.empty_cells = st.coverage.emptyCellNames();
    const size_t W = static_cast<size_t>(o.pattern.width),
                 H = static_cast<size_t>(o.pattern.height);
    for (const auto& c : st.view_corners)
      if (c.size() == W * H)
        d.view_outlines.push_back({c[0], c[W - 1], c[W * H - 1], c[W * (H - 1)]});
    d.detect_ms = st.verdict.detect_ms;
    if (phase == Phase::kCalibrating) {
      d.status = "calibrating with " + std::to_string(st.views) + " views...";
      d.status_rgba = {1, 0.85f, 0.3f, 1};
    } else if (phase == Phase::kDone) {
      d.status = error_text.empty() ? "calibrated: " + summary : "error: " + error_text;
      d.status_rgba =
          error_text.empty() ? cv::Vec4f(0.5f, 1, 0.5f, 1) : cv::Vec4f(1, 0.3f, 0.25f, 1);
    }
    ui::Scene scene;
    ui::Hud hud;
    ui::buildCalibrateScene(d, scene, hud);

    // Test mode: the framebuffer, when the board state, the count or the phase changed.
    const std::string shot_key = std::string(ui::boardStateName(d.state)) + "/" +
                                 std::to_string(d.views) + "/" + std::to_string(int(phase));
    const bool want_shot = !o.test_shots.empty() && fresh && shot_key != last_shot_key &&
                           (shots < 80 || phase == Phase::kDone);
    cv::Mat shot;
    view->draw(scene, hud, want_shot ? &shot : nullptr);
    last_draw = now;
    std::string shot_path;
    if (want_shot) {
      char name[32];
      std::snprintf(name, sizeof name, "shot_%04lld.png", static_cast<long long>(shots++));
      shot_path = (std::filesystem::path(o.test_shots) / name).string();
      if (!cv::imwrite(shot_path, shot)) throw InputError(shot_path + ": cannot write");
      last_shot_key = shot_key;
    }
    if (fresh && o.test_mode && phase == Phase::kCollecting) {
      const Eigen::Vector3f rgb = ui::boardStateRgb(d.state);
      std::ostringstream j;
      j << "{\"event\":\"drawn\",\"seq\":" << seq++ << ",\"frame\":" << st.index
        << ",\"label\":" << jsonText(st.label) << ",\"views\":" << d.views << ",\"state\":\""
        << ui::boardStateName(d.state) << "\",\"rgb\":[" << int(std::lround(255 * rgb.x())) << ","
        << int(std::lround(255 * rgb.y())) << "," << int(std::lround(255 * rgb.z()))
        << "],\"coverage\":[";
      for (size_t i = 0; i < 9; ++i) j << (i ? "," : "") << d.coverage[i];
      j << "],\"corners\":[";
      for (size_t i = 0; i < d.corners.size(); ++i)
        j << (i ? "," : "") << "[" << num(d.corners[i].x) << "," << num(d.corners[i].y) << "]";
      j << "],\"hud\":[";
      for (size_t i = 0; i < hud.top.size(); ++i) j << (i ? "," : "") << jsonText(hud.top[i].text);
      j << "],\"shot\":" << jsonText(shot_path) << "}";
      say(j.str());
    }
    if (fresh) {
      drawn_index = st.index;
      {
        std::lock_guard<std::mutex> lock(sh.mutex);
        sh.drawn_seq = std::max(sh.drawn_seq, shown_seq);
      }
      sh.drawn_cv.notify_all();
    }
    if (phase == Phase::kDone && !done_drawn) {
      done_drawn = true;
      done_at = now;
      event(o.test_mode,
            "{\"event\":\"done\",\"ok\":" + std::string(error_text.empty() ? "true" : "false") +
                ",\"status\":" + jsonText(d.status) + ",\"shot\":" + jsonText(shot_path) + "}");
    }
    if (phase == Phase::kDone) drawn_index = -2;  // redraw the result until it closes
  }

  worker.join();
  const int gl_errors = view->glErrors();
  event(o.test_mode, "{\"event\":\"exit\",\"gl_errors\":" + std::to_string(gl_errors) + "}");
  view.reset();
  if (sh.error) std::rethrow_exception(sh.error);
  if (o.test_mode && gl_errors > 0) {
    std::cerr << "digiteyes: test mode: " << gl_errors << " OpenGL error(s) during the run\n";
    return 4;
  }
  return 0;
}

}  // namespace digiteyes::app
