// synth: as a live FunctionSource; see source_schemes.hpp.
#include "app/source_schemes.hpp"

#include <cctype>
#include <cstdio>
#include <filesystem>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"

namespace digiteyes::app {
namespace {

constexpr uint64_t kSynthSeed = 1;  // `digiteyes synth`'s default: the same frames as its folders

std::shared_ptr<const SyntheticSequence> makeSequence(const std::string& scenario, const SourceOptions& o,
                                                      const std::string& data_dir) {
  if (scenario.empty()) throw InputError("synth: give a scenario, e.g. synth:seed-curl");
  const cv::Size size(o.width > 0 ? o.width : 640, o.height > 0 ? o.height : 480);
  return std::make_shared<const SyntheticSequence>(scenario, size, kSynthSeed, data_dir);
}

}  // namespace

std::shared_ptr<const SyntheticSequence> synthSequenceFor(const std::string& uri, const SourceOptions& options,
                                                          const std::string& data_dir) {
  if (uri.rfind("synth:", 0) != 0) return nullptr;
  return makeSequence(uri.substr(6), options, data_dir);
}

SourceSchemes appSourceSchemes(const std::string& data_dir) {
  SourceSchemes s;
  s["synth"] = [data_dir](const std::string& rest, const SourceOptions& o) -> std::unique_ptr<FrameSource> {
    auto seq = makeSequence(rest, o, data_dir);
    const double fps = o.fps > 0 ? o.fps : seq->fps();
    const int n = seq->numFrames();
    const cv::Size size(o.width > 0 ? o.width : 640, o.height > 0 ? o.height : 480);
    char rate[32];
    std::snprintf(rate, sizeof rate, "%g", fps);  // 30, or 0.2 for a slow --fps
    std::string desc = "synth:" + rest + " (" + std::to_string(size.width) + "x" + std::to_string(size.height) +
                       ", " + std::to_string(n) + " frames at " + rate + " fps)";
    return std::make_unique<FunctionSource>(
        desc,
        [seq, n](Frame& out, int64_t i) {
          if (i >= n) return false;
          seq->render(static_cast<int>(i)).image.copyTo(out.image);  // into the slot's buffer
          return true;
        },
        fps, size.width, size.height);
  };
  return s;
}

bool isImageFile(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) return false;
  std::string ext = std::filesystem::path(path).extension().string();
  for (auto& ch : ext) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  for (const char* e : {".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff", ".webp"})
    if (ext == e) return true;
  return false;
}

std::unique_ptr<FrameSource> openAppSource(const std::string& uri, const SourceOptions& options,
                                           const std::string& data_dir) {
  if (isImageFile(uri)) {
    // One image: a one-frame file source.
    cv::Mat img = cv::imread(uri, cv::IMREAD_COLOR);
    if (img.empty()) throw InputError(uri + ": cannot read the image (not an image file, or damaged)");
    if (options.gray) cv::cvtColor(img, img, cv::COLOR_BGR2GRAY);
    auto src = std::make_unique<FunctionSource>(
        uri + " (one image, " + std::to_string(img.cols) + "x" + std::to_string(img.rows) + ")",
        [img](Frame& out, int64_t index) {
          if (index > 0) return false;
          img.copyTo(out.image);
          return true;
        },
        0.0, img.cols, img.rows);
    src->open();
    return src;
  }
  return openSource(uri, options, appSourceSchemes(data_dir));
}

}  // namespace digiteyes::app
