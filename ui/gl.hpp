// OpenGL helpers for the view: shader programs built from the embedded GLSL
// sources, move-only handles for GL objects, and the error monitor of test
// mode (a KHR_debug callback where the driver has it, glGetError always).
//
// Thread: the main (view) thread, with the view's GL context current. The
// error monitor's counters may be read from any thread.
#pragma once

#include <atomic>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include <epoxy/gl.h>

namespace digiteyes::ui {

// A linked program from two embedded shaders ("frame.vert", "frame.frag").
// A shader that does not compile is a bug in the project: std::runtime_error
// with the driver's log.
class GlProgram {
 public:
  GlProgram() = default;
  GlProgram(const char* vertex_name, const char* fragment_name);
  ~GlProgram();
  GlProgram(GlProgram&& o) noexcept : id_(std::exchange(o.id_, 0)) {}
  GlProgram& operator=(GlProgram&& o) noexcept;
  GlProgram(const GlProgram&) = delete;
  GlProgram& operator=(const GlProgram&) = delete;

  void use() const { glUseProgram(id_); }
  GLint uniform(const char* name) const { return glGetUniformLocation(id_, name); }
  GLuint id() const { return id_; }

 private:
  GLuint id_ = 0;
};

// Owning handle of one GL name (texture, buffer or vertex array).
class GlName {
 public:
  enum class Kind { Texture, Buffer, VertexArray };
  explicit GlName(Kind kind);
  GlName() = default;
  ~GlName();
  GlName(GlName&& o) noexcept : kind_(o.kind_), id_(std::exchange(o.id_, 0)) {}
  GlName& operator=(GlName&& o) noexcept;
  GlName(const GlName&) = delete;
  GlName& operator=(const GlName&) = delete;
  GLuint id() const { return id_; }

 private:
  void release();
  Kind kind_ = Kind::Texture;
  GLuint id_ = 0;
};

// Counts GL errors. install() turns on synchronous debug output when the
// context has KHR_debug (errors and driver warnings are reported as they
// happen, with a message); check() drains glGetError, which every context has.
class GlErrorMonitor {
 public:
  void install(bool debug_output);
  // Drains glGetError; each error is counted and logged with `where`.
  int check(const char* where);
  int errors() const { return errors_.load(); }
  std::vector<std::string> messages() const;
  bool debugOutput() const { return debug_output_; }

 private:
  static void GLAPIENTRY onDebug(GLenum source, GLenum type, GLuint id, GLenum severity,
                                 GLsizei length, const GLchar* message, const void* user);
  void add(const std::string& message, bool is_error);

  std::atomic<int> errors_{0};
  bool debug_output_ = false;
  mutable std::mutex mutex_;
  std::vector<std::string> messages_;  // guarded by mutex_; the first few only
};

}  // namespace digiteyes::ui
