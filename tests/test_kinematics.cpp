// Forward kinematics at hand-checked poses; the analytic point, projection and
// affine-map Jacobians against central differences for every DOF of both models.
#include <gtest/gtest.h>

#include "core/kinematics.hpp"
#include "core/warp.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;

namespace {

HandState identityPalm(const HandModel& m) {
  HandState s = HandState::rest(m);
  s.camera_R_palm = Eigen::Quaterniond::Identity();
  s.camera_t_palm_mm = Eigen::Vector3d(0, 0, 500);
  s.joints_rad.setZero();
  return s;
}

Eigen::Vector3d kp(const HandModel& m, const HandState& s, const std::string& name) {
  Pose p = forwardKinematics(m, s);
  auto [l, pl] = m.keypoint(name);
  EXPECT_GE(l, 0) << name;
  return p.camera_T_link[l] * pl;
}

}  // namespace

TEST(Kinematics, FlatHandPutsFingertipsAlongPalmY) {
  HandModel m = loadModel(test::data("models/full-hand.yaml"));
  HandState s = identityPalm(m);
  // Middle finger: anchor (5, 95, 0), straight along +y: 47 + 29 + 20 = 96 mm.
  EXPECT_TRUE(kp(m, s, "middle_finger_tip").isApprox(Eigen::Vector3d(5, 95 + 96, 500), 1e-9));
  EXPECT_TRUE(kp(m, s, "middle_finger_pip").isApprox(Eigen::Vector3d(5, 95 + 47, 500), 1e-9));
  // Index is splayed by -6 degrees about z: its tip lies at anchor + 87 (sin 6, cos 6, 0).
  double L = 43 + 25 + 19, a = 6 * M_PI / 180;
  EXPECT_TRUE(kp(m, s, "index_finger_tip")
                  .isApprox(Eigen::Vector3d(25 + L * std::sin(a), 90 + L * std::cos(a), 500), 1e-9));
  EXPECT_TRUE(kp(m, s, "wrist").isApprox(Eigen::Vector3d(0, 0, 500), 1e-12));
}

TEST(Kinematics, FistCurlsTipsTowardPalmSide) {
  HandModel m = loadModel(test::data("models/full-hand.yaml"));
  HandState s = identityPalm(m);
  // Middle finger at 90, 90, 0 degrees: proximal along +z (palm side), middle
  // back along -y, distal along -y.
  s.joints_rad[m.jointIndex("middle_mcp")] = M_PI / 2;
  s.joints_rad[m.jointIndex("middle_pip")] = M_PI / 2;
  Eigen::Vector3d pip = kp(m, s, "middle_finger_pip"), tip = kp(m, s, "middle_finger_tip");
  EXPECT_NEAR((pip - Eigen::Vector3d(5, 95, 547)).norm(), 0, 1e-9);
  EXPECT_NEAR((tip - Eigen::Vector3d(5, 95 - 49, 547)).norm(), 0, 1e-9);
}

TEST(Kinematics, ThumbAcrossPalmMovesTipTowardPinkySide) {
  HandModel m = loadModel(test::data("models/full-hand.yaml"));
  HandState s = identityPalm(m);
  Eigen::Vector3d rest_tip = kp(m, s, "thumb_tip");
  // Rest thumb points out to the thumb side (+x).
  EXPECT_GT(rest_tip.x(), 40);
  s.joints_rad[m.jointIndex("thumb_cmc_flex")] = 50 * M_PI / 180;
  s.joints_rad[m.jointIndex("thumb_mcp")] = 60 * M_PI / 180;
  s.joints_rad[m.jointIndex("thumb_ip")] = 40 * M_PI / 180;
  Eigen::Vector3d tip = kp(m, s, "thumb_tip");
  // Flexed thumb: tip in front of the palm (z > palm plane) and toward the pinky (-x).
  EXPECT_LT(tip.x(), rest_tip.x() - 30);
  EXPECT_GT(tip.z(), 500 + 20);
  // Bone lengths are preserved by any pose: |cmc -> mcp| = 45.
  EXPECT_NEAR((kp(m, s, "thumb_mcp") - kp(m, s, "thumb_cmc")).norm(), 45, 1e-9);
}

