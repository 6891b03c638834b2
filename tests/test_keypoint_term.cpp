// The keypoint-evidence term (core/keypoint_term, issue 17): its gradient
// against central differences of its energy (quadratic and Huber regions, every
// DOF of both models), its Gauss-Newton curvature against J^T J from
// differences, and the tracker pulled by evidence alone toward a keypoint
// target (and not by evidence it is told to ignore).
#include <gtest/gtest.h>

#include <random>

#include "core/kinematics.hpp"
#include "core/keypoint_term.hpp"
#include "core/model.hpp"
#include "core/synth/scenarios.hpp"
#include "core/tracker.hpp"
#include "tests/test_util.hpp"

namespace digiteyes {
namespace {

std::vector<KeypointObservation> observationsNear(const HandModel& m, const Camera& cam, const HandState& s,
                                                  double offset_px, std::mt19937& rng) {
  std::normal_distribution<double> g(0, offset_px);
  std::uniform_real_distribution<double> u(0.2, 1.0);
  const Pose pose = forwardKinematics(m, s);
  std::vector<KeypointObservation> obs;
  for (const auto& name : m.keypointNames()) {
    const auto [link, p] = m.keypoint(name);
    KeypointObservation o;
    o.link = link;
    o.p_link = p;
    o.px = cam.project(pose.camera_T_link[link] * p) + Eigen::Vector2d(g(rng), g(rng));
    o.weight = u(rng);
    // Some with a tolerance (the dead zone), some without.
    o.tolerance_px = obs.size() % 3 == 0 ? offset_px : 0.0;
    obs.push_back(o);
  }
  return obs;
}

class KeypointTermTest : public ::testing::TestWithParam<std::string> {};

TEST_P(KeypointTermTest, GradientMatchesCentralDifferences) {
  const HandModel m = loadModel(test::data("models/" + GetParam() + ".yaml"));
  const Camera cam = Camera::fromFov(60, 640, 480);
  std::mt19937 rng(7);
  for (int trial = 0; trial < 6; ++trial) {
    HandState s = test::randomState(m, rng);
    test::shrinkInside(m, s, 0.05);
    // Small offsets: every residual in the quadratic region; large: most in the Huber region.
    const double offset = trial % 2 ? 30.0 : 2.0;
    const double delta = 8.0;
    const auto obs = observationsNear(m, cam, s, offset, rng);
    const int n = m.numDofs();
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, n);
    Eigen::VectorXd b = Eigen::VectorXd::Zero(n);
    const double scale = 0.7;
    const double e = addKeypointTerm(m, cam, s, obs, delta, scale, H, b);
    EXPECT_NEAR(e, scale * keypointEnergy(m, cam, s, obs, delta), 1e-9 * std::max(1.0, e));
    for (int k = 0; k < n; ++k) {
      const double h = 1e-6;
      Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
      d[k] = h;
      const double fd = scale *
                        (keypointEnergy(m, cam, applyUpdate(m, s, d), obs, delta) -
                         keypointEnergy(m, cam, applyUpdate(m, s, -d), obs, delta)) /
                        (2 * h);
      EXPECT_NEAR(b[k], fd, 1e-4 * std::max(1.0, std::abs(fd))) << GetParam() << " trial " << trial << " dof " << k;
    }
    // The curvature is symmetric positive semi-definite.
    EXPECT_LT((H - H.transpose()).norm(), 1e-9 * std::max(1.0, H.norm()));
    EXPECT_GT(H.ldlt().vectorD().minCoeff(), -1e-6 * std::max(1.0, H.norm()));
  }
}

TEST_P(KeypointTermTest, CurvatureIsJtWJFromDifferences) {
  const HandModel m = loadModel(test::data("models/" + GetParam() + ".yaml"));
  const Camera cam = Camera::fromFov(60, 640, 480);
  std::mt19937 rng(11);
  HandState s = test::randomState(m, rng);
  test::shrinkInside(m, s, 0.05);
  auto obs = observationsNear(m, cam, s, 1.0, rng);  // quadratic region: W = diag(weights)
  for (auto& o : obs) o.tolerance_px = 0;
  const int n = m.numDofs();
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd b = Eigen::VectorXd::Zero(n);
  addKeypointTerm(m, cam, s, obs, 1e6, 1.0, H, b);
  Eigen::MatrixXd Href = Eigen::MatrixXd::Zero(n, n);
  for (const auto& o : obs) {
    Eigen::MatrixXd J(2, n);
    for (int k = 0; k < n; ++k) {
      const double h = 1e-6;
      Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
      d[k] = h;
      const auto px = [&](const HandState& x) {
        return cam.project(forwardKinematics(m, x).camera_T_link[o.link] * o.p_link);
      };
      J.col(k) = (px(applyUpdate(m, s, d)) - px(applyUpdate(m, s, -d))) / (2 * h);
    }
    Href += o.weight * J.transpose() * J;
  }
  EXPECT_LT((H - Href).norm(), 1e-4 * std::max(1.0, Href.norm()));
}

INSTANTIATE_TEST_SUITE_P(Models, KeypointTermTest, ::testing::Values("full-hand", "two-finger"));

// The whole tracker: on a synthetic frame, started with the index finger
// bent 0.5 rad away, evidence at the true keypoints brings it back further
// than the image alone does, and evidence weighed 0 changes nothing.
TEST(KeypointEvidence, PullsTheTrackerTowardTheKeypoints) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  const auto truth = seq.render(0);
  const HandState good = seq.frame(0).state;
  HandState bad = good;
  const int mcp = m.jointIndex("index_mcp");
  const int pip = m.jointIndex("index_pip");
  ASSERT_GE(mcp, 0);
  bad.joints_rad[mcp] += 0.5;
  bad.joints_rad[pip] += 0.5;
  KeypointEvidence ev;
  const auto& conv = keypointConvention();
  for (size_t i = 0; i < conv.size(); ++i)
    if (const Eigen::Vector2d* p = truth.truth.keypoint2d(conv[i])) {
      ev.px[i] = *p;
      ev.weight[i] = 1;
    }
  auto run = [&](double weight, bool with_evidence) {
    TrackerConfig cfg;
    cfg.keypoint_weight = weight;
    cfg.finger_search = false;
    Tracker t(m, seq.camera(), cfg);
    t.initialise(truth.image, good);  // templates from the true pose
    t.setState(bad);
    if (with_evidence) t.setEvidence(ev);
    const TrackOutput out = t.track(truth.image);
    return std::abs(out.state.joints_rad[mcp] - good.joints_rad[mcp]) +
           std::abs(out.state.joints_rad[pip] - good.joints_rad[pip]);
  };
  const double image_only = run(0.3, false);
  const double guided = run(0.3, true);
  const double weighed_zero = run(0.0, true);
  EXPECT_LT(guided, 0.5 * image_only) << "image only " << image_only << ", with evidence " << guided;
  EXPECT_DOUBLE_EQ(weighed_zero, image_only);
}

