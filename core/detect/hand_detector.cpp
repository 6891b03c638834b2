// MediaPipe Hands on OpenCV DNN (see hand_detector.hpp).
#include "core/detect/hand_detector.hpp"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <memory>
#include <vector>

#include <opencv2/dnn.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"

namespace digiteyes::detect {

namespace {
constexpr int kPalmSize = 128;
constexpr int kLandmarkSize = 224;

double msSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

const char* const kModelHow =
    " (the rewritten MediaPipe Hands model shipped in data/models/mediapipe-hands/; "
    "scripts/convert-hand-models makes it from the upstream ONNX file)";

void requireModelFile(const std::string& path, const char* what) {
  if (path.empty()) throw InputError(std::string("no ") + what + " model file given" + kModelHow);
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec))
    throw InputError(path + ": " + what + " model file not found" + kModelHow);
}

cv::dnn::Net loadNet(const std::string& path, const char* what) {
  requireModelFile(path, what);
  cv::dnn::Net net;
  try {
    net = cv::dnn::readNetFromONNX(path);
  } catch (const cv::Exception& e) {
    throw InputError(path + ": not a loadable ONNX " + what + " model" + kModelHow);
  }
  if (net.empty()) throw InputError(path + ": not a loadable ONNX " + what + " model" + kModelHow);
  net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
  net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
  return net;
}

cv::Mat asBgr(const cv::Mat& image) {
  if (image.type() == CV_8UC3) return image;
  cv::Mat bgr;
  if (image.type() == CV_8UC1)
    cv::cvtColor(image, bgr, cv::COLOR_GRAY2BGR);
  else if (image.type() == CV_8UC4)
    cv::cvtColor(image, bgr, cv::COLOR_BGRA2BGR);
  else
    throw InputError("detector: expected an 8-bit BGR or gray image");
  return bgr;
}
}  // namespace

struct HandDetector::Nets {
  cv::dnn::Net palm, landmark;
  std::vector<std::string> palm_out, landmark_out;
  cv::Mat palm_input, crop, flipped;  // reused buffers
};

DetectorConfig detectorConfigIn(const std::string& folder) {
  DetectorConfig c;
  const std::filesystem::path d(folder);
  c.palm_model = (d / "palm_detection.onnx").string();
  c.landmark_model = (d / "hand_landmark.onnx").string();
  return c;
}

DetectorConfig defaultDetectorConfig(const std::string& data_dir) {
  return detectorConfigIn((std::filesystem::path(data_dir) / "models" / "mediapipe-hands").string());
}

HandDetector::HandDetector(const DetectorConfig& cfg) : cfg_(cfg), nets_(std::make_unique<Nets>()) {
  nets_->palm = loadNet(cfg.palm_model, "palm detection");
  nets_->landmark = loadNet(cfg.landmark_model, "hand landmark");
  // Outputs by name, so that their order does not depend on the importer.
  nets_->palm_out = {"classificators", "regressors"};
  nets_->landmark_out = {"Identity", "Identity_1", "Identity_2"};
  // One forward pass each: a file that parses but does not run fails here, at load.
  try {
    cv::Mat p({1, 3, kPalmSize, kPalmSize}, CV_32F, cv::Scalar(0));
    nets_->palm.setInput(p);
    std::vector<cv::Mat> outs;
    nets_->palm.forward(outs, nets_->palm_out);
    if (outs.size() != 2 || outs[0].total() != palmAnchors().size() || outs[1].total() != 18 * palmAnchors().size())
      throw InputError(cfg.palm_model + ": unexpected outputs (expected classificators 1x896x1, regressors 1x896x18)");
    cv::Mat l({1, 3, kLandmarkSize, kLandmarkSize}, CV_32F, cv::Scalar(0));
    nets_->landmark.setInput(l);
    nets_->landmark.forward(outs, nets_->landmark_out);
    if (outs.size() != 3 || outs[0].total() != 63 || outs[1].total() != 1 || outs[2].total() != 1)
      throw InputError(cfg.landmark_model + ": unexpected outputs (expected Identity 1x63, Identity_1, Identity_2)");
  } catch (const cv::Exception& e) {
    throw InputError(cfg.palm_model + " / " + cfg.landmark_model + ": the networks do not run: " + e.msg);
  }
}