class JacobianTest : public ::testing::TestWithParam<std::string> {};

TEST_P(JacobianTest, PointJacobianMatchesCentralDifferences) {
  HandModel m = loadModel(test::data("models/" + GetParam()));
  std::mt19937 rng(1);
  const double h = 1e-6;
  for (int trial = 0; trial < 20; ++trial) {
    HandState s = test::randomState(m, rng);
    test::shrinkInside(m, s, 1e-3);
    Pose pose = forwardKinematics(m, s);
    for (size_t l = 0; l < m.links.size(); ++l) {
      Eigen::Vector3d pl(3, m.links[l].length_mm * 0.7, 2);
      Matrix3X J = pointJacobian(m, s, pose, static_cast<int>(l), pl);
      for (int k = 0; k < m.numDofs(); ++k) {
        Eigen::VectorXd d = Eigen::VectorXd::Zero(m.numDofs());
        d[k] = h;
        Eigen::Vector3d pp = forwardKinematics(m, applyUpdate(m, s, d)).camera_T_link[l] * pl;
        Eigen::Vector3d pm = forwardKinematics(m, applyUpdate(m, s, -d)).camera_T_link[l] * pl;
        Eigen::Vector3d num = (pp - pm) / (2 * h);
        EXPECT_LT((num - J.col(k)).norm(), 1e-5 * (1 + num.norm()))
            << "link " << m.links[l].name << " dof " << m.updateNames()[k];
      }
    }
  }
}

TEST_P(JacobianTest, AffineMapJacobianMatchesCentralDifferences) {
  HandModel m = loadModel(test::data("models/" + GetParam()));
  Camera cam = Camera::fromFov(60, 640, 480);
  cam.k1 = -0.2;
  cam.p2 = 0.001;
  std::mt19937 rng(2);
  const double h = 1e-6;
  for (int trial = 0; trial < 10; ++trial) {
    HandState s = test::randomState(m, rng);
    test::shrinkInside(m, s, 1e-3);
    Pose pose = forwardKinematics(m, s);
    for (size_t l = 0; l < m.links.size(); ++l) {
      AffineSupport sup{Eigen::Vector2d(0, m.links[l].length_mm / 2), 8, m.links[l].length_mm / 2};
      Eigen::Matrix<double, 6, Eigen::Dynamic> dA;
      AffineMap A = linkAffine(m, s, pose, cam, static_cast<int>(l), sup, &dA);
      // The map reproduces the exact projection at its support points.
      auto sp = affineSupportPoints(sup);
      for (auto& q : sp)
        EXPECT_LT((A.apply(q) - cam.project(pose.camera_T_link[l] * Eigen::Vector3d(q.x(), q.y(), 0))).norm(), 1e-9);
      for (int k = 0; k < m.numDofs(); ++k) {
        Eigen::VectorXd d = Eigen::VectorXd::Zero(m.numDofs());
        d[k] = h;
        HandState sp_ = applyUpdate(m, s, d), sm = applyUpdate(m, s, -d);
        auto Ap = linkAffine(m, sp_, forwardKinematics(m, sp_), cam, static_cast<int>(l), sup);
        auto Am = linkAffine(m, sm, forwardKinematics(m, sm), cam, static_cast<int>(l), sup);
        Eigen::Matrix<double, 2, 3> num = (Ap.A - Am.A) / (2 * h);
        Eigen::Map<const Eigen::Matrix<double, 6, 1>> numv(num.data());
        EXPECT_LT((numv - dA.col(k)).norm(), 1e-4 * (1 + numv.norm()))
            << "link " << m.links[l].name << " dof " << m.updateNames()[k];
      }
    }
  }
}

