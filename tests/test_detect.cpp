// The hand detector (core/detect): the palm decoder's numbers against brute
// force and MediaPipe's conventions, the crop geometry (warp vs point map),
// loading errors, the real networks on the real video (asl-hand, against
// MediaPipe's own keypoints) and on frames without a hand, automatic start and
// re-acquisition of the tracker on a synthetic sequence whose hand leaves the
// frame, and `--detector off` giving the pure method's results.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <numbers>
#include <random>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/detect/detection_fit.hpp"
#include "core/detect/detector_worker.hpp"
#include "core/detect/guided_tracker.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/detect/palm_decode.hpp"
#include "core/error.hpp"
#include "core/ik.hpp"
#include "core/kinematics.hpp"
#include "core/synth/scenarios.hpp"
#include "test_util.hpp"

namespace digiteyes {
namespace {

using detect::HandRect;
using detect::Palm;

std::string sharedData(const std::string& rel) { return std::string(DIGITEYES_SHARED_DIR) + "/data/" + rel; }

detect::HandDetector& sharedDetector() {
  static detect::HandDetector det(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR));
  return det;
}

TEST(PalmDecode, AnchorsAreMediaPipesSsdGrid) {
  const auto& a = detect::palmAnchors();
  ASSERT_EQ(a.size(), 896u);
  // 16x16 cells x 2, then 8x8 x 6; centres at (x + 0.5) / n.
  EXPECT_FLOAT_EQ(a[0].cx, 0.5f / 16);
  EXPECT_FLOAT_EQ(a[1].cx, 0.5f / 16);
  EXPECT_FLOAT_EQ(a[2].cx, 1.5f / 16);
  EXPECT_FLOAT_EQ(a[511].cx, 15.5f / 16);
  EXPECT_FLOAT_EQ(a[511].cy, 15.5f / 16);
  EXPECT_FLOAT_EQ(a[512].cx, 0.5f / 8);
  EXPECT_FLOAT_EQ(a[517].cx, 0.5f / 8);
  EXPECT_FLOAT_EQ(a[518].cx, 1.5f / 8);
  EXPECT_FLOAT_EQ(a[895].cy, 7.5f / 8);
}

TEST(PalmDecode, ScoresBoxesAndKeypointsInImagePixels) {
  // A 640x480 frame letterboxed to 128: scale 0.2, 16 px padding above and below.
  const detect::Letterbox lb = detect::Letterbox::fit(640, 480, 128);
  EXPECT_DOUBLE_EQ(lb.scale, 0.2);
  EXPECT_DOUBLE_EQ(lb.pad_x, 0);
  EXPECT_DOUBLE_EQ(lb.pad_y, 16);
  std::vector<float> logits(896, -145.f);  // a naive exp(145) overflows; must give score 0, no NaN
  std::vector<float> boxes(896 * 18, 0.f);
  const int i = 600;  // an anchor of the 8x8 grid
  logits[i] = 2.0f;
  float* b = &boxes[18 * i];
  b[0] = 3;   // cx offset, input px
  b[1] = -2;  // cy offset
  b[2] = 20;  // w
  b[3] = 10;  // h
  for (int k = 0; k < 7; ++k) {
    b[4 + 2 * k] = static_cast<float>(k);
    b[5 + 2 * k] = static_cast<float>(-k);
  }
  const auto palms = detect::decodePalms(logits.data(), boxes.data(), 896, lb, 0.5f);
  ASSERT_EQ(palms.size(), 1u);
  const auto& an = detect::palmAnchors()[i];
  const double ax = an.cx * 128, ay = an.cy * 128;
  EXPECT_NEAR(palms[0].score, 1 / (1 + std::exp(-2.0)), 1e-6);
  EXPECT_NEAR(palms[0].center.x(), (ax + 3 - 0) / 0.2, 1e-4);
  EXPECT_NEAR(palms[0].center.y(), (ay - 2 - 16) / 0.2, 1e-4);
  EXPECT_NEAR(palms[0].width, 100, 1e-4);
  EXPECT_NEAR(palms[0].height, 50, 1e-4);
  EXPECT_NEAR(palms[0].keypoints[6].x(), (ax + 6) / 0.2, 1e-4);
  EXPECT_NEAR(palms[0].keypoints[6].y(), (ay - 6 - 16) / 0.2, 1e-4);
  // Non-finite raw outputs are skipped, never decoded.
  logits[i + 1] = std::numeric_limits<float>::quiet_NaN();
  boxes[18 * (i + 2)] = std::numeric_limits<float>::infinity();
  logits[i + 2] = 5;
  EXPECT_EQ(detect::decodePalms(logits.data(), boxes.data(), 896, lb, 0.5f).size(), 1u);
}

TEST(PalmDecode, WeightedNmsAveragesOverlapsByScore) {
  Palm a, b, c;
  a.center = {100, 100};
  a.width = a.height = 50;
  a.score = 0.9f;
  b = a;
  b.center = {110, 100};
  b.score = 0.6f;
  c = a;
  c.center = {400, 300};
  c.score = 0.7f;
  for (int k = 0; k < 7; ++k) {
    a.keypoints[k] = {100, 100};
    b.keypoints[k] = {110, 100};
    c.keypoints[k] = {400, 300};
  }
  // IoU(a, b): overlap 40x50 over 2*2500 - 2000.
  EXPECT_NEAR(detect::boxIou(a, b), 2000.0 / 3000.0, 1e-12);
  const auto kept = detect::weightedNms({b, c, a}, 0.3f);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_FLOAT_EQ(kept[0].score, 0.9f);
  EXPECT_NEAR(kept[0].center.x(), (0.9 * 100 + 0.6 * 110) / 1.5, 1e-5);
  EXPECT_NEAR(kept[0].keypoints[3].x(), (0.9 * 100 + 0.6 * 110) / 1.5, 1e-5);
  EXPECT_FLOAT_EQ(kept[1].score, 0.7f);
  EXPECT_NEAR(kept[1].center.x(), 400, 1e-12);
}

TEST(CropGeometry, RotationPointsTheHandUp) {
  // Wrist below the knuckle: upright, rotation 0; fingers to the right: +90 degrees.
  EXPECT_NEAR(detect::handRotation({0, 0}, {0, -10}), 0, 1e-12);
  EXPECT_NEAR(detect::handRotation({0, 0}, {10, 0}), std::numbers::pi / 2, 1e-12);
  EXPECT_NEAR(std::abs(detect::handRotation({0, 0}, {0, 10})), std::numbers::pi, 1e-12);
  // The crop's up direction lands on the hand's axis.
  HandRect r;
  r.center = {200, 150};
  r.width = r.height = 100;
  r.rotation = detect::handRotation({0, 0}, {10, 0});
  const Eigen::Vector2d top = detect::cropPointToImage(r, 224, {112, 0});
  EXPECT_NEAR(top.x(), 250, 1e-9);
  EXPECT_NEAR(top.y(), 150, 1e-9);
}

TEST(CropGeometry, WarpMatchesThePointMap) {
  // A dot in the image must appear in the crop where the point map says.
  cv::Mat img(480, 640, CV_8UC3, cv::Scalar(0, 0, 0));
  const Eigen::Vector2d dot(300.5, 200.5);  // continuous centre of pixel (300, 200)
  cv::circle(img, {300, 200}, 2, cv::Scalar(255, 255, 255), cv::FILLED);
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int trial = 0; trial < 20; ++trial) {
    HandRect r;
    r.center = dot + Eigen::Vector2d(40 * u(rng), 40 * u(rng));
    r.width = r.height = 180 + 60 * u(rng);
    r.rotation = std::numbers::pi * u(rng);
    cv::Mat crop;
    cv::warpAffine(img, crop, detect::cropToImage(r, 224), {224, 224}, cv::INTER_LINEAR | cv::WARP_INVERSE_MAP);
    cv::Mat gray;
    cv::cvtColor(crop, gray, cv::COLOR_BGR2GRAY);
    const cv::Moments m = cv::moments(gray);
    ASSERT_GT(m.m00, 0);
    const Eigen::Vector2d crop_dot(m.m10 / m.m00 + 0.5, m.m01 / m.m00 + 0.5);  // continuous
    const Eigen::Vector2d back = detect::cropPointToImage(r, 224, crop_dot);
    EXPECT_LT((back - dot).norm(), 0.3) << "trial " << trial;
  }
}