// A proposed state (Tracker::setProposal): the true pose proposed to a
// tracker whose index finger starts bent far off is taken (the templates
// agree); a proposal that curls the middle finger (straight in the image) is
// not taken for that finger.
TEST(Proposal, TakenOnlyWhereTheTemplatesAgree) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  const auto frame = seq.render(0);
  const HandState good = seq.frame(0).state;
  const int mcp = m.jointIndex("index_mcp"), pip = m.jointIndex("index_pip");
  const int mid_mcp = m.jointIndex("middle_mcp"), mid_pip = m.jointIndex("middle_pip");
  HandState bad = good;
  bad.joints_rad[mcp] += 0.9;
  bad.joints_rad[pip] += 0.9;
  clampToLimits(m, bad);
  struct Result {
    double index_err, middle_err;
    bool taken;
  };
  auto run = [&](const HandState* proposal) {
    TrackerConfig cfg;
    cfg.finger_search = false;
    Tracker t(m, seq.camera(), cfg);
    t.initialise(frame.image, good);
    t.setState(bad);
    if (proposal) t.setProposal(*proposal);
    const TrackOutput out = t.track(frame.image);
    const bool taken = std::find(out.events.begin(), out.events.end(),
                                 "a proposed state (detector) moved to a lower error") != out.events.end();
    return Result{std::abs(out.state.joints_rad[mcp] - good.joints_rad[mcp]),
                  std::abs(out.state.joints_rad[mid_mcp] - good.joints_rad[mid_mcp]) +
                      std::abs(out.state.joints_rad[mid_pip] - good.joints_rad[mid_pip]),
                  taken};
  };
  const Result alone = run(nullptr);
  EXPECT_FALSE(alone.taken);
  EXPECT_GT(alone.index_err, 0.3) << "the image alone should not bring the finger back from 0.9 rad";
  const Result right = run(&good);
  EXPECT_TRUE(right.taken);
  EXPECT_LT(right.index_err, 0.05);
  HandState wrong = good;
  wrong.joints_rad[mid_mcp] = m.joints[mid_mcp].max_rad;
  wrong.joints_rad[mid_pip] = m.joints[mid_pip].max_rad;
  const Result w = run(&wrong);
  EXPECT_LT(w.middle_err, 0.1) << "the curled middle finger must not be taken";
  EXPECT_LT(w.index_err, 0.05) << "its index finger (the truth's) is";
}

}  // namespace
}  // namespace digiteyes

