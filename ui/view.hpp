// The live view's window: a GLFW window with an OpenGL 3.3 core context
// (functions through libepoxy), the scene renderer, and the input events of
// the last poll. The window is sized to the image plus the HUD bars; resizing
// keeps the image's aspect.
//
// Thread: main only (GLFW requires it). The view never blocks on anything but
// its own event wait, and never talks to the tracker: the app turns events
// into commands.
//
// Test mode asks for a debug context, counts every GL error (debug callback
// and glGetError after each draw) and makes glErrors() non-zero, which the
// app turns into a failing exit status.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "ui/renderer.hpp"
#include "ui/scene.hpp"

struct GLFWwindow;

namespace digiteyes::ui {

struct ViewConfig {
  std::string title = "digiteyes";
  int image_width = 640, image_height = 480;
  int max_width = 1600, max_height = 1000;  // a larger image is shown scaled down
  bool test_mode = false;
  int x = -1, y = -1;  // window position (-1: the system's choice)
  int top_bar_px = kTopBarPx;  // the HUD bar above the image (hudBarPx: room for N lines)
};

struct InputEvent {
  enum class Type { kMouseDown, kMouseUp, kMouseMove, kScroll, kKey, kResize };
  Type type = Type::kMouseMove;
  int button = 0;                // 0 left, 1 right, 2 middle
  int key = 0;                   // GLFW key code (kKey: presses and repeats)
  int mods = 0;                  // GLFW modifier bits
  Eigen::Vector2d cursor{0, 0};  // window coordinates at the event
  double scroll = 0;             // vertical wheel steps, + = away from the user
};

class View {
 public:
  // Throws InputError when no window can be opened (no display, no GL 3.3).
  explicit View(const ViewConfig& config);
  ~View();
  View(const View&) = delete;
  View& operator=(const View&) = delete;

  // Processes window events (waiting up to `wait_s` for one) and returns them.
  std::vector<InputEvent> poll(double wait_s);
  bool shouldClose() const;
  void requestClose();
  // Draws, optionally reads the result back (BGR, framebuffer size), swaps.
  DrawReport draw(const Scene& scene, const Hud& hud, cv::Mat* screenshot = nullptr);
  ViewMapping mapping() const;
  Eigen::Vector2i windowPosition() const;
  Eigen::Vector2i windowSize() const;
  Eigen::Vector2d cursor() const;
  void setTitle(const std::string& title);

  int glErrors() const { return errors_.errors(); }
  std::vector<std::string> glErrorMessages() const { return errors_.messages(); }
  bool debugOutput() const { return errors_.debugOutput(); }
  std::string glRenderer() const { return renderer_name_; }
  std::string glVersion() const { return version_; }

 private:
  static void onMouseButton(GLFWwindow* w, int button, int action, int mods);
  static void onCursor(GLFWwindow* w, double x, double y);
  static void onScroll(GLFWwindow* w, double dx, double dy);
  static void onKey(GLFWwindow* w, int key, int scancode, int action, int mods);
  static void onResize(GLFWwindow* w, int width, int height);

  ViewConfig config_;
  GLFWwindow* window_ = nullptr;
  std::unique_ptr<SceneRenderer> renderer_;
  GlErrorMonitor errors_;
  std::vector<InputEvent> events_;
  std::string renderer_name_, version_;
  int mods_ = 0;
};

}  // namespace digiteyes::ui