HandDetector::~HandDetector() = default;
HandDetector::HandDetector(HandDetector&&) noexcept = default;
HandDetector& HandDetector::operator=(HandDetector&&) noexcept = default;

void HandDetector::reset() { next_.reset(); }
void HandDetector::setRegion(const HandRect& r) {
  if (r.valid()) next_ = r;
}
std::optional<HandRect> HandDetector::region() const { return next_; }

std::vector<Palm> HandDetector::detectPalms(const cv::Mat& image) {
  const cv::Mat bgr = asBgr(image);
  const Letterbox lb = Letterbox::fit(bgr.cols, bgr.rows, kPalmSize);
  cv::Mat boxed;
  cv::warpAffine(bgr, boxed, lb.imageToInput(), cv::Size(kPalmSize, kPalmSize), cv::INTER_LINEAR,
                 cv::BORDER_CONSTANT, cv::Scalar(0, 0, 0));
  // RGB in [-1, 1].
  cv::dnn::blobFromImage(boxed, nets_->palm_input, 1.0 / 127.5, cv::Size(), cv::Scalar(127.5, 127.5, 127.5), true,
                         false, CV_32F);
  nets_->palm.setInput(nets_->palm_input);
  std::vector<cv::Mat> outs;
  nets_->palm.forward(outs, nets_->palm_out);
  const int n = static_cast<int>(outs[0].total());
  std::vector<Palm> palms = decodePalms(outs[0].ptr<float>(), outs[1].ptr<float>(), n, lb, cfg_.palm_min_score);
  return weightedNms(std::move(palms), cfg_.nms_iou);
}

namespace {
// One run of the landmark network on a 224x224 BGR crop: 21 x (x, y, z) in
// the crop's pixels, presence, handedness; false when any output is not finite.
struct LandmarkReading {
  std::array<float, 63> pts{};
  float presence = 0, hand = 0;
};
bool readLandmarks(cv::dnn::Net& net, const std::vector<std::string>& outputs, const cv::Mat& crop,
                   LandmarkReading& r) {
  cv::Mat blob;  // RGB in [0, 1]
  cv::dnn::blobFromImage(crop, blob, 1.0 / 255.0, cv::Size(), cv::Scalar(), true, false, CV_32F);
  net.setInput(blob);
  std::vector<cv::Mat> outs;
  net.forward(outs, outputs);
  const float* lm = outs[0].ptr<float>();
  r.presence = outs[1].ptr<float>()[0];
  r.hand = outs[2].ptr<float>()[0];
  bool finite = std::isfinite(r.presence) && std::isfinite(r.hand);
  for (int k = 0; k < 63; ++k) finite = finite && std::isfinite(lm[k]);
  std::copy(lm, lm + 63, r.pts.begin());
  return finite;
}
}  // namespace

