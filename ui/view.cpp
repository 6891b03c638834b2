#include "ui/view.hpp"

#include <algorithm>
#include <cmath>
#include <mutex>

#define GLFW_INCLUDE_NONE
#include <GLFW/glfw3.h>
#include <epoxy/gl.h>

#include "core/error.hpp"

namespace digiteyes::ui {

namespace {

std::mutex g_error_mutex;
std::string g_last_glfw_error;  // guarded by g_error_mutex

void onGlfwError(int code, const char* description) {
  std::lock_guard<std::mutex> lock(g_error_mutex);
  g_last_glfw_error =
      std::string(description ? description : "?") + " (GLFW error " + std::to_string(code) + ")";
}

std::string lastGlfwError() {
  std::lock_guard<std::mutex> lock(g_error_mutex);
  return g_last_glfw_error.empty() ? "unknown reason" : g_last_glfw_error;
}

View* self(GLFWwindow* w) { return static_cast<View*>(glfwGetWindowUserPointer(w)); }

}  // namespace

View::View(const ViewConfig& config) : config_(config) {
  glfwSetErrorCallback(onGlfwError);
  if (!glfwInit())
    throw InputError("cannot open the live view: " + lastGlfwError() +
                     "; is DISPLAY set (an X server, or Xvfb for a headless machine)? `digiteyes "
                     "track` runs without one");
  glfwWindowHint(GLFW_CONTEXT_VERSION_MAJOR, 3);
  glfwWindowHint(GLFW_CONTEXT_VERSION_MINOR, 3);
  glfwWindowHint(GLFW_OPENGL_PROFILE, GLFW_OPENGL_CORE_PROFILE);
  glfwWindowHint(GLFW_OPENGL_FORWARD_COMPAT, GLFW_TRUE);
  glfwWindowHint(GLFW_OPENGL_DEBUG_CONTEXT, config_.test_mode ? GLFW_TRUE : GLFW_FALSE);
  glfwWindowHint(GLFW_STENCIL_BITS, 8);
  glfwWindowHint(GLFW_DEPTH_BITS, 0);
  glfwWindowHint(GLFW_VISIBLE, GLFW_FALSE);
  glfwWindowHint(GLFW_SCALE_TO_MONITOR, GLFW_FALSE);
  // The image at 1:1 when it fits, else scaled down; the HUD bars above and below.
  const int iw = std::max(config_.image_width, 1), ih = std::max(config_.image_height, 1);
  const double s = std::min({1.0, double(config_.max_width) / iw,
                             double(config_.max_height - config_.top_bar_px - kBottomBarPx) / ih});
  const int ww = std::max(320, int(std::lround(iw * s)));
  const int wh = int(std::lround(ih * s)) + config_.top_bar_px + kBottomBarPx;
  window_ = glfwCreateWindow(ww, wh, config_.title.c_str(), nullptr, nullptr);
  if (!window_) {
    const std::string why = lastGlfwError();
    glfwTerminate();
    throw InputError("cannot open the live view: no OpenGL 3.3 core context (" + why + ")");
  }
  glfwSetWindowUserPointer(window_, this);
  if (config_.x >= 0 && config_.y >= 0) glfwSetWindowPos(window_, config_.x, config_.y);
  glfwSetWindowSizeLimits(window_, 160, 120 + config_.top_bar_px + kBottomBarPx, GLFW_DONT_CARE,
                          GLFW_DONT_CARE);
  glfwMakeContextCurrent(window_);
  glfwSwapInterval(1);
  errors_.install(config_.test_mode);
  const GLubyte* rn = glGetString(GL_RENDERER);
  const GLubyte* vn = glGetString(GL_VERSION);
  renderer_name_ = rn ? reinterpret_cast<const char*>(rn) : "?";
  version_ = vn ? reinterpret_cast<const char*>(vn) : "?";
  renderer_ = std::make_unique<SceneRenderer>();
  errors_.check("creating GL resources");
  glfwSetMouseButtonCallback(window_, onMouseButton);
  glfwSetCursorPosCallback(window_, onCursor);
  glfwSetScrollCallback(window_, onScroll);
  glfwSetKeyCallback(window_, onKey);
  glfwSetFramebufferSizeCallback(window_, onResize);
  glfwShowWindow(window_);
}

View::~View() {
  renderer_.reset();  // GL objects go while the context is still current
  if (window_) glfwDestroyWindow(window_);
  glfwTerminate();
}

std::vector<InputEvent> View::poll(double wait_s) {
  if (wait_s > 0)
    glfwWaitEventsTimeout(wait_s);
  else
    glfwPollEvents();
  std::vector<InputEvent> out;
  out.swap(events_);
  return out;
}

bool View::shouldClose() const { return glfwWindowShouldClose(window_); }
void View::requestClose() { glfwSetWindowShouldClose(window_, GLFW_TRUE); }
void View::setTitle(const std::string& title) { glfwSetWindowTitle(window_, title.c_str()); }

ViewMapping View::mapping() const {
  int fw = 0, fh = 0, ww = 0, wh = 0;
  glfwGetFramebufferSize(window_, &fw, &fh);
  glfwGetWindowSize(window_, &ww, &wh);
  const double ratio = ww > 0 ? double(fw) / ww : 1.0;
  return ViewMapping::fit(fw, fh, ratio, config_.image_width, config_.image_height,
                          config_.top_bar_px, kBottomBarPx);
}

Eigen::Vector2i View::windowPosition() const {
  int x = 0, y = 0;
  glfwGetWindowPos(window_, &x, &y);
  return {x, y};
}

Eigen::Vector2i View::windowSize() const {
  int w = 0, h = 0;
  glfwGetWindowSize(window_, &w, &h);
  return {w, h};
}

Eigen::Vector2d View::cursor() const {
  double x = 0, y = 0;
  glfwGetCursorPos(window_, &x, &y);
  return {x, y};
}

DrawReport View::draw(const Scene& scene, const Hud& hud, cv::Mat* screenshot) {
  const ViewMapping m = mapping();
  DrawReport report = renderer_->draw(scene, hud, m);
  errors_.check("drawing the scene");
  if (screenshot) {
    cv::Mat rgb(m.framebuffer_height, m.framebuffer_width, CV_8UC3);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glReadBuffer(GL_BACK);
    glReadPixels(0, 0, rgb.cols, rgb.rows, GL_BGR, GL_UNSIGNED_BYTE, rgb.data);
    cv::flip(rgb, *screenshot, 0);  // GL rows run bottom-up
    errors_.check("reading the framebuffer");
  }
  glfwSwapBuffers(window_);
  return report;
}

void View::onMouseButton(GLFWwindow* w, int button, int action, int mods) {
  View* v = self(w);
  InputEvent e;
  e.type = action == GLFW_PRESS ? InputEvent::Type::kMouseDown : InputEvent::Type::kMouseUp;
  e.button = button == GLFW_MOUSE_BUTTON_RIGHT ? 1 : button == GLFW_MOUSE_BUTTON_MIDDLE ? 2 : 0;
  e.mods = mods;
  v->mods_ = mods;
  e.cursor = v->cursor();
  v->events_.push_back(e);
}

void View::onCursor(GLFWwindow* w, double x, double y) {
  View* v = self(w);
  InputEvent e;
  e.type = InputEvent::Type::kMouseMove;
  e.cursor = {x, y};
  e.mods = v->mods_;
  v->events_.push_back(e);
}

void View::onScroll(GLFWwindow* w, double, double dy) {
  View* v = self(w);
  InputEvent e;
  e.type = InputEvent::Type::kScroll;
  e.scroll = dy;
  e.mods = v->mods_;
  e.cursor = v->cursor();
  v->events_.push_back(e);
}

void View::onKey(GLFWwindow* w, int key, int, int action, int mods) {
  View* v = self(w);
  v->mods_ = mods;
  if (action == GLFW_RELEASE) return;
  InputEvent e;
  e.type = InputEvent::Type::kKey;
  e.key = key;
  e.mods = mods;
  e.cursor = v->cursor();
  v->events_.push_back(e);
}

void View::onResize(GLFWwindow* w, int, int) {
  InputEvent e;
  e.type = InputEvent::Type::kResize;
  self(w)->events_.push_back(e);
}

}  // namespace digiteyes::ui
