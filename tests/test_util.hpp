// Helpers for tests: data paths, random states inside the limits, central
// differences, running the digiteyes executable.
#pragma once

#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <random>
#include <string>
#include <system_error>

#include <Eigen/Core>

#include "core/model.hpp"
#include "core/state.hpp"

namespace digiteyes::test {

inline std::string data(const std::string& rel) { return std::string(DIGITEYES_DATA_DIR) + "/" + rel; }
inline std::string bin() { return DIGITEYES_BIN; }

inline HandState randomState(const HandModel& m, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(0, 1);
  HandState s = HandState::rest(m);
  for (size_t j = 0; j < m.joints.size(); ++j)
    s.joints_rad[j] = m.joints[j].min_rad + u(rng) * (m.joints[j].max_rad - m.joints[j].min_rad);
  if (m.palm_rotation_free)
    s.camera_R_palm = Eigen::Quaterniond(s.camera_R_palm.toRotationMatrix() *
                                         expSO3(Eigen::Vector3d(u(rng) - .5, u(rng) - .5, u(rng) - .5)));
  s.camera_t_palm_mm += Eigen::Vector3d(40 * (u(rng) - .5), 40 * (u(rng) - .5), 60 * (u(rng) - .5));
  return s;
}

// Moves a state strictly inside the limits so +-h stays in (for differences).
inline void shrinkInside(const HandModel& m, HandState& s, double margin) {
  for (size_t j = 0; j < m.joints.size(); ++j)
    s.joints_rad[j] = std::clamp(s.joints_rad[j], m.joints[j].min_rad + margin, m.joints[j].max_rad - margin);
}

// Runs a shell command; returns the exit status; output to `out` if given.
inline int run(const std::string& cmd, std::string* out = nullptr) {
  std::string full = cmd + " > /tmp/digiteyes_test_out.$$ 2>&1; s=$?; cat /tmp/digiteyes_test_out.$$; rm -f /tmp/digiteyes_test_out.$$; exit $s";
  FILE* p = popen(full.c_str(), "r");
  std::string o;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) o.append(buf, n);
  int st = pclose(p);
  if (out) *out = o;
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128;
}

// A `digiteyes synth ARGS` folder at `path`, rendered once and shared by the
// tests that ask for it. ctest runs tests as parallel processes: each renders
// into a folder of its own and renames it into place (atomic), so no test sees
// another's half-written folder; the loser of a race drops its copy. Returns
// the error output when the render failed, else "".
inline std::string sharedSynthFolder(const std::string& path, const std::string& args) {
  namespace fs = std::filesystem;
  if (fs::exists(path + "/truth.jsonl")) return "";
  const std::string mine = path + ".part-" + std::to_string(::getpid());
  std::error_code ec;
  fs::remove_all(mine, ec);
  std::string out;
  if (run(bin() + " synth " + args + " --out " + mine, &out) != 0) {
    fs::remove_all(mine, ec);
    return "digiteyes synth " + args + " failed: " + out;
  }
  fs::rename(mine, path, ec);
  if (ec) fs::remove_all(mine, ec);  // another test's copy is in place
  return fs::exists(path + "/truth.jsonl") ? "" : "no " + path + "/truth.jsonl after the render";
}

}  // namespace digiteyes::test