// The warps' df/dq (template points and boundary vertices) against central
// differences of the warp, for fixed and for axial template planes (the axial
// plane turns with the viewing direction, so its turn enters df/dq), in both
// deformation modes, with template-plane offsets on either side.
TEST_P(JacobianTest, WarpJacobianMatchesCentralDifferencesForPlaneAndAxialTemplates) {
  for (int variant = 0; variant < 3; ++variant) {
    const TemplatePlane kind = variant == 0 ? TemplatePlane::Plane : TemplatePlane::Axial;
    HandModel m = loadModel(test::data("models/" + GetParam()));
    for (size_t l = 1; l < m.links.size(); ++l) {
      m.links[l].template_plane = kind;
      m.links[l].template_tilt = variant == 2 ? 0.3 + 0.1 * (l % 6) : 0.0;  // 0.3 .. 0.8
    }
    const Camera cam = Camera::fromFov(60, 640, 480);
    std::vector<double> offsets;
    for (size_t l = 0; l < m.links.size(); ++l) offsets.push_back(l % 2 ? 7.0 : -5.0);
    std::mt19937 rng(3);
    const double h = 1e-6;
    for (Deformation mode : {Deformation::Perspective, Deformation::Affine}) {
      for (int trial = 0; trial < 4; ++trial) {
        HandState s = test::randomState(m, rng);
        test::shrinkInside(m, s, 1e-3);
        auto w = computeWarps(m, cam, s, mode, 1.0, &offsets);
        for (size_t l = 0; l < m.links.size(); ++l) {
          if (!w[l].valid) continue;
          const Eigen::Vector2d pts[2] = {Eigen::Vector2d(3, m.links[l].length_mm * 0.7),
                                          Eigen::Vector2d(-6, m.links[l].length_mm * 0.2)};
          for (const auto& q : pts) {
            Matrix2X J;
            w[l].dfdq(q, J);
            for (int k = 0; k < m.numDofs(); ++k) {
              Eigen::VectorXd d = Eigen::VectorXd::Zero(m.numDofs());
              d[k] = h;
              auto wp = computeWarps(m, cam, applyUpdate(m, s, d), mode, 1.0, &offsets);
              auto wm = computeWarps(m, cam, applyUpdate(m, s, -d), mode, 1.0, &offsets);
              ASSERT_TRUE(wp[l].valid && wm[l].valid);
              Eigen::Vector2d num = (wp[l].toImage(q) - wm[l].toImage(q)) / (2 * h);
              EXPECT_LT((num - J.col(k)).norm(), 1e-4 * (1 + num.norm()))
                  << (variant == 0 ? "plane" : variant == 1 ? "axial" : "tilted axial") << " link " << m.links[l].name
                  << " dof " << m.updateNames()[k];
            }
          }
        }
      }
    }
  }
}

