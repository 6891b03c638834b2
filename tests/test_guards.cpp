// Numerical guards of the core Tracker (docs/reliability.md): the hand leaving
// the image, the state put outside the image or behind the camera, zero
// visible template pixels, singular normal equations (an image without
// texture), joints driven against their limits, and states that are not
// finite. In every case the tracker's state and its JSON line stay finite, the
// joints stay inside their limits, and `lost` is set where the image cannot
// support the state.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/kinematics.hpp"
#include "core/record.hpp"
#include "core/synth/render.hpp"
#include "core/tracker.hpp"
#include "core/yaml_util.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;

namespace {

// A small image keeps the test quick under the sanitizers.
const int kW = 320, kH = 240;

struct Scene {
  HandModel model;
  Camera cam;
  std::unique_ptr<HandRenderer> renderer;
  HandState s0;

  explicit Scene(const std::string& model_file) {
    model = loadModel(test::data("models/" + model_file));
    cam = Camera::fromFov(60, kW, kH);
    RenderSettings rs;
    rs.supersample = 1;
    rs.noise_sigma = 1.0;
    rs.seed = 3;
    renderer = std::make_unique<HandRenderer>(model, cam, rs);
    s0 = HandState::rest(model);
  }
  cv::Mat render(const HandState& s, uint64_t seed = 1) const { return renderer->render(s, Lighting(), seed).image; }
  HandState moved(const HandState& s, const Eigen::Vector3d& dt_mm) const {
    HandState m = s;
    m.camera_t_palm_mm += dt_mm;
    return m;
  }
};

TrackerConfig config(Optimizer o = Optimizer::LevenbergMarquardt) {
  TrackerConfig cfg;
  cfg.optimizer = o;
  cfg.iterations = 4;
  cfg.pyramid_levels = 2;
  return cfg;
}

// Everything a frame's output carries is finite; joints inside their limits;
// the JSON line has no null (toJsonLine writes non-finite numbers as null) and
// reads back.
void expectSane(const Tracker& tr, const TrackOutput& out, int64_t frame, const std::string& what) {
  SCOPED_TRACE(what + ", frame " + std::to_string(frame));
  const HandModel& m = tr.model();
  EXPECT_TRUE(out.state.allFinite());
  EXPECT_TRUE(tr.state().allFinite());
  EXPECT_NEAR(out.state.camera_R_palm.norm(), 1.0, 1e-9);
  for (size_t j = 0; j < m.joints.size(); ++j) {
    EXPECT_GE(out.state.joints_rad[j], m.joints[j].min_rad - 1e-9) << m.joints[j].name;
    EXPECT_LE(out.state.joints_rad[j], m.joints[j].max_rad + 1e-9) << m.joints[j].name;
  }
  EXPECT_TRUE(std::isfinite(out.residual));
  EXPECT_TRUE(std::isfinite(out.confidence));
  FrameRecord r = tr.record(out, frame, 0.033 * frame);
  for (const auto& [n, v] : r.state) EXPECT_TRUE(std::isfinite(v)) << n;
  for (const auto& [n, v] : r.keypoints2d) EXPECT_TRUE(v.allFinite()) << n;
  for (const auto& [n, v] : r.keypoints3d) EXPECT_TRUE(v.allFinite()) << n;
  for (const auto& [n, v] : r.links) EXPECT_TRUE(v.visible >= 0 && v.visible <= 1) << n;
  for (const auto& [n, v] : r.extra) EXPECT_TRUE(std::isfinite(v)) << n;
  const std::string line = toJsonLine(r);
  EXPECT_EQ(line.find("null"), std::string::npos) << line.substr(0, 400);
  EXPECT_NO_THROW(parseJsonLine(line, "guard"));
}

}  // namespace