namespace digiteyes {
namespace {

// Finger re-search only on evidence (TrackerConfig::search_gate_px, issue 17
// item 6): the index finger starts 0.9 rad off and the re-search brings it
// back by the image alone; when the detector's keypoints say the finger is
// where the wrong state has it, the gate refuses that move (and says so),
// and the evidence weighed 0 pulls nothing itself.
TEST(SearchGate, ReSearchRefusedWhereTheDetectorDisagrees) {
  const SyntheticSequence seq("full-hand", {640, 480}, 1, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  const auto frame = seq.render(0);
  const HandState good = seq.frame(0).state;
  const int mcp = m.jointIndex("index_mcp"), pip = m.jointIndex("index_pip");
  HandState bad = good;
  bad.joints_rad[mcp] += 0.9;
  bad.joints_rad[pip] += 0.9;
  clampToLimits(m, bad);
  // The detector agreeing with the wrong state.
  KeypointEvidence wrong;
  {
    const auto kp = keypoints3d(m, forwardKinematics(m, bad));
    const auto names = m.keypointNames();
    const auto& conv = keypointConvention();
    for (size_t i = 0; i < conv.size(); ++i)
      for (size_t k = 0; k < names.size(); ++k)
        if (names[k] == conv[i]) {
          wrong.px[i] = seq.camera().project(kp[k]);
          wrong.weight[i] = 1;
        }
  }
  struct Result {
    double index_err;
    bool refused;
  };
  auto run = [&](double gate_px, bool evidence) {
    TrackerConfig cfg;
    cfg.keypoint_weight = 0;  // no pull: only the gate
    cfg.search_gate_px = gate_px;
    Tracker t(m, seq.camera(), cfg);
    t.initialise(frame.image, good);
    t.setState(bad);
    bool refused = false;
    TrackOutput out;
    for (int f = 0; f < 6; ++f) {  // every finger chain is re-searched once in 5 frames
      if (evidence) t.setEvidence(wrong);
      out = t.track(frame.image);
      for (const auto& e : out.events) refused = refused || e.find("refused") != std::string::npos;
    }
    return Result{std::abs(out.state.joints_rad[mcp] - good.joints_rad[mcp]), refused};
  };
  const Result image = run(-1, true);
  EXPECT_LT(image.index_err, 0.1) << "the re-search alone brings the index finger back";
  EXPECT_FALSE(image.refused);
  const Result gated = run(5, true);
  EXPECT_TRUE(gated.refused);
  EXPECT_GT(gated.index_err, 0.5) << "the detector's keypoints held the finger where they see it";
  const Result no_evidence = run(5, false);
  EXPECT_LT(no_evidence.index_err, 0.1) << "without evidence the gate does nothing";
}

}  // namespace
}  // namespace digiteyes