TEST(CropGeometry, RectFromLandmarksCoversTheHand) {
  // An upright synthetic hand: the crop is upright, square, about twice the
  // palm's extent, shifted a little toward the fingers.
  std::array<Eigen::Vector2d, 21> lm;
  for (int i = 0; i < 21; ++i) lm[i] = {0, 0};
  lm[0] = {320, 400};
  for (int f = 0; f < 5; ++f)
    for (int j = 0; j < 4; ++j) lm[1 + 4 * f + j] = {260 + 30.0 * f, 340 - 30.0 * j};
  const HandRect r = detect::rectFromLandmarks(lm);
  EXPECT_NEAR(r.rotation, 0, 0.2);
  EXPECT_DOUBLE_EQ(r.width, r.height);
  EXPECT_GT(r.width, 150);
  EXPECT_LT(r.center.y(), 370);
  // Turning the hand by 90 degrees turns the crop with it.
  std::array<Eigen::Vector2d, 21> turned;
  for (int i = 0; i < 21; ++i) turned[i] = Eigen::Vector2d(320 + (lm[i].y() - 370), 240 - (lm[i].x() - 320));
  const HandRect t = detect::rectFromLandmarks(turned);
  EXPECT_NEAR(std::abs(t.rotation - r.rotation), std::numbers::pi / 2, 0.05);
  EXPECT_NEAR(t.width, r.width, 1e-6);
}

TEST(DetectorLoad, MissingOrCorruptModelNamesTheFile) {
  detect::DetectorConfig c = detect::defaultDetectorConfig(DIGITEYES_DATA_DIR);
  c.palm_model = "/nonexistent/palm_detection.onnx";
  try {
    detect::HandDetector d(c);
    FAIL() << "no error";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("/nonexistent/palm_detection.onnx"), std::string::npos) << m;
    EXPECT_NE(m.find("convert-hand-models"), std::string::npos) << m;
  }
  const std::string bad = testing::TempDir() + "/corrupt_landmark.onnx";
  {
    std::ofstream f(bad, std::ios::binary);
    f << "this is not an ONNX file";
  }
  c = detect::defaultDetectorConfig(DIGITEYES_DATA_DIR);
  c.landmark_model = bad;
  try {
    detect::HandDetector d(c);
    FAIL() << "no error";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(bad), std::string::npos) << e.what();
  }
  // A valid ONNX file of the wrong network: the outputs do not match.
  c = detect::defaultDetectorConfig(DIGITEYES_DATA_DIR);
  c.landmark_model = c.palm_model;
  EXPECT_THROW(detect::HandDetector d(c), InputError);
}

TEST(Detector, NoHandOnATableOrABlankFrame) {
  auto& det = sharedDetector();
  const cv::Mat table = cv::imread(test::data("images/table.jpg"));
  ASSERT_FALSE(table.empty());
  det.reset();
  detect::HandDetection d = det.detect(table);
  EXPECT_FALSE(d.found) << "presence " << d.presence;
  EXPECT_NE(detect::unusableReason(d, table.cols, table.rows), "");
  det.reset();
  d = det.detect(cv::Mat(480, 640, CV_8UC3, cv::Scalar(128, 128, 128)));
  EXPECT_FALSE(d.found);
  EXPECT_TRUE(d.from_palm);
  EXPECT_EQ(d.palms, 0);
  // Gray input is accepted, a float image is refused, an empty one has no hand.
  det.reset();
  EXPECT_FALSE(det.detect(cv::Mat(240, 320, CV_8UC1, cv::Scalar(0))).found);
  EXPECT_THROW(det.detect(cv::Mat(10, 10, CV_32FC1)), InputError);
  EXPECT_FALSE(det.detect(cv::Mat()).found);
}

TEST(Detector, UnusableDetectionsAreRefused) {
  detect::HandDetection d;
  d.found = true;
  d.presence = 1;
  for (auto& p : d.keypoints2d) p = {100, 100};
  EXPECT_EQ(detect::unusableReason(d, 640, 480), "");
  d.keypoints2d[7].x() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(detect::unusableReason(d, 640, 480), "");
  d.keypoints2d[7] = {5000, 100};
  EXPECT_NE(detect::unusableReason(d, 640, 480), "");
}

// A fit's share of the detected hand's size (detect::fitShare) and the
// refusal of a fit the model cannot make (GuideConfig::max_fit_share).
TEST(Detector, AFitFarOffTheDetectedHandIsRefused) {
  detect::HandDetection d;
  d.found = true;
  d.presence = 1;
  for (size_t i = 0; i < d.keypoints2d.size(); ++i) d.keypoints2d[i] = {100.0 + 15 * (i % 21), 200.0 + 20 * (i % 21)};
  // The box is 300 x 400 px: its diagonal 500 px.
  EXPECT_NEAR(detect::fitShare(d, 50), 0.1, 1e-12);
  EXPECT_EQ(detect::fitRefusal(d, 49, 0.1), "");
  const std::string why = detect::fitRefusal(d, 60, 0.1);
  EXPECT_NE(why.find("the model does not fit the detected hand (RMS 60.0 px, 0.12 of its size; at most 0.10)"),
            std::string::npos)
      << why;
  EXPECT_EQ(detect::fitRefusal(d, 400, 0), "");  // 0: any fit
  for (auto& p : d.keypoints2d) p = {100, 100};  // no extent: no share to judge
  EXPECT_EQ(detect::fitShare(d, 5), 0.0);
}

// --detector-flip (DetectorConfig::flip_average): the landmark network's
// reading of a crop averaged with its reading of the crop mirrored left to
// right. Then a mirrored frame, cropped by the mirrored rectangle (which gives
// the mirrored crop), gives the mirrored keypoints and the other hand; the
// network alone does not (its left-right asymmetry is what the average
// removes, and what a wrong mirror-back, x -> 223 - x or none, would not).
TEST(DetectorFlip, AMirroredFrameGivesTheMirroredKeypoints) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  const cv::Mat image = seq.render(0).image;
  cv::Mat mirrored;
  cv::flip(image, mirrored, 1);
  detect::HandDetector& plain = sharedDetector();
  plain.reset();
  const detect::HandDetection first = plain.detect(image);
  ASSERT_TRUE(first.found) << "presence " << first.presence;
  const HandRect rect = first.rect;
  HandRect mrect = rect;
  mrect.center.x() = image.cols - rect.center.x();
  mrect.rotation = -rect.rotation;
  struct Reading {
    double mirror_px = 0;  // largest distance of a keypoint from the mirrored frame's, mirrored back
    double hands = 0;      // P(right) of the frame + of the mirrored frame (1: the other hand)
    detect::HandDetection d;
  };
  auto read = [&](detect::HandDetector& det) {
    Reading r;
    r.d = det.landmarks(image, rect);
    const detect::HandDetection m = det.landmarks(mirrored, mrect);
    for (int k = 0; k < 21; ++k)
      r.mirror_px = std::max(
          r.mirror_px, (Eigen::Vector2d(image.cols - m.keypoints2d[k].x(), m.keypoints2d[k].y()) - r.d.keypoints2d[k]).norm());
    r.hands = r.d.handedness + m.handedness;
    return r;
  };
  detect::DetectorConfig cfg = detect::defaultDetectorConfig(DIGITEYES_DATA_DIR);
  cfg.flip_average = true;
  detect::HandDetector flipping(cfg);
  const Reading a = read(plain), b = read(flipping);
  RecordProperty("plain_mirror_px", std::to_string(a.mirror_px));
  RecordProperty("flip_mirror_px", std::to_string(b.mirror_px));
  std::fprintf(stderr, "mirror asymmetry: plain %.3f px, flip-averaged %.3f px; hands %.3f / %.3f\n", a.mirror_px,
               b.mirror_px, a.hands, b.hands);
  EXPECT_LT(b.mirror_px, 0.5);
  EXPECT_GT(a.mirror_px, 2.0);
  EXPECT_NEAR(b.hands, 1.0, 0.02);
  EXPECT_TRUE(b.d.found);
  // The average lies between the two readings: near the crop's own.
  for (int k = 0; k < 21; ++k) EXPECT_LT((b.d.keypoints2d[k] - a.d.keypoints2d[k]).norm(), a.mirror_px) << "keypoint " << k;
}

// MediaPipe Hands' keypoints of the real video, frames x 21.
std::vector<std::array<Eigen::Vector2d, 21>> aslReference() {
  std::ifstream f(sharedData("asl-hand/asl_hand.full.json"));
  if (!f) return {};
  const nlohmann::json j = nlohmann::json::parse(f);
  std::vector<std::array<Eigen::Vector2d, 21>> ref;
  for (const auto& frame : j) {
    std::array<Eigen::Vector2d, 21> kp;
    for (int k = 0; k < 21; ++k) kp[k] = {frame[k][0].get<double>(), frame[k][1].get<double>()};
    ref.push_back(kp);
  }
  return ref;
}