// The hand slides out of the right edge of the image and stays out.
TEST(Guards, HandLeavingTheImage) {
  Scene sc("full-hand.yaml");
  Tracker tr(sc.model, sc.cam, config());
  tr.initialise(sc.render(sc.s0), sc.s0);
  bool lost_at_end = false;
  int lost = 0;
  for (int i = 1; i <= 24; ++i) {
    // 25 mm per frame: by frame 14 the palm (at z ~ 400 mm) is past the edge.
    HandState truth = sc.moved(sc.s0, Eigen::Vector3d(std::min(i, 16) * 25.0, 0, 0));
    TrackOutput out = tr.track(sc.render(truth, i));
    expectSane(tr, out, i, "leaving");
    lost += out.lost;
    if (i == 24) lost_at_end = out.lost;
  }
  EXPECT_GT(lost, 0);
  EXPECT_TRUE(lost_at_end) << "the hand is outside the image: the tracker must say lost";
}

// The state itself put where nothing of the hand can be in the image: far to
// the side, at the camera centre, behind the camera, at an enormous distance
// (zero template pixels).
TEST(Guards, StateOutsideTheImageOrBehindTheCamera) {
  Scene sc("full-hand.yaml");
  const cv::Mat frame = sc.render(sc.s0);
  for (const Eigen::Vector3d& t :
       {Eigen::Vector3d(5000, 0, 400), Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(0, 0, 1e-3),
        Eigen::Vector3d(0, 0, -300), Eigen::Vector3d(30, -20, 1e6), Eigen::Vector3d(0, 0, 1e12)}) {
    for (Optimizer o : {Optimizer::GradientDescent, Optimizer::GaussNewton, Optimizer::LevenbergMarquardt}) {
      Tracker tr(sc.model, sc.cam, config(o));
      tr.initialise(frame, sc.s0);
      HandState bad = sc.s0;
      bad.camera_t_palm_mm = t;
      tr.setState(bad);
      std::ostringstream what;
      what << "palm at " << t.transpose() << " optimizer " << optimizerName(o);
      for (int i = 1; i <= 2; ++i) {
        TrackOutput out = tr.track(frame);
        expectSane(tr, out, i, what.str());
        EXPECT_TRUE(out.lost) << what.str();
      }
    }
  }
}

// Templates with no usable pixels: captured from a black frame (every texel
// zero), then tracked against a real frame.
TEST(Guards, ZeroTemplateSignal) {
  Scene sc("two-finger.yaml");
  Tracker tr(sc.model, sc.cam, config());
  tr.initialise(cv::Mat::zeros(kH, kW, CV_8UC3), sc.s0);
  for (int i = 1; i <= 3; ++i) {
    TrackOutput out = tr.track(sc.render(sc.s0, i));
    expectSane(tr, out, i, "black templates");
    EXPECT_TRUE(out.lost);
  }
}

// An image without texture: the LoG is zero everywhere, so is the image part
// of J, and J^T J is singular (zero for every DOF the boundary term misses).
TEST(Guards, SingularNormalEquationsOnAConstantImage) {
  for (const char* file : {"two-finger.yaml", "full-hand.yaml"}) {
    Scene sc(file);
    const cv::Mat flat(kH, kW, CV_8UC3, cv::Scalar(128, 128, 128));
    for (Optimizer o : {Optimizer::GradientDescent, Optimizer::GaussNewton, Optimizer::LevenbergMarquardt}) {
      const std::string what = std::string(file) + " " + optimizerName(o);
      {
        Tracker tr(sc.model, sc.cam, config(o));
        tr.initialise(sc.render(sc.s0), sc.s0);
        TrackOutput out = tr.track(flat);
        expectSane(tr, out, 1, what + ", textured templates, flat frame");
        EXPECT_TRUE(out.lost) << what;
        // Nothing in the image supports a move: the state is held.
        EXPECT_LT(stateDifference(sc.model, sc.s0, out.state).norm(), 1e-6) << what;
      }
      {
        // Templates and frame both flat: E = 0, H = 0.
        Tracker tr(sc.model, sc.cam, config(o));
        tr.initialise(flat, sc.s0);
        for (int i = 1; i <= 2; ++i) {
          TrackOutput out = tr.track(flat);
          expectSane(tr, out, i, what + ", flat templates, flat frame");
          EXPECT_TRUE(out.lost) << what;
        }
      }
    }
  }
}

