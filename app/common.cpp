#include "app/common.hpp"

#include <cstdio>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "capture/overlay_video.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"
#include "core/std_regex.hpp"
#include "core/synth/scenarios.hpp"

namespace digiteyes::app {

void refuseOverwritingInputs(const std::string& option, const std::string& output,
                             const std::vector<std::string>& inputs) {
  if (output.empty()) return;
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path out = fs::weakly_canonical(fs::absolute(output, ec), ec);
  if (ec) return;
  auto inside = [](const fs::path& child, const fs::path& parent) {
    auto c = child.begin(), p = parent.begin();
    for (; p != parent.end(); ++p, ++c)
      if (c == child.end() || *c != *p) return false;
    return true;
  };
  for (const auto& in : inputs) {
    if (in.empty()) continue;
    std::error_code e2;
    if (!fs::exists(in, e2)) continue;  // a URI or nothing: not a file that could be overwritten
    const fs::path ip = fs::weakly_canonical(fs::absolute(in, e2), e2);
    if (e2) continue;
    const bool in_dir = fs::is_directory(ip, e2);
    if (out == ip || (in_dir && inside(out, ip)) || (!in_dir && inside(ip, out)))
      throw InputError(option + " " + output + ": would overwrite the input " + in +
                       (in_dir ? " (an output may not be the source folder or inside it)" : "") +
                       "; choose another path");
  }
}

namespace {
// The option's text as one whole number (no trailing characters, no overflow).
bool parseNumber(const std::string& text, double& v) {
  const char* b = text.c_str();
  char* end = nullptr;
  errno = 0;
  v = std::strtod(b, &end);
  return end != b && *end == '\0' && errno != ERANGE;
}
}  // namespace

CLI::Validator numberIn(double lo, double hi, const std::string& what, bool whole) {
  return CLI::Validator(
      [lo, hi, what, whole](std::string& text) -> std::string {
        double v = 0;
        if (parseNumber(text, v) && std::isfinite(v) && v >= lo && v <= hi && (!whole || v == std::floor(v)))
          return "";
        return "expected " + what + ", got '" + text + "'";
      },
      what);
}

CLI::Validator zeroOrRatio(double hi) {
  char what[64];
  std::snprintf(what, sizeof what, "0 (off) or a ratio in (1, %g]", hi);
  return CLI::Validator(
      [hi, w = std::string(what)](std::string& text) -> std::string {
        double v = 0;
        if (parseNumber(text, v) && (v == 0 || (v > 1 && v <= hi))) return "";  // NaN fails both
        return "expected " + w + ", got '" + text + "'";
      },
      what);
}

CLI::Validator fovDegrees() {
  return CLI::Validator(
      [](std::string& text) -> std::string {
        double v = 0;
        if (parseNumber(text, v) && v > 1 && v < 179) return "";  // open interval; NaN fails both
        return "expected degrees in (1, 179), got '" + text + "'";
      },
      "DEG in (1, 179)");
}

detect::DetectorConfig detectorConfig(const std::string& folder, bool flip_average) {
  return detect::detectorConfigFor(folder, dataPath(""), flip_average);
}

detect::DetectorConfig evidenceConfig(const std::string& evidence, const std::string& detector, bool flip_average) {
  return detectorConfig(detect::evidenceNetworks(evidence, detector), flip_average);
}

std::string folderFile(const std::string& source, const std::string& name) {
  const std::filesystem::path p(source);
  std::error_code ec;
  if (std::filesystem::is_directory(p, ec) && std::filesystem::exists(p / name, ec)) return (p / name).string();
  return "";
}

double overlayFps(double given, const FrameSource& source) {
  if (given > 0) return given;
  const double f = source.frameRate();
  return f > 0 && f <= 1000 ? f : OverlayVideo::kDefaultFps;
}

std::unique_ptr<ImageSink> overlayVideoFor(const std::string& path, double overlay_fps, const FrameSource& source) {
  if (path.empty()) return nullptr;
  return std::make_unique<OverlayVideo>(path, overlayFps(overlay_fps, source));
}

std::string modelPathFor(const std::string& given, const SyntheticSequence* synth, const std::string& source) {
  if (!given.empty()) return given;
  if (synth) return synth->modelPath();
  const std::string folder_model = folderFile(source, "model.yaml");
  return folder_model.empty() ? defaultModelPath() : folder_model;
}


cv::Size parseImageSize(const std::string& s) {
  static const std::regex re(R"(^\s*([0-9]+)\s*[xX]\s*([0-9]+)\s*$)");
  std::smatch m;
  if (!std::regex_match(s, m, re))
    throw InputError("--size: expected WIDTHxHEIGHT such as 640x480, got '" + s + "'");
  auto side = [&](const std::string& v) {
    if (v.size() > 5 || std::stoi(v) < 32 || std::stoi(v) > 8192)
      throw InputError("--size: " + s + ": width and height from 32 to 8192 px");
    return std::stoi(v);
  };
  return {side(m[1].str()), side(m[2].str())};
}

}  // namespace digiteyes::app