// The bar: median at most 8 px, every frame's mean within 26 px
// (the upstream regression test's tolerance), in tracking mode (the crop from
// the last landmarks, the palm detector on the first frame and on loss).
// The detector over asl-hand against MediaPipe's reference: the median and the
// worst frame's mean keypoint error (px), palm detector runs, right-hand reads.
struct AslDetectorRun {
  double median = 0, worst_mean = 0;
  int frames = 0, palm_runs = 0, right = 0;
};
AslDetectorRun runDetectorOnAsl(const detect::DetectorConfig& cfg, const std::vector<std::array<Eigen::Vector2d, 21>>& ref) {
  AslDetectorRun r;
  cv::VideoCapture cap(sharedData("asl-hand/asl_hand.25fps.mp4"));
  EXPECT_TRUE(cap.isOpened());
  detect::HandDetector det(cfg);
  std::vector<double> all;
  cv::Mat frame;
  while (cap.read(frame) && r.frames < static_cast<int>(ref.size())) {
    const detect::HandDetection d = det.detect(frame);
    EXPECT_TRUE(d.found) << "frame " << r.frames << " presence " << d.presence;
    r.palm_runs += d.from_palm;
    r.right += d.right();
    double sum = 0;
    for (int k = 0; k < 21; ++k) {
      const double e = d.found ? (d.keypoints2d[k] - ref[static_cast<size_t>(r.frames)][k]).norm() : 1e9;
      all.push_back(e);
      sum += e;
    }
    r.worst_mean = std::max(r.worst_mean, sum / 21);
    ++r.frames;
  }
  if (all.empty()) return r;
  std::nth_element(all.begin(), all.begin() + static_cast<long>(all.size() / 2), all.end());
  r.median = all[all.size() / 2];
  return r;
}

// The detector with the networks of data/models/FOLDER over asl-hand; its
// median recorded as the test's property.
AslDetectorRun shippedNetworkOnAsl(const std::string& folder, const std::vector<std::array<Eigen::Vector2d, 21>>& ref) {
  const AslDetectorRun r =
      runDetectorOnAsl(detect::detectorConfigIn(std::string(DIGITEYES_DATA_DIR) + "/models/" + folder), ref);
  ::testing::Test::RecordProperty("median_px", std::to_string(r.median));
  return r;
}

TEST(DetectorOnRealVideo, AslHandWithinTheReferenceTolerance) {
  const auto ref = aslReference();
  if (ref.empty()) GTEST_SKIP() << sharedData("asl-hand") << " not here";
  const AslDetectorRun r = runDetectorOnAsl(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR), ref);
  const int frames = r.frames, palm_runs = r.palm_runs, right = r.right;
  const double median = r.median, worst_mean = r.worst_mean;
  ASSERT_EQ(frames, 325);
  RecordProperty("median_px", std::to_string(median));
  RecordProperty("worst_frame_mean_px", std::to_string(worst_mean));
  EXPECT_LE(median, 8.0);
  EXPECT_LE(worst_mean, 26.0);
  EXPECT_LE(palm_runs, 5) << "the palm detector should run on the first frame and on losses only";
  EXPECT_EQ(right, frames) << "asl-hand shows a right hand";
}

// MediaPipe Hands' full landmark network, converted from the npm package's
// TFLite file (scripts/convert-landmark-tflite; data/models/mediapipe-hands-full):
// the network the asl-hand reference was made with, so the detector with it
// reads that reference within about a pixel (the 2020 network: 7.5 px). A
// conversion with a layout, padding or weight error reads it tens of pixels off.
TEST(DetectorOnRealVideo, MediaPipesFullLandmarkNetworkReadsItsOwnReference) {
  const auto ref = aslReference();
  if (ref.empty()) GTEST_SKIP() << sharedData("asl-hand") << " not here";
  const AslDetectorRun r = shippedNetworkOnAsl("mediapipe-hands-full", ref);
  ASSERT_EQ(r.frames, 325);
  EXPECT_LE(r.median, 1.5);
  EXPECT_LE(r.worst_mean, 6.0);
  EXPECT_EQ(r.right, r.frames) << "asl-hand shows a right hand";
}

// MediaPipe Hands' lite landmark network from the same npm package
// (data/models/mediapipe-hands-lite; the converter's MaxPool): not the
// reference's network, so it reads the reference as an independent detector
// does, measured 6.34 px median and 14.3 px worst frame (the 2020 network 7.46
// and 19.1, docs/detection.md "Three landmark networks"); a wrong conversion
// (the pooling's padding, a weight layout) reads tens of pixels off.
TEST(DetectorOnRealVideo, MediaPipesLiteLandmarkNetworkReadsTheReferenceAsAnIndependentDetector) {
  const auto ref = aslReference();
  if (ref.empty()) GTEST_SKIP() << sharedData("asl-hand") << " not here";
  const AslDetectorRun r = shippedNetworkOnAsl("mediapipe-hands-lite", ref);
  ASSERT_EQ(r.frames, 325);
  EXPECT_LE(r.median, 7.0);
  EXPECT_GE(r.median, 1.5) << "the lite network is not the reference's own";
  EXPECT_LE(r.worst_mean, 20.0);
  EXPECT_EQ(r.right, r.frames) << "asl-hand shows a right hand";
}

// A synthetic full-hand sequence (the independent renderer) whose hand
// leaves the frame for 10 frames (frames 20-29: the same scene with the hand
// moved far out of view). Per frame: lost, and the median 2D keypoint error
// against the truth.
struct GapRun {
  std::vector<bool> lost;
  std::vector<double> median_px;
  int reacquisitions = 0;
};
constexpr int kGapFrames = 50, kGoneFrom = 20, kGoneTo = 30;  // gone: [from, to)

GapRun runWithGap(bool start_from_detector) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{},
                           std::make_unique<detect::HandDetector>(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR)));
  GapRun run;
  for (int i = 0; i < kGapFrames; ++i) {
    const ScenarioFrame sf = seq.frame(i);
    const bool gone = i >= kGoneFrom && i < kGoneTo;
    cv::Mat image;
    if (gone) {
      HandState away = sf.state;
      away.camera_t_palm_mm.x() += 5000;
      image = seq.renderer().render(away, sf.light, 1000 + i).image;
    } else {
      image = seq.render(i).image;
    }
    if (i == 0) {
      if (start_from_detector)
        EXPECT_EQ(gt.startFromDetector(image), "") << "the detector should start the tracker on frame 0";
      else
        gt.start(image, sf.state);
      if (!gt.started()) return run;
    }
    const TrackOutput out = gt.track(image);
    EXPECT_TRUE(out.state.allFinite()) << "frame " << i;
    run.lost.push_back(out.lost);
    double median = std::numeric_limits<double>::infinity();
    if (!gone) {
      const auto truth = seq.render(i).truth;
      const auto kp = keypoints3d(gt.model(), forwardKinematics(gt.model(), out.state));
      const auto names = gt.model().keypointNames();
      std::vector<double> err;
      for (size_t k = 0; k < names.size(); ++k)
        if (const Eigen::Vector2d* t = truth.keypoint2d(names[k]))
          err.push_back((seq.camera().project(kp[k]) - *t).norm());
      std::nth_element(err.begin(), err.begin() + err.size() / 2, err.end());
      median = err[err.size() / 2];
    }
    run.median_px.push_back(median);
    if (std::getenv("DIGITEYES_VERBOSE"))
      std::fprintf(stderr, "frame %d lost %d median %.1f px %s\n", i, int(out.lost), median,
                   out.events.empty() ? "" : out.events.back().substr(0, 90).c_str());
  }
  run.reacquisitions = gt.reacquisitions();
  return run;
}

