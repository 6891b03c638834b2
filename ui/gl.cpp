#include "ui/gl.hpp"

#include <cstdio>
#include <stdexcept>

#include <digiteyes/embedded_shaders.hpp>

namespace digiteyes::ui {

namespace {

GLuint compile(GLenum type, const char* name) {
  const char* src = shaders::find(name);
  if (!src) throw std::runtime_error(std::string("no embedded shader '") + name + "'");
  GLuint s = glCreateShader(type);
  glShaderSource(s, 1, &src, nullptr);
  glCompileShader(s);
  GLint ok = 0;
  glGetShaderiv(s, GL_COMPILE_STATUS, &ok);
  if (!ok) {
    char log[4096];
    glGetShaderInfoLog(s, sizeof log, nullptr, log);
    glDeleteShader(s);
    throw std::runtime_error(std::string("shader ") + name + ".glsl does not compile: " + log);
  }
  return s;
}

}  // namespace

GlProgram::GlProgram(const char* vertex_name, const char* fragment_name) {
  GLuint vs = compile(GL_VERTEX_SHADER, vertex_name);
  GLuint fs = 0;
  try {
    fs = compile(GL_FRAGMENT_SHADER, fragment_name);
  } catch (...) {
    glDeleteShader(vs);
    throw;
  }
  id_ = glCreateProgram();
  glAttachShader(id_, vs);
  glAttachShader(id_, fs);
  glLinkProgram(id_);
  glDeleteShader(vs);
  glDeleteShader(fs);
  GLint ok = 0;
  glGetProgramiv(id_, GL_LINK_STATUS, &ok);
  if (!ok) {
    char log[4096];
    glGetProgramInfoLog(id_, sizeof log, nullptr, log);
    glDeleteProgram(id_);
    id_ = 0;
    throw std::runtime_error(std::string("shaders ") + vertex_name + " + " + fragment_name +
                             " do not link: " + log);
  }
}

GlProgram::~GlProgram() {
  if (id_) glDeleteProgram(id_);
}

GlProgram& GlProgram::operator=(GlProgram&& o) noexcept {
  if (this != &o) {
    if (id_) glDeleteProgram(id_);
    id_ = std::exchange(o.id_, 0);
  }
  return *this;
}

GlName::GlName(Kind kind) : kind_(kind) {
  switch (kind_) {
    case Kind::Texture:
      glGenTextures(1, &id_);
      break;
    case Kind::Buffer:
      glGenBuffers(1, &id_);
      break;
    case Kind::VertexArray:
      glGenVertexArrays(1, &id_);
      break;
  }
}

GlName::~GlName() { release(); }

GlName& GlName::operator=(GlName&& o) noexcept {
  if (this != &o) {
    release();
    kind_ = o.kind_;
    id_ = std::exchange(o.id_, 0);
  }
  return *this;
}

void GlName::release() {
  if (!id_) return;
  switch (kind_) {
    case Kind::Texture:
      glDeleteTextures(1, &id_);
      break;
    case Kind::Buffer:
      glDeleteBuffers(1, &id_);
      break;
    case Kind::VertexArray:
      glDeleteVertexArrays(1, &id_);
      break;
  }
  id_ = 0;
}

void GlErrorMonitor::install(bool debug_output) {
  debug_output_ = false;
  if (!debug_output) return;
  if (epoxy_gl_version() >= 43 || epoxy_has_gl_extension("GL_KHR_debug")) {
    glEnable(GL_DEBUG_OUTPUT);
    glEnable(GL_DEBUG_OUTPUT_SYNCHRONOUS);
    glDebugMessageCallback(&GlErrorMonitor::onDebug, this);
    glDebugMessageControl(GL_DONT_CARE, GL_DONT_CARE, GL_DONT_CARE, 0, nullptr, GL_TRUE);
    debug_output_ = true;
  }
}

int GlErrorMonitor::check(const char* where) {
  int n = 0;
  for (GLenum e = glGetError(); e != GL_NO_ERROR; e = glGetError()) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "GL error 0x%04x after %s", unsigned(e), where);
    add(buf, true);
    if (++n > 16) break;  // a lost context can report forever
  }
  return n;
}

std::vector<std::string> GlErrorMonitor::messages() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return messages_;
}

void GlErrorMonitor::add(const std::string& message, bool is_error) {
  if (is_error) errors_.fetch_add(1);
  std::fprintf(stderr, "digiteyes: %s: %s\n", is_error ? "GL error" : "GL", message.c_str());
  std::lock_guard<std::mutex> lock(mutex_);
  if (messages_.size() < 32) messages_.push_back(message);
}

void GLAPIENTRY GlErrorMonitor::onDebug(GLenum, GLenum type, GLuint, GLenum severity, GLsizei,
                                        const GLchar* message, const void* user) {
  auto* self = static_cast<GlErrorMonitor*>(const_cast<void*>(user));
  // Errors and undefined behaviour fail test mode; performance notes and
  // other chatter (llvmpipe reports a few) are only logged when severe.
  const bool is_error = type == GL_DEBUG_TYPE_ERROR || type == GL_DEBUG_TYPE_UNDEFINED_BEHAVIOR;
  if (!is_error && severity != GL_DEBUG_SEVERITY_HIGH) return;
  self->add(message ? message : "(no message)", is_error);
}

}  // namespace digiteyes::ui
