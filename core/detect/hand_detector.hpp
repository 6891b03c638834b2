// The hand detector: MediaPipe Hands' two networks on OpenCV's dnn module.
// A palm detector on the whole frame (letterboxed to 128x128) finds palms; the
// landmark network, run on a 224x224 crop rotated so that the hand points up,
// gives the 21 keypoints (design.md order) with the hand's presence and
// handedness. In tracking mode (as MediaPipe runs it) the next frame's crop
// comes from this frame's landmarks, or from a region the caller sets (the
// tracker's state), and the palm detector runs only on the first frame and
// when the presence falls: then on the same frame, so that a lost hand costs
// one frame, not two.
//
// Thread: a HandDetector is thread-bound (the networks keep per-call buffers);
// one per thread. Loading throws InputError naming the model file.
#pragma once

#include <array>
#include <optional>
#include <string>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/detect/palm_decode.hpp"

namespace digiteyes::detect {

struct DetectorConfig {
  std::string palm_model;      // path of palm_detection.onnx (the rewritten one in data/)
  std::string landmark_model;  // path of hand_landmark.onnx
  float palm_min_score = 0.5f;     // MediaPipe's min_detection_confidence
  float nms_iou = 0.3f;
  float presence_min = 0.5f;       // below: no hand in the crop (MediaPipe's min_tracking_confidence)
  int palm_candidates = 2;         // palms tried, best first, until one crop holds a hand
  bool track = true;               // false: the palm detector on every frame
  // Test-time flip: the landmark network also runs on the crop mirrored left
  // to right, and the two readings are averaged (keypoints mirrored back,
  // presence, handedness and depth too): one more landmark run per
  // detection. On asl-hand the detector's median against MediaPipe's full
  // model falls from 7.46 to 7.19 px and its jitter from 2.75 to 1.59; on the
  // renderer's hands it is worse (docs/detection.md "Test-time flip"): off by
  // default.
  bool flip_average = false;
};

// Default model paths under a data folder (data/models/mediapipe-hands/).
DetectorConfig defaultDetectorConfig(const std::string& data_dir);
// palm_detection.onnx and hand_landmark.onnx in `folder`.
DetectorConfig detectorConfigIn(const std::string& folder);

struct HandDetection {
  bool found = false;        // presence >= presence_min on the final crop
  float presence = 0;        // the landmark network's hand presence on the final crop
  // P(right hand) as the image shows it (the network's handedness output:
  // 1.0 on asl-hand's right hand, near 0 on its mirror image).
  float handedness = 0;
  bool right() const { return handedness >= 0.5f; }
  std::array<Eigen::Vector2d, 21> keypoints2d{};  // image pixels (continuous)
  std::array<double, 21> depth{};  // relative depth (image pixels, wrist ~0, negative toward the camera)
  HandRect rect;             // the crop the keypoints came from
  bool from_palm = false;    // the palm detector ran this frame
  float palm_score = 0;      // its best palm's score (when it ran)
  int palms = 0;             // palms it found
  double palm_ms = 0, landmark_ms = 0, ms = 0;  // wall time of this call
  HandDetection() {
    for (auto& k : keypoints2d) k.setZero();
    depth.fill(0);
  }
};

class HandDetector {
 public:
  explicit HandDetector(const DetectorConfig& cfg);
  ~HandDetector();
  HandDetector(HandDetector&&) noexcept;
  HandDetector& operator=(HandDetector&&) noexcept;

  // One frame (8-bit BGR or gray, any size).
  HandDetection detect(const cv::Mat& image);
  // Forget the hand: the next detect() starts with the palm detector.
  void reset();
  // The next detect() tries this crop first (the tracker's idea of the hand).
  void setRegion(const HandRect& r);
  // The crop the next detect() will try first, if any.
  std::optional<HandRect> region() const;

  // The networks alone (for tests and benchmarks).
  std::vector<Palm> detectPalms(const cv::Mat& image);
  HandDetection landmarks(const cv::Mat& image, const HandRect& rect);

  const DetectorConfig& config() const { return cfg_; }

 private:
  struct Nets;
  DetectorConfig cfg_;
  std::unique_ptr<Nets> nets_;
  std::optional<HandRect> next_;
};

// The 2D keypoint box (pixels) of a detection: centre, rotation and size of
// MediaPipe's next crop, from any 21 keypoints (a detection, or the tracker's
// projected keypoints).
inline HandRect nextRect(const std::array<Eigen::Vector2d, 21>& kp) { return rectFromLandmarks(kp); }

// The networks in `folder` (--detector-models) when it is given, else the
// shipped ones under `data_dir`; `flip_average` as DetectorConfig's (--detector-flip).
// The shipped networks by name: "2020" (data/models/mediapipe-hands, the
// default), "full" and "lite" (mediapipe-hands-full / -lite); "" for any
// other name.
std::string shippedNetworksFolder(const std::string& name, const std::string& data_dir);
// `folder` a name of the shipped networks (above), a folder, or "" (the default).
DetectorConfig detectorConfigFor(const std::string& folder, const std::string& data_dir, bool flip_average = false);

// The networks of the keypoint evidence (the detector thread's, or every
// `detect_every`-th frame's; --evidence-models): `evidence` when given
// ("same": `detector`'s), else, with the default networks for starts and
// re-acquisitions (`detector` ""), MediaPipe's full landmark network ("full":
// better keypoints on asl-hand and on the renderer's hands; docs/detection.md
// "Two networks"), else `detector` (a user who chose the networks gets them
// for both). Returned as detectorConfigFor's `folder`.
std::string evidenceNetworks(const std::string& evidence, const std::string& detector);

// InputError, with the loader's message, when a network file of `cfg` is
// missing (not loaded: for networks a run may not need, e.g. the evidence's
// after a given pose).
void checkNetworkFiles(const DetectorConfig& cfg);

}  // namespace digiteyes::detect