// Started at the truth: lost while the hand is gone, and back within 3 frames
// of its return, as well as before (the templates captured at the start are
// aligned from the detector's pose, so its bias on this renderer goes away).
TEST(GuidedTracking, ReacquiresAHandThatLeavesAndReturns) {
  const GapRun r = runWithGap(false);
  ASSERT_EQ(r.lost.size(), static_cast<size_t>(kGapFrames));
  for (int i = 0; i < kGoneFrom; ++i) {
    EXPECT_FALSE(r.lost[i]) << "frame " << i;
    EXPECT_LT(r.median_px[i], 3) << "frame " << i;
  }
  for (int i = kGoneFrom; i < kGoneTo; ++i) EXPECT_TRUE(r.lost[i]) << "frame " << i << ": the hand is not in the image";
  int back = -1;
  for (int i = kGoneTo; i < kGapFrames && back < 0; ++i)
    if (!r.lost[i] && r.median_px[i] < 12) back = i;
  ASSERT_GE(back, 0) << "never regained";
  EXPECT_LE(back - kGoneTo, 2) << "regained at frame " << back << "; the hand returned at frame " << kGoneTo;
  EXPECT_LT(r.median_px.back(), 3) << "the track should settle on the hand again";
  EXPECT_GE(r.reacquisitions, 1);
}

// Started by the detector from nothing: the same, measured against the
// track's own quality before the gap (on this renderer the networks put the
// keypoints about 25 px from the truth, docs/detection.md, and the templates
// are captured there).
TEST(GuidedTracking, DetectorStartedTrackReacquiresAfterTheGap) {
  const GapRun r = runWithGap(true);
  ASSERT_EQ(r.lost.size(), static_cast<size_t>(kGapFrames));
  double before = 0;
  for (int i = 0; i < kGoneFrom; ++i) {
    EXPECT_FALSE(r.lost[i]) << "frame " << i;
    before = std::max(before, r.median_px[i]);
  }
  EXPECT_LT(before, 40);
  for (int i = kGoneFrom; i < kGoneTo; ++i) EXPECT_TRUE(r.lost[i]) << "frame " << i;
  int back = -1;
  for (int i = kGoneTo; i < kGapFrames && back < 0; ++i)
    if (!r.lost[i] && r.median_px[i] < before + 5) back = i;
  ASSERT_GE(back, 0) << "never regained";
  EXPECT_LE(back - kGoneTo, 2) << "regained at frame " << back;
}

// Detections that cannot be evidence (a NaN keypoint, keypoints far outside
// the frame) are ignored and counted; one that can is used, and the state stays
// finite throughout.
TEST(GuidedTracking, IgnoresUnusableDetectionsWithACount) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  detect::GuideConfig guide;
  guide.detect_every = 1;
  detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{}, nullptr, guide);
  gt.start(seq.render(0).image, seq.frame(0).state);
  const auto truth0 = seq.render(0).truth;
  detect::HandDetection good;
  good.found = true;
  good.presence = 1;
  good.handedness = 1;
  const auto& conv = keypointConvention();
  for (size_t i = 0; i < conv.size(); ++i) good.keypoints2d[i] = *truth0.keypoint2d(conv[i]);
  detect::HandDetection nan = good, far = good;
  nan.keypoints2d[8].x() = std::numeric_limits<double>::quiet_NaN();
  for (auto& p : far.keypoints2d) p += Eigen::Vector2d(5000, 0);
  std::optional<detect::HandDetection> none;
  const std::vector<std::optional<detect::HandDetection>> feed = {good, nan, far, none, good, nan};
  for (size_t i = 0; i < feed.size(); ++i) {
    const TrackOutput out = gt.trackWith(seq.render(static_cast<int>(i)).image, feed[i]);
    EXPECT_TRUE(out.state.allFinite()) << i;
    EXPECT_FALSE(out.lost) << i;
    const bool used = feed[i] && detect::unusableReason(*feed[i], 640, 480).empty();
    EXPECT_EQ(out.evidence_keypoints > 0, used) << i;
  }
  EXPECT_EQ(gt.ignoredDetections(), 3);
}

// A detection of a rendered frame made from its truth (a perfect detector),
// each keypoint moved by `shift` pixels.
detect::HandDetection truthDetection(const SyntheticSequence& seq, int frame, const Eigen::Vector2d& shift = {0, 0}) {
  detect::HandDetection d;
  d.found = true;
  d.presence = 1;
  d.handedness = 1;
  const auto truth = seq.render(frame).truth;
  const auto& conv = keypointConvention();
  for (size_t i = 0; i < conv.size(); ++i) d.keypoints2d[i] = *truth.keypoint2d(conv[i]) + shift;
  return d;
}

// The detector's trust as evidence after a given pose (GuideConfig::pose_start_trust):
// fixed (0: never evidence, the pure method's track; 1: evidence from the
// first frame), or judged over the first frames by the detector's agreement
// with the track: a detector that agrees is trusted, one that is off by
// 0.15 hand sizes is not used, and the track is then the pure method's.
TEST(GuidedTracking, DetectorTrustAfterAGivenPose) {
  const SyntheticSequence seq("full-hand", {640, 480}, 8, DIGITEYES_DATA_DIR);
  const int n = 7;
  auto run = [&](double pose_start_trust, const Eigen::Vector2d& shift, std::vector<TrackOutput>* outs) {
    detect::GuideConfig guide;
    guide.pose_start_trust = pose_start_trust;
    guide.trust_frames = 4;
    guide.shape_rate = 0;
    detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{}, nullptr, guide);
    gt.start(seq.render(0).image, seq.frame(0).state);
    std::vector<double> trust;
    for (int f = 1; f <= n; ++f) {
      const TrackOutput out = gt.trackWith(seq.render(f).image, truthDetection(seq, f, shift));
      if (outs) outs->push_back(out);
      trust.push_back(gt.trust());
    }
    return std::make_pair(trust, gt.trustAgreement());
  };
  std::vector<TrackOutput> never, off;
  const auto [t0, a0] = run(0, {0, 0}, &never);
  for (size_t i = 0; i < never.size(); ++i) EXPECT_EQ(never[i].evidence_keypoints, 0) << i;
  EXPECT_EQ(t0.back(), 0);
  const auto [t1, a1] = run(1, {0, 0}, nullptr);
  EXPECT_EQ(t1.front(), 1);
  // Judged: undecided for 3 frames, decided at the 4th.
  const auto [tj, aj] = run(-1, {0, 0}, nullptr);
  EXPECT_EQ(tj[0], -1);
  EXPECT_EQ(tj[2], -1);
  EXPECT_EQ(tj[3], 1) << "agreement " << aj;
  EXPECT_LT(aj, 0.03);  // the truth itself: the track's own error
  // A detector off by 0.15 hand sizes (the wrist to the middle MCP is about 110 px here).
  const auto [tf, af] = run(-1, {0, 16.5}, &off);
  EXPECT_EQ(tf.back(), 0) << "agreement " << af;
  EXPECT_GT(af, 0.1);
  for (size_t i = 0; i < off.size(); ++i) {
    EXPECT_EQ(off[i].evidence_keypoints, 0) << i;
    // The same track as without a detector at all.
    EXPECT_TRUE(off[i].state.joints_rad.isApprox(never[i].state.joints_rad, 1e-12)) << i;
  }
}

