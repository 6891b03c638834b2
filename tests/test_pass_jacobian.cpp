// The total Jacobian of the composited error (region + occlusion-boundary
// terms) against central differences of E(q), for both deformations, at poses
// where a template boundary crosses another template; and the same check
// failing when the boundary term is dropped. Windows are anti-aliased at pixel
// scale (pass.hpp), so E is continuous in q and differences are meaningful.
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "core/kinematics.hpp"
#include "core/tracker.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;

namespace {

// A smooth random texture: every link's template has structure.
cv::Mat texture(int w, int h, int seed) {
  cv::Mat noise(h, w, CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 3);
  cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
  cv::Mat out;
  noise.convertTo(out, CV_8U);
  return out;
}

struct Scene {
  HandModel model;
  Camera cam = Camera::fromFov(60, 640, 480);
  HandState capture_state, eval_state;
  std::vector<int> order;
};

// Index finger curled over the palm and in front of the middle finger.
Scene curledIndex() {
  Scene s;
  s.model = loadModel(test::data("models/two-finger.yaml"));
  s.capture_state = HandState::rest(s.model);
  s.capture_state.joints_rad[s.model.jointIndex("index_mcp")] = 1.0;
  s.capture_state.joints_rad[s.model.jointIndex("index_pip")] = 1.2;
  s.capture_state.joints_rad[s.model.jointIndex("index_dip")] = 0.6;
  // Joints strictly inside their limits, so that +-h differences are not clamped.
  s.capture_state.joints_rad[s.model.jointIndex("middle_mcp")] = 0.15;
  s.capture_state.joints_rad[s.model.jointIndex("middle_pip")] = 0.2;
  s.capture_state.joints_rad[s.model.jointIndex("middle_dip")] = 0.15;
  s.eval_state = s.capture_state;
  s.eval_state.joints_rad[s.model.jointIndex("index_mcp")] += 0.04;
  s.eval_state.joints_rad[s.model.jointIndex("index_pip")] -= 0.03;
  s.eval_state.joints_rad[s.model.jointIndex("middle_mcp")] += 0.05;
  s.eval_state.camera_t_palm_mm += Eigen::Vector3d(1.5, -1.0, 3.0);
  s.order = depthOrder(s.model, s.capture_state);
  return s;
}

struct Comparison {
  Eigen::VectorXd analytic, numeric;
  double worst_rel = 0;
};

Comparison compare(const Scene& s, Deformation mode, bool boundary_term,
                   PassKind pass = PassKind::Reference) {
  TrackerConfig cfg;
  cfg.pass = pass;
  cfg.deformation = mode;
  cfg.pass_config.boundary_term = boundary_term;
  Tracker tr(s.model, s.cam, cfg);
  cv::Mat img = texture(640, 480, 11);
  tr.initialise(img, s.capture_state);
  // A different image content under the eval pose: the template motion matters.
  tr.prepare(texture(640, 480, 12) / 2 + img / 2, s.capture_state);
  PassOutput po = tr.evaluate(s.eval_state, 0, true, &s.order);
  Comparison c;
  c.analytic = po.ne.b;  // dE/dq = sum r dr/dq
  const int n = s.model.numDofs();
  c.numeric.resize(n);
  for (int k = 0; k < n; ++k) {
    const double h = k < s.model.jointOffset() ? 0.02 : 2e-4;  // mm or rad
    Eigen::VectorXd d = Eigen::VectorXd::Zero(n);
    d[k] = h;
    double Ep = tr.evaluate(applyUpdate(s.model, s.eval_state, d), 0, false, &s.order).ne.E;
    double Em = tr.evaluate(applyUpdate(s.model, s.eval_state, -d), 0, false, &s.order).ne.E;
    c.numeric[k] = (Ep - Em) / (2 * h);
  }
  for (int k = 0; k < n; ++k) {
    double rel = std::abs(c.analytic[k] - c.numeric[k]) / (std::abs(c.numeric[k]) + 1e-3 * c.numeric.norm());
    c.worst_rel = std::max(c.worst_rel, rel);
  }
  return c;
}

}  // namespace

class PassJacobian : public ::testing::TestWithParam<Deformation> {};

TEST_P(PassJacobian, TotalJacobianMatchesCentralDifferencesOfE) {
  Scene s = curledIndex();
  Comparison c = compare(s, GetParam(), true);
  for (int k = 0; k < c.analytic.size(); ++k)
    std::printf("%-12s analytic %12.4f numeric %12.4f\n", s.model.updateNames()[k].c_str(), c.analytic[k], c.numeric[k]);
  EXPECT_LT(c.worst_rel, 0.03);
  // The one-pass kernel's gradient passes the same check.
  EXPECT_LT(compare(s, GetParam(), true, PassKind::OnePass).worst_rel, 0.03);
}

TEST_P(PassJacobian, DroppingTheBoundaryTermBreaksIt) {
  Scene s = curledIndex();
  Comparison c = compare(s, GetParam(), false);
  EXPECT_GT(c.worst_rel, 0.10) << "the boundary term should matter at this pose";
  EXPECT_GT(compare(s, GetParam(), false, PassKind::OnePass).worst_rel, 0.10);
}

INSTANTIATE_TEST_SUITE_P(Deformations, PassJacobian,
                         ::testing::Values(Deformation::Perspective, Deformation::Affine));
