// See fuzz_targets.hpp.
#include "tests/fuzz/fuzz_targets.hpp"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>

#include "core/camera.hpp"
#include "core/error.hpp"
#include "core/init.hpp"
#include "core/kinematics.hpp"
#include "core/model.hpp"
#include "core/record.hpp"
#include "core/state.hpp"
#include "core/templates.hpp"

namespace digiteyes::fuzz {

namespace {

// A finding that is not an exception: report it and abort so libFuzzer keeps the input.
[[noreturn]] void finding(const std::string& what) {
  std::fprintf(stderr, "fuzz finding: %s\n", what.c_str());
  std::abort();
}

void requireFinite(double v, const std::string& what) {
  if (!std::isfinite(v)) finding(what + " is not finite after a successful load");
}

// One scratch file per process (libFuzzer -jobs/-workers run several); in
// /dev/shm when there is one, so the per-input write stays in memory.
std::string scratchPath(const char* ext) {
  static const std::string dir = std::filesystem::is_directory("/dev/shm") ? "/dev/shm" : "/tmp";
  return dir + "/digiteyes-fuzz-" + std::to_string(::getpid()) + ext;
}

void writeFile(const std::string& path, const uint8_t* data, size_t size) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f) finding("cannot write scratch file " + path);
  if (size && std::fwrite(data, 1, size, f) != size) finding("short write to " + path);
  std::fclose(f);
}

const HandModel& fullHand() {
  static const HandModel m = loadModel(std::string(DIGITEYES_DATA_DIR) + "/models/full-hand.yaml");
  return m;
}

// What every caller of a model does first: the rest pose, its kinematics and
// keypoints, the named state, the mirrored model.
void useModel(const HandModel& m) {
  if (m.links.empty()) finding("model without links accepted");
  HandState s = HandState::rest(m);
  if (!s.allFinite()) finding("rest state not finite");
  Pose p = forwardKinematics(m, s);
  if (p.camera_T_link.size() != m.links.size()) finding("pose size differs from link count");
  for (const auto& T : p.camera_T_link)
    if (!T.matrix().allFinite()) finding("rest pose not finite");
  auto kp = keypoints3d(m, p);
  if (kp.size() != m.keypointNames().size()) finding("keypoint count mismatch");
  for (const auto& k : kp)
    if (!k.allFinite()) finding("rest keypoint not finite");
  for (const auto& [n, v] : stateToNamed(m, s)) requireFinite(v, "state " + n);
  HandModel mir = m.mirrored();
  HandState sm = HandState::rest(mir);
  Pose pm = forwardKinematics(mir, sm);
  for (const auto& T : pm.camera_T_link)
    if (!T.matrix().allFinite()) finding("mirrored rest pose not finite");
  // A full-size update, as a solver step would apply it.
  Eigen::VectorXd d = Eigen::VectorXd::Constant(m.numDofs(), 0.1);
  HandState s2 = applyUpdate(m, s, d);
  if (!s2.allFinite()) finding("state after an update not finite");
}

void useCamera(const Camera& c) {
  requireFinite(c.fx, "fx");
  requireFinite(c.fy, "fy");
  requireFinite(c.cx, "cx");
  requireFinite(c.cy, "cy");
  for (double k : {c.k1, c.k2, c.p1, c.p2, c.k3}) requireFinite(k, "distortion coefficient");
  if (c.width <= 0 || c.height <= 0) finding("non-positive image size accepted");
  (void)c.project(Eigen::Vector3d(10, -20, 400));
  (void)c.unproject(Eigen::Vector2d(c.width * 0.5, c.height * 0.5));
  Camera half = c.scaled(0.5);
  (void)half;
}

}  // namespace

bool modelYaml(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  HandModel m;
  try {
    m = parseModel(text, "fuzz.yaml");
  } catch (const InputError&) {
    return false;
  }
  useModel(m);
  return true;
}

bool cameraYaml(const uint8_t* data, size_t size) {
  const std::string path = scratchPath(".yaml");
  writeFile(path, data, size);
  Camera c;
  try {
    c = loadCamera(path);
  } catch (const InputError&) {
    return false;
  }
  useCamera(c);
  return true;
}