// The person's palm (GuideConfig::shape_rate): a trusted detector that puts
// the wrist 8 mm away from the model's point (in the palm frame, every frame)
// moves the tracker's wrist keypoint there; the fingers' keypoints and the
// track's state stay put.
TEST(GuidedTracking, PalmKeypointsMoveToWhereATrustedDetectorPutsThem) {
  const int n = 30;
  const SyntheticSequence seq("full-hand", {640, 480}, n + 1, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  const auto [wl, wp] = m.keypoint("wrist");
  ASSERT_GE(wl, 0);
  const Eigen::Vector3d moved = wp + Eigen::Vector3d(0, -8, 0);  // 8 mm toward the forearm
  detect::GuideConfig guide;
  guide.pose_start_trust = 1;
  guide.shape_rate = 0.1;
  TrackerConfig cfg;
  cfg.keypoint_weight = 0;  // the shape alone: no pull on the state
  detect::GuidedTracker gt(m, seq.camera(), cfg, nullptr, guide);
  gt.start(seq.render(0).image, seq.frame(0).state);
  const size_t wrist = 0;  // keypointConvention order
  TrackOutput out;
  for (int f = 1; f <= n; ++f) {
    detect::HandDetection d = truthDetection(seq, f);
    const Pose pose = forwardKinematics(m, seq.frame(f).state);
    d.keypoints2d[wrist] = seq.camera().project(pose.camera_T_link[static_cast<size_t>(wl)] * moved);
    out = gt.trackWith(seq.render(f).image, d);
  }
  const auto [l2, p2] = gt.tracker().model().keypoint("wrist");
  EXPECT_EQ(l2, wl);
  EXPECT_LT((p2 - moved).norm(), 2.0) << p2.transpose();
  EXPECT_GT(gt.shapeOffsetMaxMm(), 6.0);
  // The MCPs (also palm points) barely move: the detector agrees with the model there.
  const auto [ml, mp] = m.keypoint("middle_finger_mcp");
  const auto [ml2, mp2] = gt.tracker().model().keypoint("middle_finger_mcp");
  const Pose rest = forwardKinematics(m, seq.frame(n).state);
  const Pose now = forwardKinematics(gt.tracker().model(), seq.frame(n).state);
  EXPECT_LT((rest.camera_T_link[static_cast<size_t>(ml)] * mp - now.camera_T_link[static_cast<size_t>(ml2)] * mp2).norm(), 1.5);
  EXPECT_FALSE(out.lost);
}

// Honest loss with a trusted detector (GuideConfig::finger_disagreement): a
// finger put a radian off while the detector sees it where it is is re-fitted
// to the detector on the next frame (and stays off without the check); a
// finger the detector puts where the model cannot reach is reported (its
// links' detector_agrees false, the confidence scaled); a palm the detector
// sees elsewhere makes the frame lost, and re-acquired.
TEST(GuidedTracking, FingersThatDisagreeWithATrustedDetectorAreReFittedOrReported) {
  const int n = 12;
  const SyntheticSequence seq("full-hand", {640, 480}, n + 2, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  const int mcp = m.jointIndex("index_mcp"), pip = m.jointIndex("index_pip");
  ASSERT_GE(mcp, 0);
  ASSERT_GE(pip, 0);
  auto run = [&](double check, const std::function<detect::HandDetection(int)>& det, bool bend = true) {
    detect::GuideConfig guide;
    guide.pose_start_trust = 1;
    guide.finger_disagreement = check;
    TrackerConfig cfg;
    if (!bend) cfg.keypoint_weight = 0;  // the templates alone hold the hand where the image has it
    detect::GuidedTracker gt(m, seq.camera(), cfg, nullptr, guide);
    gt.start(seq.render(0).image, seq.frame(0).state);
    for (int f = 1; f <= n; ++f) gt.trackWith(seq.render(f).image, truthDetection(seq, f));
    // The index bent a radian further (joint limits permitting) than the image shows.
    if (bend) {
      HandState off = gt.tracker().state();
      off.joints_rad[mcp] += 1.0;
      off.joints_rad[pip] += 0.6;
      gt.tracker().setState(off);
    }
    const int f = n + 1;
    const TrackOutput out = gt.trackWith(seq.render(f).image, det(f));
    const FrameRecord rec = gt.record(out, f, 0);
    return std::make_tuple(out, rec, gt.fingerRefits(), gt.fingersDisagreeing());
  };
  auto truth = [&](int f) { return truthDetection(seq, f); };
  {
    const auto [out, rec, refits, still] = run(0.12, truth);
    const double e = std::abs(out.state.joints_rad[mcp] - seq.frame(n + 1).state.joints_rad[mcp]);
    EXPECT_LT(e, 0.15) << "index MCP off by " << e;
    EXPECT_EQ(refits, 1);
    EXPECT_EQ(still, 0);
    EXPECT_FALSE(out.lost);
    bool said = false;
    for (const auto& ev : out.events) said = said || ev.rfind("re-fitted to the detector: index", 0) == 0;
    EXPECT_TRUE(said);
    for (const auto& [name, v] : rec.links) {
      ASSERT_TRUE(v.detector_agrees.has_value()) << name;
      EXPECT_TRUE(*v.detector_agrees) << name;
    }
  }
  {
    // Without the check the frame reads as tracked, the finger still off.
    const auto [out, rec, refits, still] = run(0, truth);
    const double e = std::abs(out.state.joints_rad[mcp] - seq.frame(n + 1).state.joints_rad[mcp]);
    EXPECT_GT(e, 0.3);
    EXPECT_EQ(refits, 0);
    for (const auto& [name, v] : rec.links) EXPECT_FALSE(v.detector_agrees.has_value()) << name;
  }
  {
    // The detector's index tip, DIP and PIP 120 px beside the hand: out of
    // the finger's reach, so it stays reported.
    auto aside = [&](int f) {
      detect::HandDetection d = truthDetection(seq, f);
      const auto& conv = keypointConvention();
      for (size_t i = 0; i < conv.size(); ++i)
        if (conv[i] == "index_finger_pip" || conv[i] == "index_finger_dip" || conv[i] == "index_finger_tip")
          d.keypoints2d[i] += Eigen::Vector2d(120, 120);
      return d;
    };
    const auto [out, rec, refits, still] = run(0.12, aside);
    EXPECT_GE(still, 1);
    for (const auto& [name, v] : rec.links) {
      ASSERT_TRUE(v.detector_agrees.has_value()) << name;
      EXPECT_EQ(*v.detector_agrees, name.rfind("index", 0) != 0) << name;
    }
  }
  {
    // The whole detection 0.2 hand sizes aside (no pull: the templates keep the hand where it is): the palm disagrees, the frame is lost and re-acquired.
    const auto t = seq.render(n + 1).truth;
    const double size = (*t.keypoint2d("wrist") - *t.keypoint2d("middle_finger_mcp")).norm();
    auto shifted = [&](int f) { return truthDetection(seq, f, Eigen::Vector2d(0.2 * size, 0)); };
    const auto [out, rec, refits, still] = run(0.12, shifted, false);
    bool palm = false, reacquired = false;
    for (const auto& ev : out.events) {
      palm = palm || ev.rfind("lost: the palm is", 0) == 0;
      reacquired = reacquired || ev.rfind("re-acquired from the detector", 0) == 0;
    }
    EXPECT_TRUE(palm);
    EXPECT_TRUE(reacquired);
  }
}

// A detection that reads the other hand (GuideConfig::min_side_probability:
// the landmark network's handedness gives the tracked side under 0.5, as when
// it reads a turning palm as its mirror image) is not used: no evidence, the
// same track as with no detection, an event and a count; a lost frame is not
// re-acquired from it (it is from the same keypoints read as this hand). While
// the detector's readings mostly give the other side (a hand chosen against
// it), its detections are used.
TEST(GuidedTracking, DetectionsOfTheOtherHandAreNotUsed) {
  const int n = 6;
  const SyntheticSequence seq("full-hand", {640, 480}, n + 2, DIGITEYES_DATA_DIR);
  auto other = [&](int f) {
    detect::HandDetection d = truthDetection(seq, f, Eigen::Vector2d(4, 0));
    d.handedness = 0.1f;  // the model is a right hand
    return d;
  };
  auto make = [&](double min_side) {
    detect::GuideConfig guide;
    guide.pose_start_trust = 1;
    guide.shape_rate = 0;
    guide.min_side_probability = min_side;
    auto gt = std::make_unique<detect::GuidedTracker>(seq.model(), seq.camera(), TrackerConfig{}, nullptr, guide);
    gt->start(seq.render(0).image, seq.frame(0).state);
    for (int f = 1; f < n; ++f) gt->trackWith(seq.render(f).image, truthDetection(seq, f));
    return gt;
  };
  ASSERT_EQ(seq.model().side, Side::Right);
  {
    auto with = make(0.5), without = make(0.5);
    const TrackOutput a = with->trackWith(seq.render(n).image, other(n));
    const TrackOutput b = without->trackWith(seq.render(n).image, std::nullopt);
    EXPECT_EQ(a.evidence_keypoints, 0);
    EXPECT_TRUE(a.state.joints_rad.isApprox(b.state.joints_rad, 1e-12));
    EXPECT_TRUE(a.state.camera_t_palm_mm.isApprox(b.state.camera_t_palm_mm, 1e-9));
    EXPECT_EQ(with->otherHandDetections(), 1);
    bool said = false;
    for (const auto& ev : a.events) said = said || ev.rfind("detection not used: it reads the other hand", 0) == 0;
    EXPECT_TRUE(said);
    // The check off: the same detection is evidence.
    auto off = make(0);
    EXPECT_GT(off->trackWith(seq.render(n).image, other(n)).evidence_keypoints, 0);
    EXPECT_EQ(off->otherHandDetections(), 0);
  }
  {
    // Lost (the state moved 80 mm off the hand): not re-acquired from the other hand's reading, re-acquired from this hand's.
    auto lose = [&](detect::GuidedTracker& gt, const detect::HandDetection& d) {
      HandState s = gt.tracker().state();
      s.camera_t_palm_mm.x() += 80;
      gt.tracker().setState(s);
      return gt.trackWith(seq.render(n).image, d);
    };
    auto a = make(0.5), b = make(0.5);
    const TrackOutput mirrored = lose(*a, other(n));
    detect::HandDetection same = other(n);
    same.handedness = 0.9f;
    const TrackOutput right = lose(*b, same);
    auto reacquired = [](const TrackOutput& o) {
      for (const auto& ev : o.events)
        if (ev.rfind("re-acquired from the detector", 0) == 0) return true;
      return false;
    };
    EXPECT_TRUE(right.lost == false && reacquired(right));
    EXPECT_TRUE(mirrored.lost);
    EXPECT_FALSE(reacquired(mirrored));
    EXPECT_EQ(a->reacquisitions(), 0);
  }
  {
    // The detector reads the other side on most frames: its detections are used.
    detect::GuideConfig guide;
    guide.pose_start_trust = 1;
    guide.shape_rate = 0;
    detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{}, nullptr, guide);
    gt.start(seq.render(0).image, seq.frame(0).state);
    std::vector<int> used;
    for (int f = 1; f <= 4; ++f) used.push_back(gt.trackWith(seq.render(f).image, other(f)).evidence_keypoints > 0);
    EXPECT_EQ(used, (std::vector<int>{0, 1, 1, 1}));
    EXPECT_EQ(gt.otherHandDetections(), 1);
  }
}

// A start from the detector takes the hand's side from one detection's
// handedness. When the detections of the first frames (GuideConfig::
// side_window) mostly read the other hand, the track restarts as that hand:
// here the start's detection reads a left hand (the model is mirrored and its
// palm turned over to match), the next ones a right hand. A doubtful
// detection (presence under GuideConfig::start_presence) starts nothing.
TEST(GuidedTracking, AStartReadAsTheOtherHandIsRestartedAsThisOne) {
  const int n = 6;
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  ASSERT_EQ(seq.model().side, Side::Right);
  auto palmError = [&](const detect::GuidedTracker& gt, int f) {
    return Eigen::AngleAxisd(gt.tracker().state().camera_R_palm.inverse() * seq.frame(f).state.camera_R_palm).angle();
  };
  auto run = [&](int side_window, std::vector<TrackOutput>* outs) {
    detect::GuideConfig guide;
    guide.side_window = side_window;
    auto gt = std::make_unique<detect::GuidedTracker>(seq.model(), seq.camera(), TrackerConfig{}, nullptr, guide);
    detect::HandDetection first = truthDetection(seq, 0);
    first.handedness = 0.02f;  // read as a left hand
    EXPECT_EQ(gt->startFromDetection(seq.render(0).image, first), "");
    EXPECT_EQ(gt->model().side, Side::Left);
    for (int f = 1; f <= n; ++f) {
      const TrackOutput o = gt->trackWith(seq.render(f).image, truthDetection(seq, f));  // a right hand
      if (outs) outs->push_back(o);
    }
    return gt;
  };
  std::vector<TrackOutput> outs;
  const auto switched = run(15, &outs);
  EXPECT_EQ(switched->model().side, Side::Right);
  EXPECT_EQ(switched->sideSwitches(), 1);
  int at = -1;
  for (size_t i = 0; i < outs.size(); ++i)
    for (const auto& ev : outs[i].events)
      if (ev.rfind("restarted as the right hand: 3 of the start's first 3 detections read it", 0) == 0) at = static_cast<int>(i) + 1;
  EXPECT_EQ(at, 3) << "the third detection reading the right hand restarts the track";
  EXPECT_LT(palmError(*switched, n), 0.35);
  const auto kept = run(0, nullptr);
  EXPECT_EQ(kept->model().side, Side::Left);
  EXPECT_EQ(kept->sideSwitches(), 0);
  EXPECT_GT(palmError(*kept, n), 1.5) << "the mirrored model holds the palm turned over";
  // A doubtful detection does not start a track; a sure one of the same keypoints does.
  detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{}, nullptr);
  detect::HandDetection weak = truthDetection(seq, 0);
  weak.presence = 0.6f;
  EXPECT_EQ(gt.startFromDetection(seq.render(0).image, weak), "a doubtful hand (presence 0.60; a start needs 0.90)");
  EXPECT_FALSE(gt.started());
  weak.presence = 0.95f;
  EXPECT_EQ(gt.startFromDetection(seq.render(0).image, weak), "");
  EXPECT_TRUE(gt.started());
}