// The image asks for flexion past the joint limits: the joints stop at them.
TEST(Guards, JointsDrivenAgainstTheirLimits) {
  Scene sc("two-finger.yaml");
  for (bool at_max : {true, false}) {
    HandState start = sc.s0;
    for (size_t j = 0; j < sc.model.joints.size(); ++j)
      start.joints_rad[j] = at_max ? sc.model.joints[j].max_rad : sc.model.joints[j].min_rad;
    Tracker tr(sc.model, sc.cam, config());
    tr.initialise(sc.render(start), start);
    for (int i = 1; i <= 6; ++i) {
      // The renderer does not clamp: these frames show the fingers beyond the limit.
      HandState beyond = start;
      for (size_t j = 0; j < sc.model.joints.size(); ++j) beyond.joints_rad[j] += (at_max ? 1 : -1) * 0.05 * i;
      TrackOutput out = tr.track(sc.render(beyond, i));
      expectSane(tr, out, i, at_max ? "pushed past max" : "pushed past min");
    }
  }
}

// A joint whose limits are equal (fixed) and a state handed in outside the
// limits: the tracker clamps instead of carrying it.
TEST(Guards, FixedJointAndStateOutsideLimits) {
  std::string text = readTextFile(test::data("models/two-finger.yaml"));
  const std::string from = "{name: index_pip, axis: [1, 0, 0], min_deg: 0, max_deg: 110}";
  ASSERT_NE(text.find(from), std::string::npos);
  text.replace(text.find(from), from.size(), "{name: index_pip, axis: [1, 0, 0], min_deg: 30, max_deg: 30, rest_deg: 30}");
  HandModel m = parseModel(text, "fixed-joint.yaml");
  Scene sc("two-finger.yaml");
  sc.model = m;
  sc.renderer = std::make_unique<HandRenderer>(m, sc.cam, sc.renderer->settings());
  sc.s0 = HandState::rest(m);
  Tracker tr(m, sc.cam, config());
  tr.initialise(sc.render(sc.s0), sc.s0);
  HandState wild = sc.s0;
  for (size_t j = 0; j < m.joints.size(); ++j) wild.joints_rad[j] = 10.0;  // rad, far past every limit
  tr.setState(wild);
  for (int i = 1; i <= 3; ++i) {
    TrackOutput out = tr.track(sc.render(sc.s0, i));
    expectSane(tr, out, i, "fixed joint, state outside limits");
    EXPECT_DOUBLE_EQ(out.state.joints_rad[m.jointIndex("index_pip")], m.joints[m.jointIndex("index_pip")].min_rad);
  }
}

// A non-finite state is a programming error upstream (an IK that diverged);
// setState refuses it rather than tracking NaN.
TEST(Guards, NonFiniteStateIsRefused) {
  Scene sc("two-finger.yaml");
  Tracker tr(sc.model, sc.cam, config());
  tr.initialise(sc.render(sc.s0), sc.s0);
  HandState bad = sc.s0;
  bad.camera_t_palm_mm.x() = std::nan("");
  EXPECT_THROW(tr.setState(bad), InputError);
  bad = sc.s0;
  bad.joints_rad[0] = INFINITY;
  EXPECT_THROW(tr.setState(bad), InputError);
  EXPECT_THROW(tr.initialise(sc.render(sc.s0), bad), InputError);
  // The tracker still has its last good state and tracks on.
  TrackOutput out = tr.track(sc.render(sc.s0, 2));
  expectSane(tr, out, 1, "after a refused state");
  EXPECT_FALSE(out.lost);
}
