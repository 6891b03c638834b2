// The click-drag initialisation editor (ui/init_editor.hpp), without GL: each
// gesture against core's projection and kinematics.
#include <gtest/gtest.h>

#include <cmath>

#include "core/kinematics.hpp"
#include "core/model.hpp"
#include "ui/init_editor.hpp"
#include "ui/renderer.hpp"

namespace digiteyes {
namespace {

std::string data(const std::string& rel) { return std::string(DIGITEYES_DATA_DIR) + "/" + rel; }

Eigen::Vector2d kp(const HandModel& m, const Camera& c, const HandState& s,
                   const std::string& name) {
  auto names = m.keypointNames();
  auto k = keypoints3d(m, forwardKinematics(m, s));
  for (size_t i = 0; i < names.size(); ++i)
    if (names[i] == name) return c.project(k[i]);
  ADD_FAILURE() << "no keypoint " << name;
  return {0, 0};
}

struct Fixture : ::testing::Test {
  HandModel full = loadModel(data("models/full-hand.yaml"));
  HandModel two = loadModel(data("models/two-finger.yaml"));
  Camera cam = Camera::fromFov(60, 640, 480);
};

TEST_F(Fixture, PalmDragByTheWristMovesItExactlyByTheOffset) {
  HandState s0 = HandState::rest(two);
  ui::InitEditor ed(two, cam, s0);
  const Eigen::Vector2d w0 = kp(two, cam, s0, "wrist");
  ui::Pick p = ed.press(0, w0 + Eigen::Vector2d(2, -1), false);
  ASSERT_EQ(p.kind, ui::DragKind::kMovePalm);
  EXPECT_EQ(p.what, "wrist");
  const Eigen::Vector2d offset(37, -21);
  for (int i = 1; i <= 5; ++i) ed.move(w0 + offset * (i / 5.0));
  ed.release();
  const HandState& s1 = ed.state();
  EXPECT_LT((kp(two, cam, s1, "wrist") - (w0 + offset)).norm(), 1e-6);
  EXPECT_NEAR(s1.camera_t_palm_mm.z(), s0.camera_t_palm_mm.z(), 1e-9);  // in the image plane
  EXPECT_TRUE(s1.camera_R_palm.isApprox(s0.camera_R_palm));
  EXPECT_TRUE(s1.joints_rad.isApprox(s0.joints_rad));
}

TEST_F(Fixture, PalmDragElsewhereKeepsTheGrabbedPalmPointUnderTheCursor) {
  HandState s0 = HandState::rest(full);
  ui::InitEditor ed(full, cam, s0);
  // A pixel inside the palm window, away from keypoints.
  const Eigen::Vector2d w = kp(full, cam, s0, "wrist"), m = kp(full, cam, s0, "middle_finger_mcp");
  const Eigen::Vector2d at = 0.5 * (w + m) + Eigen::Vector2d(8, 0);
  ui::Pick p = ed.press(0, at, false);
  ASSERT_EQ(p.kind, ui::DragKind::kMovePalm);
  ASSERT_EQ(p.link, 0);
  EXPECT_NEAR(p.p_link.z(), 0, 1e-9);  // on the palm's template plane
  const Pose pose0 = forwardKinematics(full, s0);
  EXPECT_LT((cam.project(pose0.camera_T_link[0] * p.p_link) - at).norm(), 1e-6);
  ed.move(at + Eigen::Vector2d(-60, 25));
  const Pose pose1 = forwardKinematics(full, ed.state());
  EXPECT_LT(
      (cam.project(pose1.camera_T_link[0] * p.p_link) - (at + Eigen::Vector2d(-60, 25))).norm(),
      1e-6);
}

TEST_F(Fixture, FingertipDragBendsOnlyThatFingerWithinLimits) {
  HandState s0 = HandState::rest(full);
  ui::InitEditor ed(full, cam, s0);
  const Eigen::Vector2d tip = kp(full, cam, s0, "index_finger_tip"),
                        mcp = kp(full, cam, s0, "index_finger_mcp");
  ui::Pick p = ed.press(0, tip, false);
  ASSERT_EQ(p.kind, ui::DragKind::kBendFinger);
  EXPECT_EQ(p.what, "index_finger_tip");
  const Eigen::Vector2d target = tip + 30 * (mcp - tip).normalized() + Eigen::Vector2d(3, 0);
  for (int i = 1; i <= 10; ++i) ed.move(tip + (target - tip) * (i / 10.0));
  ed.release();
  const HandState s1 = ed.state();
  EXPECT_LT((kp(full, cam, s1, "index_finger_tip") - target).norm(), 0.5);
  EXPECT_TRUE(s1.camera_t_palm_mm.isApprox(s0.camera_t_palm_mm, 1e-9));
  EXPECT_TRUE(s1.camera_R_palm.isApprox(s0.camera_R_palm, 1e-9));
  for (size_t j = 0; j < full.joints.size(); ++j) {
    const Joint& J = full.joints[j];
    EXPECT_GE(s1.joints_rad[j], J.min_rad - 1e-9) << J.name;
    EXPECT_LE(s1.joints_rad[j], J.max_rad + 1e-9) << J.name;
    if (full.links[J.link].chain != "index") {
      EXPECT_NEAR(s1.joints_rad[j], s0.joints_rad[j], 1e-6) << J.name;
    }
  }
  double bent = 0;
  for (size_t j = 0; j < full.joints.size(); ++j)
    if (full.links[full.joints[j].link].chain == "index")
      bent += std::abs(s1.joints_rad[j] - s0.joints_rad[j]);
  EXPECT_GT(bent, 0.2);
}

TEST_F(Fixture, DraggingPastReachStopsAtTheJointLimits) {
  HandState s0 = HandState::rest(two);
  ui::InitEditor ed(two, cam, s0);
  const Eigen::Vector2d tip = kp(two, cam, s0, "index_finger_tip"),
                        mcp = kp(two, cam, s0, "index_finger_mcp");
  ASSERT_EQ(ed.press(0, tip, false).kind, ui::DragKind::kBendFinger);
  for (int i = 1; i <= 20; ++i)
    ed.move(tip + (mcp - tip) * (i / 20.0) * 3.0);  // far past the knuckle
  for (size_t j = 0; j < two.joints.size(); ++j) {
    EXPECT_GE(ed.state().joints_rad[j], two.joints[j].min_rad - 1e-9);
    EXPECT_LE(ed.state().joints_rad[j], two.joints[j].max_rad + 1e-9);
  }
  EXPECT_TRUE(ed.state().allFinite());
}

TEST_F(Fixture, KnuckleOnThePalmMovesThePalm) {
  HandState s0 = HandState::rest(full);
  ui::InitEditor ed(full, cam, s0);
  // No joint moves a finger's base, so grabbing it moves the hand.
  ui::Pick p = ed.pickAt(kp(full, cam, s0, "index_finger_mcp"));
  EXPECT_EQ(p.kind, ui::DragKind::kMovePalm);
  EXPECT_EQ(p.what, "index_finger_mcp");
  ui::Pick q = ed.pickAt(kp(full, cam, s0, "index_finger_pip"));
  EXPECT_EQ(q.kind, ui::DragKind::kBendFinger);
}

TEST_F(Fixture, ScrollChangesTheDistanceKeepingThePalmCentrePixel) {
  HandState s0 = HandState::rest(full);
  ui::InitEditor ed(full, cam, s0);
  const auto& b = full.links[0].boundary;
  Eigen::Vector2d c(0, 0);
  for (const auto& v : b) c += v;
  c /= double(b.size());
  const Eigen::Vector3d c0 =
      s0.camera_t_palm_mm + s0.camera_R_palm * Eigen::Vector3d(c.x(), c.y(), 0);
  ASSERT_TRUE(ed.scroll(2));
  const HandState& s1 = ed.state();
  const Eigen::Vector3d c1 =
      s1.camera_t_palm_mm + s1.camera_R_palm * Eigen::Vector3d(c.x(), c.y(), 0);
  EXPECT_LT((cam.project(c1) - cam.project(c0)).norm(), 1e-9);
  EXPECT_NEAR(c1.z() / c0.z(), std::pow(0.96, 2), 1e-9);  // closer: the wheel away from the user
  ed.scroll(-2);
  EXPECT_TRUE(ed.state().camera_t_palm_mm.isApprox(s0.camera_t_palm_mm, 1e-9));
}

TEST_F(Fixture, RightDragRotatesAboutThePalmCentre) {
  HandState s0 = HandState::rest(two);  // palm rotation is fixed for tracking, free here
  ui::InitEditor ed(two, cam, s0);
  const auto& b = two.links[0].boundary;
  Eigen::Vector2d c(0, 0);
  for (const auto& v : b) c += v;
  c /= double(b.size());
  const Eigen::Vector3d c0 =
      s0.camera_t_palm_mm + s0.camera_R_palm * Eigen::Vector3d(c.x(), c.y(), 0);
  ASSERT_EQ(ed.press(1, {300, 200}, false).kind, ui::DragKind::kRotate);
  ed.move({320, 200});  // 20 px at 0.5 deg/px: 10 degrees about the image's vertical axis
  ed.release();
  const HandState s1 = ed.state();
  const Eigen::Vector3d c1 =
      s1.camera_t_palm_mm + s1.camera_R_palm * Eigen::Vector3d(c.x(), c.y(), 0);
  EXPECT_LT((c1 - c0).norm(), 1e-9);
  const Eigen::AngleAxisd d(s1.camera_R_palm * s0.camera_R_palm.inverse());
  EXPECT_NEAR(d.angle(), 10 * M_PI / 180, 1e-9);
  EXPECT_NEAR(std::abs(d.axis().y()), 1.0, 1e-9);
  ASSERT_EQ(ed.press(1, {300, 200}, true).kind, ui::DragKind::kRoll);
  ed.move({310, 200});
  const Eigen::AngleAxisd r(ed.state().camera_R_palm * s1.camera_R_palm.inverse());
  EXPECT_NEAR(r.angle(), 5 * M_PI / 180, 1e-9);
  EXPECT_NEAR(std::abs(r.axis().z()), 1.0, 1e-9);
}

TEST_F(Fixture, ResetReturnsToTheStartPose) {
  HandState s0 = HandState::rest(two);
  ui::InitEditor ed(two, cam, s0);
  ed.scroll(3);
  ed.press(0, kp(two, cam, s0, "wrist"), false);
  ed.move(kp(two, cam, s0, "wrist") + Eigen::Vector2d(10, 10));
  ed.reset();
  EXPECT_FALSE(ed.dragging());
  EXPECT_TRUE(ed.state().camera_t_palm_mm.isApprox(s0.camera_t_palm_mm));
}

double polygonArea(const std::vector<Eigen::Vector2d>& p) {
  double a = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    const auto &u = p[i], &v = p[(i + 1) % p.size()];
    a += u.x() * v.y() - u.y() * v.x();
  }
  return std::abs(a) / 2;
}

TEST(Triangulate, CoversConcaveAndModelPolygonsExactly) {
  std::vector<std::vector<Eigen::Vector2d>> polys = {
      {{0, 0}, {4, 0}, {4, 1}, {1, 1}, {1, 3}, {0, 3}},                   // an L, counter-clockwise
      {{0, 3}, {1, 3}, {1, 1}, {4, 1}, {4, 0}, {0, 0}},                   // the same, clockwise
      {{0, 0}, {2, 1}, {4, 0}, {3, 2}, {4, 4}, {2, 3}, {0, 4}, {1, 2}}};  // a star
  for (const char* f : {"models/full-hand.yaml", "models/two-finger.yaml"})
    for (const auto& l : loadModel(data(f)).links) polys.push_back(l.boundary);
  for (const auto& p : polys) {
    auto tri = ui::triangulatePolygon(p);
    ASSERT_EQ(tri.size() % 3, 0u);
    EXPECT_EQ(tri.size(), 3 * (p.size() - 2));
    double sum = 0;
    for (size_t t = 0; t < tri.size(); t += 3)
      sum += polygonArea({p[tri[t]], p[tri[t + 1]], p[tri[t + 2]]});
    EXPECT_NEAR(sum, polygonArea(p), 1e-9 * std::max(1.0, polygonArea(p)));
  }
}

TEST(ViewMapping, WindowAndImagePixelsRoundTrip) {
  auto m = ui::ViewMapping::fit(1280, 1000, 2.0, 640, 480, ui::kTopBarPx, ui::kBottomBarPx);
  EXPECT_GT(m.scale, 1.5);
  for (const Eigen::Vector2d& p :
       {Eigen::Vector2d(0, 0), Eigen::Vector2d(639, 479), Eigen::Vector2d(320.25, 17.5)})
    EXPECT_LT((m.windowToImage(m.imageToWindow(p)) - p).norm(), 1e-9);
  auto one = ui::ViewMapping::fit(640, 480 + ui::kTopBarPx + ui::kBottomBarPx, 1.0, 640, 480,
                                  ui::kTopBarPx, ui::kBottomBarPx);
  EXPECT_EQ(one.scale, 1.0);
  // At 1:1 a cursor on window pixel (x, y + top bar) is over image pixel (x, y).
  EXPECT_LT((one.windowToImage({100, 50.0 + ui::kTopBarPx}) - Eigen::Vector2d(100, 50)).norm(),
            1e-12);
}

}  // namespace
}  // namespace digiteyes