HandDetection HandDetector::landmarks(const cv::Mat& image, const HandRect& rect) {
  HandDetection d;
  d.rect = rect;
  if (!rect.valid()) return d;
  const cv::Mat bgr = asBgr(image);
  cv::warpAffine(bgr, nets_->crop, cropToImage(rect, kLandmarkSize), cv::Size(kLandmarkSize, kLandmarkSize),
                 cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_REPLICATE);
  LandmarkReading r;
  if (!readLandmarks(nets_->landmark, nets_->landmark_out, nets_->crop, r)) return d;  // not found; never a NaN keypoint
  if (cfg_.flip_average) {
    cv::flip(nets_->crop, nets_->flipped, 1);
    LandmarkReading m;
    // The mirrored crop's reading, mirrored back: x -> kLandmarkSize - x
    // (continuous crop coordinates, pixel centres at i + 0.5); the mirror
    // image shows the other hand, so its handedness reads 1 - h. If it is not
    // finite, the crop's own reading alone.
    if (readLandmarks(nets_->landmark, nets_->landmark_out, nets_->flipped, m)) {
      for (int k = 0; k < 21; ++k) {
        r.pts[3 * k] = 0.5f * (r.pts[3 * k] + (float(kLandmarkSize) - m.pts[3 * k]));
        r.pts[3 * k + 1] = 0.5f * (r.pts[3 * k + 1] + m.pts[3 * k + 1]);
        r.pts[3 * k + 2] = 0.5f * (r.pts[3 * k + 2] + m.pts[3 * k + 2]);
      }
      r.presence = 0.5f * (r.presence + m.presence);
      r.hand = 0.5f * (r.hand + (1.0f - m.hand));
    }
  }
  d.presence = r.presence;
  d.handedness = r.hand;
  const double depth_scale = rect.width / kLandmarkSize;
  for (int k = 0; k < 21; ++k) {
    d.keypoints2d[k] = cropPointToImage(rect, kLandmarkSize, Eigen::Vector2d(r.pts[3 * k], r.pts[3 * k + 1]));
    d.depth[k] = r.pts[3 * k + 2] * depth_scale;
  }
  d.found = r.presence >= cfg_.presence_min;
  return d;
}

HandDetection HandDetector::detect(const cv::Mat& image) {
  const auto t0 = std::chrono::steady_clock::now();
  HandDetection best;
  if (image.empty()) return best;  // nothing to see: no hand
  double landmark_ms = 0;
  if (cfg_.track && next_) {
    const auto t1 = std::chrono::steady_clock::now();
    best = landmarks(image, *next_);
    landmark_ms += msSince(t1);
  }
  if (!best.found) {
    const auto t1 = std::chrono::steady_clock::now();
    std::vector<Palm> palms = detectPalms(image);
    const double palm_ms = msSince(t1);
    const int tries = std::min<int>(static_cast<int>(palms.size()), std::max(1, cfg_.palm_candidates));
    for (int i = 0; i < tries; ++i) {
      const auto t2 = std::chrono::steady_clock::now();
      HandDetection d = landmarks(image, rectFromPalm(palms[static_cast<size_t>(i)]));
      landmark_ms += msSince(t2);
      if (i == 0 || d.presence > best.presence) best = d;
      if (best.found) break;
    }
    best.from_palm = true;
    best.palms = static_cast<int>(palms.size());
    best.palm_score = palms.empty() ? 0.f : palms[0].score;
    best.palm_ms = palm_ms;
  }
  best.landmark_ms = landmark_ms;
  if (best.found)
    next_ = rectFromLandmarks(best.keypoints2d);
  else
    next_.reset();
  if (next_ && !next_->valid()) next_.reset();
  best.ms = msSince(t0);
  return best;
}

std::string shippedNetworksFolder(const std::string& name, const std::string& data_dir) {
  const std::filesystem::path models = std::filesystem::path(data_dir) / "models";
  if (name == "2020") return (models / "mediapipe-hands").string();
  if (name == "full" || name == "lite") return (models / ("mediapipe-hands-" + name)).string();
  return "";
}

DetectorConfig detectorConfigFor(const std::string& folder, const std::string& data_dir, bool flip_average) {
  const std::string shipped = shippedNetworksFolder(folder, data_dir);
  DetectorConfig c = folder.empty()      ? defaultDetectorConfig(data_dir)
                     : !shipped.empty() ? detectorConfigIn(shipped)
                                        : detectorConfigIn(folder);
  c.flip_average = flip_average;
  return c;
}

void checkNetworkFiles(const DetectorConfig& cfg) {
  requireModelFile(cfg.palm_model, "palm detection");
  requireModelFile(cfg.landmark_model, "hand landmark");
}

std::string evidenceNetworks(const std::string& evidence, const std::string& detector) {
  if (evidence == "same") return detector;
  if (!evidence.empty()) return evidence;
  return detector.empty() ? "full" : detector;
}

}  // namespace digiteyes::detect