// A lost frame is re-acquired from a detection of that very frame: when the
// detection handed over is an older frame's (the detector thread's, through
// the motion model), the tracker's own detector runs on the frame. Here the
// older detection (frame 5's, handed over with frame 6) lies 60 px aside: the
// re-acquired hand is where frame 6 shows it (about the detector's error on
// this renderer), not there.
TEST(GuidedTracking, ALostFrameIsReacquiredFromItsOwnDetection) {
  const int n = 6;
  const SyntheticSequence seq("full-hand", {640, 480}, n + 1, DIGITEYES_DATA_DIR);
  detect::GuideConfig guide;
  guide.pose_start_trust = 1;
  guide.shape_rate = 0;
  detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{},
                           std::make_unique<detect::HandDetector>(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR)),
                           guide);
  gt.start(seq.render(0).image, seq.frame(0).state);
  for (int f = 1; f < n; ++f) gt.trackFrame(seq.render(f).image, f, truthDetection(seq, f), f);
  HandState off = gt.tracker().state();
  off.camera_t_palm_mm.x() += 80;  // the track lost (the hand moved on as far)
  gt.tracker().setState(off);
  const cv::Mat frame = seq.render(n).image;
  const detect::HandDetection older = truthDetection(seq, n - 1, Eigen::Vector2d(60, 0));
  const auto t0 = std::chrono::steady_clock::now();
  const TrackOutput out = gt.trackFrame(frame, n, older, n - 1);
  const double wall_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  // The frame's time (its line's `ms`, the summary's tracker ms/frame) is all
  // the tracker thread spent on it: the lost track, the detector's run, the
  // fit and the second track; not only the last track's passes.
  EXPECT_GE(out.timings.total_ms, 0.9 * wall_ms) << "the re-acquisition's work is missing from the frame's time";
  EXPECT_LE(out.timings.total_ms, wall_ms);
  bool reacquired = false;
  for (const auto& ev : out.events) reacquired = reacquired || ev.rfind("re-acquired from the detector", 0) == 0;
  EXPECT_TRUE(reacquired);
  EXPECT_FALSE(out.lost);
  const auto truth = seq.render(n).truth;
  const auto kp = keypoints3d(gt.model(), forwardKinematics(gt.model(), out.state));
  const auto names = gt.model().keypointNames();
  std::vector<double> err;
  for (size_t k = 0; k < names.size(); ++k)
    if (const Eigen::Vector2d* t = truth.keypoint2d(names[k])) err.push_back((seq.camera().project(kp[k]) - *t).norm());
  ASSERT_FALSE(err.empty());
  std::nth_element(err.begin(), err.begin() + static_cast<long>(err.size() / 2), err.end());
  EXPECT_LT(err[err.size() / 2], 25.0) << "re-acquired where the older detection put the hand";
}