bool initJson(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  InitSpec spec;
  try {
    spec = parseInit(text, "fuzz.json");
  } catch (const InputError&) {
    return false;
  }
  for (const auto& [n, v] : spec.state) requireFinite(v, "init state " + n);
  for (const auto& [n, v] : spec.keypoints3d)
    if (!v.allFinite()) finding("init keypoint3d not finite");
  for (const auto& [n, v] : spec.keypoints2d)
    if (!v.allFinite()) finding("init keypoint2d not finite");
  // What `track --init` does with a state: names resolved against the model.
  if (spec.hasState()) {
    try {
      HandState s = stateFromNamed(fullHand(), spec.state, HandState::rest(fullHand()), "fuzz.json");
      if (!s.allFinite()) finding("state from init not finite");
    } catch (const InputError&) {
      return false;
    }
  }
  return true;
}

bool templateFile(const uint8_t* data, size_t size) {
  const std::string path = scratchPath(".yml");
  writeFile(path, data, size);
  TemplateSet t;
  try {
    t = loadTemplates(path);
  } catch (const InputError&) {
    return false;
  }
  if (t.levels.empty()) finding("template set without levels accepted");
  // What the tracker does with them: pick a view per link and sample it.
  for (size_t l = 0; l < t.levels.size(); ++l) {
    const auto& lv = t.levels[l];
    for (size_t j = 0; j < lv.views.size(); ++j) {
      if (lv.views[j].empty()) finding("link without views accepted");
      int best = t.bestView(static_cast<int>(l), static_cast<int>(j), Eigen::Vector3d(0, 0, 1));
      if (best < 0 || best >= static_cast<int>(lv.views[j].size())) finding("bestView out of range");
      const LinkTemplate& v = lv.views[j][best];
      requireFinite(v.texel_mm, "texel_mm");
      if (!v.origin_uv.allFinite()) finding("template origin not finite");
      const Eigen::Vector2d centre =
          v.origin_uv + v.texel_mm * Eigen::Vector2d(0.5 * (v.value.cols - 1), 0.5 * (v.value.rows - 1));
      for (const Eigen::Vector2d& s : {v.origin_uv, centre, Eigen::Vector2d(centre + Eigen::Vector2d(1e9, -1e9))}) {
        float value = 0;
        Eigen::Vector2d grad;
        if (v.sample(s, value, &grad) && (!std::isfinite(value) || !grad.allFinite()))
          finding("template sample not finite");
      }
    }
  }
  return true;
}

bool jsonLines(const uint8_t* data, size_t size) {
  const std::string path = scratchPath(".jsonl");
  writeFile(path, data, size);
  std::vector<FrameRecord> recs;
  try {
    recs = readJsonLines(path);
  } catch (const InputError&) {
    return false;
  }
  // eval compares numbers and writes records back out: what was accepted must
  // be finite and must survive a write/read round trip.
  for (const auto& r : recs) {
    requireFinite(r.t, "t");
    requireFinite(r.residual, "residual");
    for (const auto& [n, v] : r.state) requireFinite(v, "state." + n);
    for (const auto& [n, v] : r.keypoints2d)
      if (!v.allFinite()) finding("keypoints2d." + n + " not finite");
    for (const auto& [n, v] : r.keypoints3d)
      if (!v.allFinite()) finding("keypoints3d." + n + " not finite");
    const std::string line = toJsonLine(r);
    try {
      FrameRecord again = parseJsonLine(line, "round trip");
      if (again.frame != r.frame || again.state.size() != r.state.size()) finding("round trip changed the record");
    } catch (const InputError& e) {
      finding(std::string("an accepted record does not read back: ") + e.what());
    }
  }
  return true;
}

Target targetByName(const std::string& name) {
  static const std::map<std::string, Target> targets = {{"model", &modelYaml},
                                                        {"camera", &cameraYaml},
                                                        {"init", &initJson},
                                                        {"templates", &templateFile},
                                                        {"jsonl", &jsonLines}};
  auto it = targets.find(name);
  return it == targets.end() ? nullptr : it->second;
}

}  // namespace digiteyes::fuzz