// A tilted axial template keeps part of its length in view when its link
// points at the camera (a rounded finger is then a disc): foreshortened as
// k + (1 - k) sin(theta) instead of sin(theta); without the tilt it shrinks to
// a sliver. Side-on (theta = 90 degrees) both have the full length.
TEST(Warp, TiltedAxialTemplateKeepsItsLengthWhenTheLinkPointsAtTheCamera) {
  HandModel m = loadModel(test::data("models/two-finger.yaml"));
  const Camera cam = Camera::fromFov(60, 640, 480);
  const int link = m.linkIndex("index_middle");
  ASSERT_GE(link, 0);
  const double L = m.links[link].length_mm;
  // Image length of the template's middle 80 % and the angle theta between the
  // link's axis and the ray to its middle.
  auto measure = [&](double tilt, double pitch_deg, double* sin_theta) {
    HandModel mm = m;
    mm.links[link].template_plane = TemplatePlane::Axial;
    mm.links[link].template_tilt = tilt;
    HandState s = HandState::rest(mm);
    s.camera_t_palm_mm = Eigen::Vector3d(0, 0, 500);
    // Pitch the hand about its x axis so the fingers turn toward the camera.
    s.camera_R_palm = Eigen::Quaterniond(Eigen::AngleAxisd(-pitch_deg * M_PI / 180, Eigen::Vector3d::UnitX()));
    const Pose pose = forwardKinematics(mm, s);
    const Eigen::Isometry3d& T = pose.camera_T_link[link];
    const Eigen::Vector3d axis = T.linear().col(1), mid = T * Eigen::Vector3d(0, L / 2, 0);
    if (sin_theta) *sin_theta = axis.cross(mid.normalized()).norm();
    auto w = computeWarps(mm, cam, s, Deformation::Perspective, 1.0);
    EXPECT_TRUE(w[link].valid);
    return (w[link].toImage(Eigen::Vector2d(0, 0.9 * L)) - w[link].toImage(Eigen::Vector2d(0, 0.1 * L))).norm();
  };
  double st0 = 0;
  measure(0, 0, &st0);
  ASSERT_GT(st0, 0.9);
  const double k = 0.8;
  for (double pitch : {0.0, 30.0, 60.0, 75.0, 85.0}) {
    double st = 0;
    const double plain = measure(0, pitch, &st), tilted = measure(k, pitch, nullptr);
    // Perspective scales both alike (the link comes nearer as it turns): compare their ratio.
    const double want = (k + (1 - k) * st) / st;
    EXPECT_NEAR(tilted / plain, want, 0.05 * want) << pitch;
    if (st < 0.5) {
      EXPECT_GT(tilted, 2 * plain) << pitch;
    }
  }
}

// An axial template keeps its width when its link rolls about its own axis
// (a plane template narrows as cos(roll)), and its plane normal faces the camera.
TEST(Warp, AxialTemplateKeepsItsWidthWhenTheLinkRolls) {
  HandModel m = loadModel(test::data("models/two-finger.yaml"));
  const Camera cam = Camera::fromFov(60, 640, 480);
  const int link = m.linkIndex("index_middle");
  ASSERT_GE(link, 0);
  auto width = [&](TemplatePlane kind, double roll_deg) {
    HandModel mm = m;
    mm.links[link].template_plane = kind;
    HandState s = HandState::rest(mm);
    s.camera_t_palm_mm = Eigen::Vector3d(0, 0, 500);
    // Roll the whole hand about its palm +y (the fingers' long axes).
    s.camera_R_palm = s.camera_R_palm * Eigen::Quaterniond(Eigen::AngleAxisd(roll_deg * M_PI / 180, Eigen::Vector3d::UnitY()));
    auto w = computeWarps(mm, cam, s, Deformation::Perspective, 1.0);
    EXPECT_TRUE(w[link].valid);
    const double v = mm.links[link].length_mm / 2;
    return (w[link].toImage(Eigen::Vector2d(5, v)) - w[link].toImage(Eigen::Vector2d(-5, v))).norm();
  };
  const double w0 = width(TemplatePlane::Plane, 0);
  EXPECT_NEAR(width(TemplatePlane::Axial, 0), w0, 0.02 * w0);
  EXPECT_NEAR(width(TemplatePlane::Axial, 50), w0, 0.05 * w0);
  // The fixed plane narrows (by less than cos 50: the link's axis is not
  // exactly the roll axis, and perspective), the axial one does not.
  EXPECT_LT(width(TemplatePlane::Plane, 50), 0.92 * w0);
}

INSTANTIATE_TEST_SUITE_P(BothModels, JacobianTest, ::testing::Values("full-hand.yaml", "two-finger.yaml"));

TEST(Kinematics, UpdateAndDifferenceAreInverse) {
  HandModel m = loadModel(test::data("models/full-hand.yaml"));
  std::mt19937 rng(3);
  HandState a = test::randomState(m, rng);
  test::shrinkInside(m, a, 0.05);
  Eigen::VectorXd d = Eigen::VectorXd::Random(m.numDofs()) * 0.02;
  HandState b = applyUpdate(m, a, d);
  EXPECT_LT((stateDifference(m, a, b) - d).norm(), 1e-9);
}
