#include "core/init.hpp"

#include <algorithm>
#include <cmath>

#include <nlohmann/json.hpp>

#include "core/error.hpp"
#include "core/model.hpp"
#include "core/yaml_util.hpp"

namespace digiteyes {

InitSpec parseInit(const std::string& text, const std::string& origin) {
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(text);
  } catch (const nlohmann::json::exception& e) {  // parse_error, and out_of_range for 1e400 (found by tests/fuzz)
    throw InputError(origin + ": not valid JSON (" + std::string(e.what()) + ")");
  }
  const std::string o = origin + ": ";
  if (!j.is_object()) throw InputError(o + "expected a JSON object");
  InitSpec s;
  s.origin = origin;
  auto finite = [&](const nlohmann::json& v, const std::string& where) {
    if (!v.is_number()) throw InputError(o + where + ": expected a number");
    double d = v.get<double>();
    if (!std::isfinite(d)) throw InputError(o + where + ": not finite");
    return d;
  };
  const auto& conv = keypointConvention();
  auto checkName = [&](const std::string& n, const std::string& where) {
    if (std::find(conv.begin(), conv.end(), n) == conv.end())
      throw InputError(o + where + "." + n + ": unknown keypoint name");
  };
  if (j.contains("state")) {
    if (!j["state"].is_object()) throw InputError(o + "state: expected an object {DOF name: value}");
    for (auto& [n, v] : j["state"].items()) s.state[n] = finite(v, "state." + n);
  }
  if (j.contains("keypoints3d")) {
    if (!j["keypoints3d"].is_object()) throw InputError(o + "keypoints3d: expected an object");
    for (auto& [n, v] : j["keypoints3d"].items()) {
      checkName(n, "keypoints3d");
      if (!v.is_array() || v.size() != 3) throw InputError(o + "keypoints3d." + n + ": expected [x, y, z]");
      s.keypoints3d[n] = {finite(v[0], "keypoints3d." + n), finite(v[1], "keypoints3d." + n),
                          finite(v[2], "keypoints3d." + n)};
    }
  }
  if (j.contains("keypoints2d")) {
    if (!j["keypoints2d"].is_object()) throw InputError(o + "keypoints2d: expected an object");
    for (auto& [n, v] : j["keypoints2d"].items()) {
      checkName(n, "keypoints2d");
      if (!v.is_array() || v.size() != 2) throw InputError(o + "keypoints2d." + n + ": expected [x, y]");
      s.keypoints2d[n] = {finite(v[0], "keypoints2d." + n), finite(v[1], "keypoints2d." + n)};
    }
  }
  if (s.state.empty() && s.keypoints3d.empty() && s.keypoints2d.empty())
    throw InputError(o + "expected one of \"state\", \"keypoints3d\", \"keypoints2d\"");
  return s;
}

InitSpec loadInit(const std::string& path) { return parseInit(readTextFile(path), path); }

}  // namespace digiteyes