// An older frame's detection (trackFrame, the detector thread's with
// --detect-every 2) weighs as a fresh one while the hand is still
// (GuideConfig::aged_sigma_hand): on a still frame with a detection 6 px off
// the truth every second frame, the track settles where the two terms
// balance and stays there; with the aged weight halved (sigma 0, the old
// rule) that balance moves every frame, a saw-tooth the output shows as
// jitter. A moving keypoint's aged weight falls as the motion model's
// uncertainty grows.
TEST(GuidedTracking, AnAgedDetectionOfAStillHandWeighsAsAFreshOne) {
  EXPECT_DOUBLE_EQ(detect::agedEvidenceFactor(3, 0, 1), 1.0);
  EXPECT_DOUBLE_EQ(detect::agedEvidenceFactor(3, 3, 1), 0.5);
  EXPECT_NEAR(detect::agedEvidenceFactor(3, 3, 3), 0.1, 1e-12);
  EXPECT_DOUBLE_EQ(detect::agedEvidenceFactor(0, 0, 1), 0.5);
  EXPECT_DOUBLE_EQ(detect::agedEvidenceFactor(3, std::numeric_limits<double>::infinity(), 1), 0.0);
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  const cv::Mat still = seq.render(0).image;
  const detect::HandDetection det = truthDetection(seq, 0, Eigen::Vector2d(6, 0));
  auto sawtooth = [&](double sigma) {
    detect::GuideConfig guide;
    guide.pose_start_trust = 1;
    guide.shape_rate = 0;
    guide.aged_sigma_hand = sigma;
    detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{}, nullptr, guide);
    gt.start(still, seq.frame(0).state);
    std::vector<std::array<Eigen::Vector2d, 21>> kp;
    for (int f = 1; f <= 16; ++f) {
      const bool own = f % 2 == 0;
      const TrackOutput out = gt.trackFrame(still, f, det, own ? f : f - 1);
      const FrameRecord rec = gt.record(out, f, 0);
      std::array<Eigen::Vector2d, 21> k;
      const auto& conv = keypointConvention();
      for (size_t i = 0; i < conv.size(); ++i) k[i] = *rec.keypoint2d(conv[i]);
      kp.push_back(k);
    }
    // The last frames' mean |k(f+1) - 2 k(f) + k(f-1)| (the jitter of docs/detection.md).
    double sum = 0;
    int n = 0;
    for (size_t f = kp.size() - 6; f + 1 < kp.size(); ++f)
      for (size_t i = 0; i < 21; ++i, ++n) sum += (kp[f + 1][i] - 2 * kp[f][i] + kp[f - 1][i]).norm();
    return sum / n;
  };
  const double steady = sawtooth(0.03), halved = sawtooth(0);
  EXPECT_LT(steady, 0.3) << "the track keeps moving on a still frame";
  EXPECT_GT(halved, 5 * steady) << "the old rule's saw-tooth is gone from the test's frames (so it cannot fail)";
  RecordProperty("jitter_px", std::to_string(steady) + " (halved: " + std::to_string(halved) + ")");
  std::printf("still frame, detection every 2nd frame: jitter %.4f px/frame^2 (aged weight halved: %.4f)\n", steady,
              halved);
}

// A landmark crop shrunk onto the palm reads a hand of half the size, which
// the metric model puts at twice the depth (GuideConfig::recrop_depth_ratio):
// a re-acquisition from such a reading is read again by the detector on the
// crop where the hand was last tracked well, and that reading (of the real
// frame) is taken; with the ratio 0 the track re-acquires the far hand, and
// so it does when the second reading finds no hand (a blank frame).
TEST(GuidedTracking, AReacquisitionThatPutsTheHandFartherIsReadAgainWhereItWasSeen) {
  const int n = 5;
  const SyntheticSequence seq("full-hand", {640, 480}, n + 1, DIGITEYES_DATA_DIR);
  const double truth_z = seq.frame(n).state.camera_t_palm_mm.z();
  auto run = [&](double ratio, std::vector<std::string>* events, bool blank = false) {
    detect::GuideConfig guide;
    guide.pose_start_trust = 1;
    guide.shape_rate = 0;
    guide.recrop_depth_ratio = ratio;
    detect::GuidedTracker gt(seq.model(), seq.camera(), TrackerConfig{},
                             std::make_unique<detect::HandDetector>(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR)),
                             guide);
    gt.start(seq.render(0).image, seq.frame(0).state);
    for (int f = 1; f < n; ++f) gt.trackFrame(seq.render(f).image, f, truthDetection(seq, f), f);
    // The collapsed reading: the hand's keypoints shrunk to half about the middle MCP.
    detect::HandDetection small = truthDetection(seq, n);
    const Eigen::Vector2d c = small.keypoints2d[9];
    for (auto& k : small.keypoints2d) k = c + 0.5 * (k - c);
    small.rect = detect::nextRect(small.keypoints2d);
    const cv::Mat frame = seq.render(n).image;
    const TrackOutput out = gt.trackFrame(blank ? cv::Mat(frame.size(), frame.type(), cv::Scalar::all(90)) : frame, n,
                                          small, n);
    if (events) *events = out.events;
    EXPECT_EQ(gt.reacquisitions(), 1) << "the collapsed reading disagrees with the track: lost, re-acquired";
    EXPECT_EQ(gt.recrops(), ratio > 0 && !blank ? 1 : 0);
    return out.state.camera_t_palm_mm.z();
  };
  std::vector<std::string> events;
  const double z = run(1.2, &events);
  const double z_off = run(0, nullptr);
  const double z_blank = run(1.2, nullptr, true);
  EXPECT_NEAR(z / truth_z, 1.0, 0.12) << "the re-acquisition read where the hand was";
  EXPECT_GT(z_off / truth_z, 1.5) << "without it, the half-size reading is the hand far away";
  EXPECT_GT(z_blank / truth_z, 1.5) << "a second reading without a hand leaves the first";
  bool said = false;
  for (const auto& e : events) said = said || e.rfind("read again where the hand was", 0) == 0;
  EXPECT_TRUE(said);
}

// Template refresh gated by the trusted detector (GuideConfig::refresh_agreement):
// the index finger's templates spoilt (negated) while the track and the
// detector agree on where the finger is: they are recaptured and match the
// image again; without the refresh they stay spoilt.
TEST(GuidedTracking, TemplatesThatStopMatchingAreRefreshedWhereTheDetectorAgrees) {
  const SyntheticSequence seq("full-hand", {640, 480}, 4, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  auto run = [&](double refresh) {
    detect::GuideConfig guide;
    guide.pose_start_trust = 1;
    guide.refresh_agreement = refresh;
    guide.refresh_match = 0.3;
    detect::GuidedTracker gt(m, seq.camera(), TrackerConfig{}, nullptr, guide);
    gt.start(seq.render(0).image, seq.frame(0).state);
    TemplateSet t = gt.tracker().templates();
    for (auto& level : t.levels)
      for (size_t j = 0; j < m.links.size(); ++j)
        if (m.links[j].chain == "index")
          for (auto& v : level.views[j]) v.value = -v.value;
    gt.tracker().setTemplates(t);
    double worst = 1;
    for (int f = 1; f <= 3; ++f) {
      const TrackOutput out = gt.trackWith(seq.render(f).image, truthDetection(seq, f));
      if (f < 3) continue;
      const FrameRecord rec = gt.record(out, f, 0);
      for (const auto& [name, v] : rec.links)
        if (name.rfind("index", 0) == 0 && v.match) worst = std::min(worst, *v.match);
    }
    return std::make_pair(worst, gt.templateRefreshes());
  };
  const auto [with, refreshes] = run(0.1);
  const auto [without, none] = run(0);
  EXPECT_GE(refreshes, 1);
  EXPECT_EQ(none, 0);
  EXPECT_GT(with, 0.5);
  EXPECT_LT(without, 0.3);
}

TEST(GuidedTracking, SetKeypointPointRefusesUnknownNamesAndLinks) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  Tracker t(seq.model(), seq.camera(), TrackerConfig{});
  EXPECT_THROW(t.setKeypointPoint("elbow", 0, {0, 0, 0}), InputError);
  EXPECT_THROW(t.setKeypointPoint("wrist", 99, {0, 0, 0}), InputError);
  EXPECT_THROW(t.setKeypointPoint("wrist", 0, {std::nan(""), 0, 0}), InputError);
  t.setKeypointPoint("index_finger_mcp", 0, {1, 2, 3});
  EXPECT_EQ(t.model().keypoint("index_finger_mcp").first, 0);
  EXPECT_EQ(t.model().keypointNames().size(), 21u);
}

// The person's palm (IkOptions::fit_palm): fitted to MediaPipe's metric 3D
// keypoints of the real hand (asl-hand's world landmarks, hand-centred, put
// 400 mm in front of the camera), the wrist point and finger anchors move and
// the fit's error falls below that of the link lengths alone.
TEST(PalmFit, MediaPipeWorldLandmarksFitBetterWithThePalm) {
  std::ifstream f(sharedData("asl-hand/asl_hand_3d.full.json"));
  if (!f) GTEST_SKIP() << "asl-hand not here";
  const nlohmann::json j = nlohmann::json::parse(f);
  const HandModel model = loadModel(test::data("models/full-hand.yaml"));
  const auto& names = keypointConvention();
  std::vector<double> plain, palm;
  for (int frame : {0, 100, 200, 300}) {
    std::map<std::string, Eigen::Vector3d> kp;
    for (int k = 0; k < 21; ++k)
      kp[names[k]] = 1000.0 * Eigen::Vector3d(j[frame][k][0].get<double>(), j[frame][k][1].get<double>(),
                                              j[frame][k][2].get<double>()) +
                     Eigen::Vector3d(0, 0, 400);
    IkOptions a;
    a.fit_shape = true;
    IkOptions b = a;
    b.fit_palm = true;
    const IkResult ra = fitKeypoints3d(model, kp, a), rb = fitKeypoints3d(model, kp, b);
    ASSERT_TRUE(ra.ok && rb.ok);
    plain.push_back(ra.rms);
    palm.push_back(rb.rms);
    EXPECT_LT(rb.rms, ra.rms) << "frame " << frame;
    // The wrist point moved (it lies on the palm).
    EXPECT_GT((rb.model.keypoint("wrist").second - ra.model.keypoint("wrist").second).norm(), 0.5) << frame;
  }
  RecordProperty("rms_lengths_mm", std::to_string(plain[0]));
  RecordProperty("rms_palm_mm", std::to_string(palm[0]));
  std::printf("3D fit rms, mm (frames 0 100 200 300): lengths only %.1f %.1f %.1f %.1f; with the palm %.1f %.1f %.1f %.1f\n",
              plain[0], plain[1], plain[2], plain[3], palm[0], palm[1], palm[2], palm[3]);
}

