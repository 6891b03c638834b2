// core/align_refine: a rough alignment snapped onto the hand from the image
// alone. On rendered frames (core/synth, in process) from the truth moved
// about 20 px and turned about 15 degrees in the image, in several
// directions: the refined keypoints are back near the truth (and the rough
// ones are not, so the test fails without the refinement); from the truth it
// stays; a model over empty background is refused with the reason; bad
// input is an InputError naming what is wrong.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

#include <fstream>
#include <iomanip>

#include <nlohmann/json.hpp>
#include <opencv2/videoio.hpp>

#include "core/align_refine.hpp"
#include "core/detect/detection_fit.hpp"
#include "core/detect/hand_detector.hpp"
#include "core/error.hpp"
#include "core/kinematics.hpp"
#include "core/synth/scenarios.hpp"
#include "tests/test_util.hpp"

namespace digiteyes {
namespace {

constexpr double kPi = 3.14159265358979323846;

// The truth's palm centre (its template outline's mean) moved by (dx, dy)
// px in the image and the hand turned by `deg` about the viewing ray through it.
HandState perturb(const HandModel& m, const Camera& cam, const HandState& s, double dx, double dy,
                  double deg) {
  Eigen::Vector2d c(0, 0);
  for (const auto& p : m.links[0].boundary) c += p;
  c /= double(m.links[0].boundary.size());
  const Eigen::Vector3d c_link(c.x(), c.y(), 0);
  const Eigen::Matrix3d R0 = s.camera_R_palm.toRotationMatrix();
  const Eigen::Vector3d P0 = R0 * c_link + s.camera_t_palm_mm;
  const Eigen::Vector3d P1 = cam.unproject(cam.project(P0) + Eigen::Vector2d(dx, dy)) * P0.z();
  const Eigen::Matrix3d R1 =
      Eigen::AngleAxisd(deg * kPi / 180, P1.normalized()).toRotationMatrix() * R0;
  HandState out = s;
  out.camera_R_palm = Eigen::Quaterniond(R1);
  out.camera_t_palm_mm = P1 - R1 * c_link;
  return out;
}

std::vector<Eigen::Vector2d> pixels(const HandModel& m, const Camera& cam, const HandState& s) {
  std::vector<Eigen::Vector2d> out;
  for (const auto& p : keypoints3d(m, forwardKinematics(m, s))) out.push_back(cam.project(p));
  return out;
}

// Largest and median keypoint distance, px.
std::pair<double, double> keypointError(const HandModel& m, const Camera& cam, const HandState& a,
                                        const HandState& b) {
  const auto pa = pixels(m, cam, a), pb = pixels(m, cam, b);
  std::vector<double> d;
  for (size_t k = 0; k < pa.size(); ++k) d.push_back((pa[k] - pb[k]).norm());
  std::sort(d.begin(), d.end());
  return {d.back(), d[d.size() / 2]};
}

struct Perturbation {
  double dx, dy, deg;
};
// About 20 px and 15 degrees, in six directions.
const std::vector<Perturbation> kPerturbations = {{20, 0, 15},  {0, 20, -15},  {-20, 0, -15},
                                                  {0, -20, 15}, {14, -14, 15}, {-14, 14, -15}};

struct Sequence {
  SyntheticSequence seq;
  RenderedFrame frame;
  HandState truth;
  explicit Sequence(const std::string& name)
      : seq(name, {640, 480}, 1, DIGITEYES_DATA_DIR),
        frame(seq.render(0)),
        truth(seq.frame(0).state) {}
};

const Sequence& seedCurl() {
  static const Sequence s("seed-curl");
  return s;
}

// The bars, from the measurement on seed-curl frame 0 (docs/live-view.md):
// after the refinement from ~20 px / 15 deg off, the median keypoint error
// was 1.7-3.3 px and the largest 6-21 px (the wrist: the palm's template
// outline and the rendered palm do not share their lower edge, so the
// silhouette leaves the wrist loose by some 15 px), against a median of
// 30-50 px and a largest of 44-65 px before.
constexpr double kSeedCurlMedianBarPx = 5.0;
constexpr double kSeedCurlMaxBarPx = 25.0;

TEST(AlignRefine, SeedCurlFromTwentyPixelsAndFifteenDegrees) {
  const Sequence& s = seedCurl();
  const HandModel& m = s.seq.model();
  const Camera cam = s.seq.camera();
  for (const auto& p : kPerturbations) {
    const HandState rough = perturb(m, cam, s.truth, p.dx, p.dy, p.deg);
    const auto [before_max, before_med] = keypointError(m, cam, rough, s.truth);
    const RefineResult r = refineAlignment(m, cam, s.frame.image, rough);
    const auto [after_max, after_med] = keypointError(m, cam, r.state, s.truth);
    std::printf(
        "seed-curl (%+.0f, %+.0f) px %+.0f deg: keypoints max %.2f median %.2f px -> max %.2f "
        "median "
        "%.2f; %s; %d evaluations, %.0f ms\n",
        p.dx, p.dy, p.deg, before_max, before_med, after_max, after_med, r.report.summary().c_str(),
        r.report.evaluations, r.report.ms);
    // Without the refinement the rough pose is far outside both bars.
    EXPECT_GT(before_med, 4 * kSeedCurlMedianBarPx);
    EXPECT_GT(before_max, 1.5 * kSeedCurlMaxBarPx);
    EXPECT_TRUE(r.report.accepted) << r.report.reason;
    EXPECT_LE(after_med, kSeedCurlMedianBarPx)
        << "from (" << p.dx << ", " << p.dy << ") px, " << p.deg << " deg";
    EXPECT_LE(after_max, kSeedCurlMaxBarPx)
        << "from (" << p.dx << ", " << p.dy << ") px, " << p.deg << " deg";
    EXPECT_NEAR(std::abs(r.report.rotated_deg), 15.0, 3.0);
  }
}

TEST(AlignRefine, SeedCurlFromTheTruthStays) {
  const Sequence& s = seedCurl();
  const HandModel& m = s.seq.model();
  const Camera cam = s.seq.camera();
  const RefineResult r = refineAlignment(m, cam, s.frame.image, s.truth);
  const auto [state_max, state_med] = keypointError(m, cam, r.state, s.truth);
  const auto [cand_max, cand_med] = keypointError(m, cam, r.candidate, s.truth);
  std::printf("seed-curl from the truth: candidate max %.2f median %.2f px; %s\n", cand_max,
              cand_med, r.report.summary().c_str());
  // The gain is no clear one, so the pose is kept as given; the search's own
  // best stays within a few px (the outline's mismatch with the rendered
  // hand: measured median 2.45 px, largest 4.24 px).
  EXPECT_LE(state_max, 1.0);
  EXPECT_FALSE(r.report.accepted);
  EXPECT_TRUE(r.report.already_aligned) << r.report.reason;
  EXPECT_LE(cand_med, 3.0);
  EXPECT_LE(cand_max, 6.0);
}

TEST(AlignRefine, ModelOverEmptyBackgroundIsRefused) {
  const Sequence& s = seedCurl();
  const HandModel& m = s.seq.model();
  const Camera cam = s.seq.camera();
  // Far from the hand (no pixel of it within the search's reach): the table only.
  for (double dx : {-230.0, 230.0}) {
    const HandState off = perturb(m, cam, s.truth, dx, 0, 0);
    const RefineResult r = refineAlignment(m, cam, s.frame.image, off);
    std::printf("seed-curl, model %+.0f px beside the hand: %s (contrast %.2f, gain %.3f)\n", dx,
                r.report.summary().c_str(), r.report.contrast,
                r.report.score_after - r.report.score_before);
    EXPECT_FALSE(r.report.accepted);
    EXPECT_FALSE(r.report.already_aligned);
    EXPECT_NE(r.report.reason.find("no hand under the model"), std::string::npos)
        << r.report.reason;
    EXPECT_LE(keypointError(m, cam, r.state, off).first, 1e-9);  // the pose is kept
  }
}

TEST(AlignRefine, BadInputIsAnErrorNamingWhatIsWrong) {
  const Sequence& s = seedCurl();
  const HandModel& m = s.seq.model();
  const Camera cam = s.seq.camera();
  auto message = [&](const cv::Mat& img, const HandState& st) {
    try {
      refineAlignment(m, cam, img, st);
    } catch (const InputError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_NE(message(cv::Mat(), s.truth).find("empty"), std::string::npos);
  cv::Mat small;
  cv::resize(s.frame.image, small, {320, 240});
  EXPECT_NE(message(small, s.truth).find("320x240 but the camera is 640x480"), std::string::npos);
  cv::Mat floats(480, 640, CV_32FC3, cv::Scalar(0, 0, 0));
  EXPECT_NE(message(floats, s.truth).find("8-bit BGR or grey"), std::string::npos);
  HandState nan = s.truth;
  nan.camera_t_palm_mm.x() = std::nan("");
  EXPECT_NE(message(s.frame.image, nan).find("not finite"), std::string::npos);
  HandState short_state = s.truth;
  short_state.joints_rad.resize(2);
  EXPECT_NE(message(s.frame.image, short_state).find("joints"), std::string::npos);
  // The model outside the image, or behind the camera: refused, saying so.
  const RefineResult outside =
      refineAlignment(m, cam, s.frame.image, perturb(m, cam, s.truth, 3000, 0, 0));
  EXPECT_FALSE(outside.report.accepted);
  EXPECT_NE(outside.report.reason.find("outside the image"), std::string::npos)
      << outside.report.reason;
  HandState behind = s.truth;
  behind.camera_t_palm_mm.z() = -400;
  const RefineResult back = refineAlignment(m, cam, s.frame.image, behind);
  EXPECT_FALSE(back.report.accepted);
  EXPECT_NE(back.report.reason.find("behind the camera"), std::string::npos) << back.report.reason;
  // A black frame: no crash, no NaN, refused.
  const RefineResult r =
      refineAlignment(m, cam, cv::Mat(480, 640, CV_8UC3, cv::Scalar(0, 0, 0)), s.truth);
  EXPECT_FALSE(r.report.accepted);
  EXPECT_TRUE(r.state.allFinite());
  EXPECT_TRUE(std::isfinite(r.report.score_before) && std::isfinite(r.report.score_after));
}

// The full hand on stop-gesture and full-hand frame 0 (full-hand with its
// forearm in view), the same six perturbations.
TEST(AlignRefine, FullHandScenarios) {
  for (const char* name : {"stop-gesture", "full-hand"}) {
    const Sequence s(name);
    const HandModel& m = s.seq.model();
    const Camera cam = s.seq.camera();
    double worst = 0, worst_before = 1e9;
    for (const auto& p : kPerturbations) {
      const HandState rough = perturb(m, cam, s.truth, p.dx, p.dy, p.deg);
      const auto before = keypointError(m, cam, rough, s.truth);
      const RefineResult r = refineAlignment(m, cam, s.frame.image, rough);
      const auto after = keypointError(m, cam, r.state, s.truth);
      std::printf(
          "%s (%+.0f, %+.0f) px %+.0f deg: max %.2f median %.2f px -> max %.2f median %.2f; %s; "
          "%.0f ms\n",
          name, p.dx, p.dy, p.deg, before.first, before.second, after.first, after.second,
          r.report.summary().c_str(), r.report.ms);
      worst = std::max(worst, after.second);
      worst_before = std::min(worst_before, before.second);
      EXPECT_TRUE(r.report.accepted) << name << ": " << r.report.reason;
    }
    // Measured: median 1.3-3.8 px after, 29-44 px before.
    EXPECT_LE(worst, 5.0) << name;
    EXPECT_GT(worst_before, 20.0) << name;
  }
}

// The real video (../shared/data/asl-hand, skipped when absent): frame 0's
// fist with its forearm, the hand detector's fit moved ~20 px and turned 15
// degrees, refined; against MediaPipe's keypoints of the frame (the
// reference, not a truth: the detector's own fit is about 11 px from it). A
// camera as the data's README says (focal length about the image height).
TEST(AlignRefine, AslHandFrameZeroFromAPerturbedDetectorStart) {
  const std::string dir = std::string(DIGITEYES_SHARED_DIR) + "/data/asl-hand/";
  std::ifstream f(dir + "asl_hand.full.json");
  if (!f) GTEST_SKIP() << dir << " not here";
  const nlohmann::json ref = nlohmann::json::parse(f)[0];
  cv::VideoCapture cap(dir + "asl_hand.25fps.mp4");
  cv::Mat img;
  ASSERT_TRUE(cap.isOpened() && cap.read(img) && !img.empty());
  Camera cam;
  cam.width = img.cols;
  cam.height = img.rows;
  cam.fx = cam.fy = img.rows;
  cam.cx = (img.cols - 1) / 2.0;
  cam.cy = (img.rows - 1) / 2.0;
  detect::HandDetector det(detect::defaultDetectorConfig(DIGITEYES_DATA_DIR));
  const detect::HandDetection d = det.detect(img);
  ASSERT_EQ(detect::unusableReason(d, img.cols, img.rows), "");
  const HandModel m = detect::modelForDetection(
      loadModel(std::string(DIGITEYES_DATA_DIR) + "/models/full-hand.yaml"), d, false);
  // The rough pose's source is the lowest-residual fit (select_within 0), as
  // when the bars were measured: the start fit's own choice (the least bent
  // solution within 10%, StartFit.AFlatHandIsNotReadAsBentFingers) reads this
  // fist 0.9 px farther from MediaPipe (11.6 px) and is not what is refined here.
  IkOptions lowest_rms;
  lowest_rms.select_within = 0;
  const IkResult fit = detect::fitDetection(m, cam, d, nullptr, lowest_rms);
  ASSERT_TRUE(fit.ok);
  const auto names = m.keypointNames();
  const auto& conv = keypointConvention();
  auto median = [&](const HandState& st) {
    const auto px = pixels(m, cam, st);
    std::vector<double> e;
    for (size_t k = 0; k < names.size(); ++k) {
      const size_t c = size_t(std::find(conv.begin(), conv.end(), names[k]) - conv.begin());
      e.push_back(
          (px[k] - Eigen::Vector2d(ref[c][0].get<double>(), ref[c][1].get<double>())).norm());
    }
    std::sort(e.begin(), e.end());
    return e[e.size() / 2];
  };
  const double fit_med = median(fit.state);
  for (const auto& p : kPerturbations) {
    const HandState rough = perturb(m, cam, fit.state, p.dx, p.dy, p.deg);
    const RefineResult r = refineAlignment(m, cam, img, rough);
    std::printf(
        "asl-hand frame 0 (%+.0f, %+.0f) px %+.0f deg: median vs MediaPipe %.1f px -> %.1f px (the "
        "detector's fit: "
        "%.1f); %s; contrast %.2f; %.0f ms\n",
        p.dx, p.dy, p.deg, median(rough), median(r.state), fit_med, r.report.summary().c_str(),
        r.report.contrast, r.report.ms);
    // Measured: 10.8-12.6 px after, 25.8-43.2 before, the fit 10.7.
    EXPECT_TRUE(r.report.accepted) << r.report.reason;
    EXPECT_LE(median(r.state), fit_med + 4.0);
    EXPECT_GT(median(rough), fit_med + 12.0);
  }
}

// `track --refine-init` headless on seed-curl's first frames (rendered by
// `synth`): the start 20 px and 15 deg off is refined and said so on
// stderr; it refuses to go with `--init detect`, naming the option.
TEST(AlignRefine, TrackRefineInit) {
  const std::string dir = ::testing::TempDir() + "/align_refine_track";
  std::string out;
  ASSERT_EQ(
      test::run(test::bin() + " synth --scenario seed-curl --frames 2 --force --out " + dir, &out),
      0)
      << out;
  const Sequence& s = seedCurl();
  const HandModel& m = s.seq.model();
  const HandState rough = perturb(m, s.seq.camera(), s.truth, 20, 0, 15);
  {
    std::ofstream f(dir + "-start.json");
    f << "{\"state\": {";
    bool first = true;
    for (const auto& [k, v] : stateToNamed(m, rough)) {
      f << (first ? "" : ", ") << "\"" << k << "\": " << std::setprecision(17) << v;
      first = false;
    }
    f << "}}\n";
  }
  const std::string track =
      test::bin() + " track --source " + dir + " --model " + test::data("models/two-finger.yaml");
  EXPECT_EQ(
      test::run(track + " --init " + dir + "-start.json --refine-init --out " + dir + "-r.jsonl",
                &out),
      0)
      << out;
  EXPECT_NE(out.find("--refine-init: refined: moved"), std::string::npos) << out;
  EXPECT_EQ(test::run(track + " --init detect --refine-init", &out), 2) << out;
  EXPECT_NE(out.find("--refine-init refines a given start pose"), std::string::npos) << out;
}

}  // namespace
}  // namespace digiteyes