// The fit from scratch to a detection (start, re-acquisition) keeps, of its
// starts' solutions, the least bent of those about as good (IkOptions::select_within): on
// stop-gesture (seed 2) the landmark network reads the flat, frontal hand
// with a short palm, and the lowest-residual solution tilts the palm and
// bends all four fingers about 1.2 rad at the MCPs to match; the least bent
// solution within 10% of its RMS keeps the fingers within a few tenths of
// straight (the truth: 0) at a residual barely higher.
TEST(StartFit, AFlatHandIsNotReadAsBentFingers) {
  const SyntheticSequence seq("stop-gesture", {640, 480}, 2, DIGITEYES_DATA_DIR);
  const RenderedFrame f0 = seq.render(0);
  detect::HandDetector det(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR));
  const detect::HandDetection d = det.detect(f0.image);
  ASSERT_TRUE(d.found);
  const HandModel m = detect::modelForDetection(seq.model(), d, false);
  const HandState truth = seq.frame(0).state;
  auto worstMcp = [&](const HandState& s) {
    double worst = 0;
    for (const char* j : {"index_mcp", "middle_mcp", "ring_mcp", "pinky_mcp"}) {
      const int k = m.jointIndex(j);
      EXPECT_GE(k, 0) << j;
      if (k >= 0) worst = std::max(worst, std::abs(s.joints_rad[k] - truth.joints_rad[k]));
    }
    return worst;
  };
  IkOptions by_rms;
  by_rms.select_within = 0;
  const IkResult a = detect::fitDetection(m, seq.camera(), d, nullptr, by_rms);
  const IkResult b = detect::fitDetection(m, seq.camera(), d, nullptr, IkOptions{});
  ASSERT_TRUE(a.ok && b.ok);
  std::printf("worst MCP error, rad: lowest residual %.3f (%.2f px), with the prior %.3f (%.2f px)\n", worstMcp(a.state),
              a.rms, worstMcp(b.state), b.rms);
  EXPECT_GT(worstMcp(a.state), 0.5) << "the ambiguity this test is about is gone: choose another frame";
  EXPECT_LT(worstMcp(b.state), 0.3);
  EXPECT_LT(b.rms, a.rms + 1.5);
}

// The starts of a fit from scratch are solved on IkOptions::threads threads:
// the same state, bit for bit, on 1, 2 or 5 (each start into its own slot,
// chosen from in start order).
TEST(StartFit, TheSameFitOnAnyNumberOfThreads) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  const detect::HandDetection d = truthDetection(seq, 0, Eigen::Vector2d(3, -2));
  std::vector<IkResult> fits;
  for (int threads : {1, 2, 5}) {
    IkOptions o;
    o.threads = threads;
    fits.push_back(detect::fitDetection(seq.model(), seq.camera(), d, nullptr, o));
    ASSERT_TRUE(fits.back().ok) << threads;
  }
  for (size_t i = 1; i < fits.size(); ++i) {
    EXPECT_EQ(fits[i].rms, fits[0].rms);
    EXPECT_EQ(fits[i].state.joints_rad, fits[0].state.joints_rad);
    EXPECT_EQ(fits[i].state.camera_t_palm_mm, fits[0].state.camera_t_palm_mm);
    EXPECT_EQ(fits[i].state.camera_R_palm.coeffs(), fits[0].state.camera_R_palm.coeffs());
  }
}

// The detector thread: results carry their frame index, a frame submitted
// while another waits replaces it (counted), a waited-for frame arrives, and
// stop() joins with nothing after it.
TEST(DetectorWorker, LatestWinsResultsByFrameIndex) {
  detect::DetectorWorker w(std::make_unique<detect::HandDetector>(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR)));
  const cv::Mat blank(120, 160, CV_8UC3, cv::Scalar(90, 90, 90));
  const cv::Mat hand = cv::imread(test::data("images/table.jpg"));
  for (int i = 0; i < 20; ++i) w.submit(i, i % 2 ? blank : hand);  // far faster than the detector
  const auto last = w.resultFor(19, std::chrono::milliseconds(5000));
  ASSERT_TRUE(last.has_value()) << "the last frame submitted is always detected";
  EXPECT_EQ(last->frame, 19);
  EXPECT_FALSE(last->detection.found);
  EXPECT_EQ(w.submitted(), 20);
  EXPECT_GT(w.skipped(), 0) << "latest wins: frames submitted while one waited are skipped";
  EXPECT_EQ(w.skipped() + w.detected(), 20);
  const auto n = w.newest();
  ASSERT_TRUE(n.has_value());
  EXPECT_EQ(n->frame, 19);
  // A frame never submitted is not waited for.
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(w.resultFor(1000, std::chrono::milliseconds(3000)).has_value());
  EXPECT_LT(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(1000));
  w.stop();
  w.submit(21, blank);  // after stop: ignored
  EXPECT_EQ(w.submitted(), 20);
}

// With waiting slots for frames handed over ahead (the track session's
// look-ahead): none is replaced while there is room, they are detected in the
// order given, and newest(i) is never a frame after i.
TEST(DetectorWorker, WaitingSlotsKeepFramesHandedOverAhead) {
  detect::DetectorWorker w(std::make_unique<detect::HandDetector>(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR)),
                           3);
  const cv::Mat hand = cv::imread(test::data("images/table.jpg"));
  ASSERT_FALSE(hand.empty());
  for (int i = 0; i < 3; ++i) w.submit(10 + i, hand);  // faster than the detector: all wait
  const auto last = w.resultFor(12, std::chrono::milliseconds(10000));
  ASSERT_TRUE(last.has_value());
  EXPECT_EQ(w.skipped(), 0) << "three waiting slots: nothing replaced";
  EXPECT_EQ(w.detected(), 3);
  for (int i = 10; i < 13; ++i) EXPECT_TRUE(w.resultFor(i).has_value()) << i;
  ASSERT_TRUE(w.newest(11).has_value());
  EXPECT_EQ(w.newest(11)->frame, 11) << "the newest up to frame 11, not the later 12";
  EXPECT_EQ(w.newest()->frame, 12);
  EXPECT_FALSE(w.newest(9).has_value()) << "no detection of a frame up to 9";
  // Full: the oldest waiting frame gives way (counted).
  for (int i = 20; i < 26; ++i) w.submit(i, hand);
  ASSERT_TRUE(w.resultFor(25, std::chrono::milliseconds(20000)).has_value());
  EXPECT_EQ(w.skipped() + w.detected(), 9);
  EXPECT_GT(w.skipped(), 0);
}

// With no detector the guided tracker is the pure method, bit for bit.
TEST(GuidedTracking, WithoutDetectorIsThePureMethod) {
  const SyntheticSequence seq("seed-curl", {640, 480}, 1, DIGITEYES_DATA_DIR);
  TrackerConfig cfg;
  Tracker pure(seq.model(), seq.camera(), cfg);
  detect::GuidedTracker gt(seq.model(), seq.camera(), cfg, nullptr);
  const cv::Mat first = seq.render(0).image;
  pure.initialise(first, seq.frame(0).state);
  gt.start(first, seq.frame(0).state);
  for (int i = 0; i < 12; ++i) {
    const cv::Mat img = seq.render(i).image;
    const TrackOutput a = pure.track(img), b = gt.track(img);
    ASSERT_EQ(a.lost, b.lost);
    EXPECT_EQ(a.state.joints_rad, b.state.joints_rad) << "frame " << i;
    EXPECT_EQ(a.state.camera_t_palm_mm, b.state.camera_t_palm_mm) << "frame " << i;
  }
}

}  // namespace
}  // namespace digiteyes
