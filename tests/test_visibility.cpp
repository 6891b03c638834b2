// Visibility ordering (core/visibility): every row of Eq. 5 and Eq. 6, the
// Fig. 7 cases on a constructed thumb/finger geometry, the palm volume, an
// occlusion cycle (Fig. 11), the "stop" ambiguity, alternative orders, events,
// and the property that matters: the order never puts a template before one
// that occludes it, checked against a per-pixel depth render of the templates
// (tests/template_raster.hpp) on many random poses of every model, and against
// the ground-truth renderer's depth on the full-hand and stop-gesture scenarios.
#include <gtest/gtest.h>

#include <filesystem>
#include <iostream>
#include <set>
#include <sstream>

#include "core/error.hpp"
#include "core/synth/scenarios.hpp"
#include "core/visibility.hpp"
#include "tests/template_raster.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;

namespace {

constexpr double kDeg = M_PI / 180;

// A state whose camera sits at `eye` (palm frame, mm) looking at `target`.
HandState lookAt(const HandModel& m, const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                 const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ()) {
  const Eigen::Vector3d zc = (target - eye).normalized();
  Eigen::Vector3d xc = zc.cross(up);
  if (xc.norm() < 1e-6) xc = zc.cross(Eigen::Vector3d::UnitX());
  xc.normalize();
  const Eigen::Vector3d yc = zc.cross(xc);
  Eigen::Matrix3d camera_R_palm;
  camera_R_palm.row(0) = xc.transpose();
  camera_R_palm.row(1) = yc.transpose();
  camera_R_palm.row(2) = zc.transpose();
  HandState s = HandState::rest(m);
  s.camera_R_palm = Eigen::Quaterniond(camera_R_palm);
  s.camera_t_palm_mm = -camera_R_palm * eye;
  return s;
}

std::string names(const HandModel& m, const std::vector<test::OrderViolation>& v) {
  std::ostringstream s;
  for (const auto& x : v)
    s << m.links[x.occluder].name << " occludes " << m.links[x.occluded].name << " (" << x.pixels
      << " px); ";
  return s.str();
}

const ChainPairInfo* chainInfo(const VisibilityOrder& v, const std::string& a,
                               const std::string& b) {
  for (const auto& c : v.chains)
    if (c.chain_a == a && c.chain_b == b) return &c;
  return nullptr;
}

bool hasEdge(const VisibilityOrder& v, int occluder, int occluded) {
  for (const auto& e : v.edges)
    if (e.occluder == occluder && e.occluded == occluded) return true;
  return false;
}

// Two planar chains on a small palm: the finger moves in the plane x = 0
// (flexing about x), the thumb in the plane y = 20 (flexing about the palm's y);
// their planes meet in the dividing line x = 0, y = 20. The straight finger
// stays at y >= 50; the straight thumb reaches from x = 40 to x = -5, across
// the finger plane; the curled finger comes back across y = 20 at z = 20.
const char* kFig7Model = R"(%YAML:1.0
name: fig7
palm: {rotation: free, translation: free}
links:
  - {name: palm, chain: palm, length: 10, width: [10, 10]}
  - name: f1
    parent: palm
    chain: finger
    anchor: [0, 50, 0]
    joints: [{name: f1_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 120}]
    length: 20
    width: [10, 10]
  - name: f2
    parent: f1
    chain: finger
    anchor: [0, 20, 0]
    joints: [{name: f2_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 120}]
    length: 40
    width: [10, 10]
  - name: f3
    parent: f2
    chain: finger
    anchor: [0, 40, 0]
    joints: [{name: f3_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 120}]
    length: 20
    width: [10, 10]
  - name: t1
    parent: palm
    chain: thumb
    anchor: [40, 20, 0]
    rest_y: [-1, 0, 0]
    rest_z: [0, 0, 1]
    joints: [{name: t1_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 120}]
    length: 15
    width: [10, 10]
  - name: t2
    parent: t1
    chain: thumb
    anchor: [0, 15, 0]
    joints: [{name: t2_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 120}]
    length: 15
    width: [10, 10]
  - name: t3
    parent: t2
    chain: thumb
    anchor: [0, 15, 0]
    joints: [{name: t3_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 120}]
    length: 15
    width: [10, 10]
)";

struct Fig7 {
  HandModel m = parseModel(kFig7Model, "fig7 test model");
  Camera cam = Camera::fromFov(60, 320, 240);
  HandState pose(const Eigen::Vector3d& eye, double f1, double f2, double f3, double t) const {
    HandState s = lookAt(m, eye, Eigen::Vector3d(15, 35, 8));
    s.joints_rad << f1, f2, f3, t, t, t;
    return s;
  }
};

void expectNoViolations(const HandModel& m, const Camera& cam, const HandState& s,
                        const VisibilityOrder& v) {
  const Pose pose = forwardKinematics(m, s);
  const auto r = test::rasterTemplates(m, cam, pose);
  const auto bad = test::orderViolations(v, r, 1);
  EXPECT_TRUE(bad.empty()) << names(m, bad);
}

}  // namespace

// ---------------------------------------------------------------------------
// Eq. 4 / Eq. 5

TEST(Revolute, ViewAnglesInTheJointFrame) {
  // Joint axis z; A points from the joint along +x; B at 120 degrees; the camera
  // 30 degrees round from A in the joint plane and 20 degrees out of it.
  const Eigen::Vector3d cam(100 * std::cos(30 * kDeg), 100 * std::sin(30 * kDeg),
                            100 * std::tan(20 * kDeg));
  const RevoluteView v =
      revoluteView(Eigen::Vector3d::UnitZ(), Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitX(),
                   Eigen::Vector3d(std::cos(120 * kDeg), std::sin(120 * kDeg), 0), cam);
  EXPECT_NEAR(v.theta_j, 120 * kDeg, 1e-12);
  EXPECT_NEAR(v.theta_v, 30 * kDeg, 1e-12);
  EXPECT_NEAR(v.theta_n, 20 * kDeg, 1e-12);
}

TEST(Revolute, EachRowOfEq5) {
  const double off = 10, none = 0;  // phi_n off (10 rad), no motion
  // theta_v > 0: I_j meets [0, theta_v] => B >> A; [theta_v - pi, 0] => A >> B; else disjoint.
  EXPECT_EQ(revoluteRelation(0.3, 0.5, 1.0, none, 0, 0, off), Relation::BOccludesA);
  EXPECT_EQ(revoluteRelation(-1.5, -1.2, 1.0, none, 0, 0, off), Relation::AOccludesB);
  EXPECT_EQ(revoluteRelation(2.0, 2.5, 1.0, none, 0, 0, off),
            Relation::Disjoint);  // between A and B (W)
  EXPECT_EQ(revoluteRelation(-3.0, -2.5, 1.0, none, 0, 0, off),
            Relation::Disjoint);  // opposite (W')
  // theta_v < 0: I_j meets [theta_v, 0] => B >> A; [0, theta_v + pi] => A >> B; else disjoint.
  EXPECT_EQ(revoluteRelation(-0.5, -0.3, -1.0, none, 0, 0, off), Relation::BOccludesA);
  EXPECT_EQ(revoluteRelation(1.2, 1.5, -1.0, none, 0, 0, off), Relation::AOccludesB);
  EXPECT_EQ(revoluteRelation(-2.5, -2.0, -1.0, none, 0, 0, off), Relation::Disjoint);
  EXPECT_EQ(revoluteRelation(2.5, 3.0, -1.0, none, 0, 0, off), Relation::Disjoint);
  // The I_n row: a view more than phi_n out of the joint plane makes the links disjoint.
  EXPECT_EQ(revoluteRelation(0.3, 0.5, 1.0, none, 1.2, 0.1, 1.0), Relation::Disjoint);
  EXPECT_EQ(revoluteRelation(0.3, 0.5, 1.0, none, 1.2, 0.1, 1.15),
            Relation::BOccludesA);  // I_n meets it
  EXPECT_EQ(revoluteRelation(0.3, 0.5, 1.0, none, -1.2, 0.1, 1.15), Relation::BOccludesA);
}

TEST(Revolute, MotionIntervalsWidenTheRows) {
  // theta_j = 1.05 lies just past theta_v = 1.0 (disjoint); the joint's or the
  // view's motion interval reaches the B >> A row.
  EXPECT_EQ(revoluteRelation(1.05, 1.05, 1.0, 0, 0, 0, 10), Relation::Disjoint);
  EXPECT_EQ(revoluteRelation(0.95, 1.15, 1.0, 0, 0, 0, 10), Relation::BOccludesA);
  EXPECT_EQ(revoluteRelation(1.05, 1.05, 1.0, 0.1, 0, 0, 10), Relation::BOccludesA);
  // Both rows at once: an occlusion ambiguity (here: folding through 0).
  EXPECT_EQ(revoluteRelation(-0.1, 0.1, 1.0, 0, 0, 0, 10), Relation::Ambiguous);
  // A straight joint (theta_j = +-pi; the interval wraps) seen from the side: disjoint...
  EXPECT_EQ(revoluteRelation(M_PI - 0.2, M_PI + 0.2, 1.0, 0, 0, 0, 10), Relation::Disjoint);
  // ...unless part of a template reaches past the joint line: then bending one
  // way or the other decides who is in front (the flat palm and a knuckle).
  EXPECT_EQ(revoluteRelation(M_PI - 0.2, M_PI - 0.1, 1.0, 0, 0, 0, 10, true, false),
            Relation::BOccludesA);
  EXPECT_EQ(revoluteRelation(M_PI + 0.1, M_PI + 0.2, 1.0, 0, 0, 0, 10, true, false),
            Relation::AOccludesB);
  EXPECT_EQ(revoluteRelation(M_PI - 0.2, M_PI + 0.2, 1.0, 0, 0, 0, 10, true, false),
            Relation::Ambiguous);
  EXPECT_EQ(revoluteRelation(M_PI - 0.2, M_PI - 0.1, 1.0, 0, 0, 0, 10, false, true),
            Relation::AOccludesB);
}

TEST(Revolute, AgreesWithTheDepthRenderOfTwoLinks) {
  // Every hinge pair the analyzer decides with Eq. 5 on the two-link arm, over
  // random joint angles and views: no pixel contradicts the relation.
  const HandModel m = loadModel(test::data("models/two-link.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityAnalyzer an(m);
  ASSERT_TRUE(an.revoluteApplies(1));
  ASSERT_TRUE(an.revoluteApplies(2));
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1, 1);
  int decided = 0, checked = 0;
  for (int i = 0; i < 120; ++i) {
    HandState s = HandState::rest(m);
    s.joints_rad << 170 * kDeg * u(rng), 160 * kDeg * u(rng);
    s.camera_R_palm =
        s.camera_R_palm * Eigen::Quaterniond(expSO3(Eigen::Vector3d(u(rng), u(rng), u(rng))));
    const VisibilityOrder v = an.compute(cam, s, Eigen::VectorXd());
    const auto r = test::rasterTemplates(m, cam, forwardKinematics(m, s));
    for (int b : {1, 2}) {
      const int a = b - 1;
      if (v.ruleOf(a, b) != VisibilityRule::Revolute) continue;
      ++decided;
      const Relation rel = v.relationOf(a, b);
      if (r.at(a, b) > 0) {
        ++checked;
        EXPECT_TRUE(rel == Relation::AOccludesB || rel == Relation::Ambiguous)
            << "pose " << i << " link " << b;
      }
      if (r.at(b, a) > 0) {
        ++checked;
        EXPECT_TRUE(rel == Relation::BOccludesA || rel == Relation::Ambiguous)
            << "pose " << i << " link " << b;
      }
    }
  }
  EXPECT_GT(decided, 150);
  EXPECT_GT(checked, 40);  // enough folded views where the links really overlap
}

// ---------------------------------------------------------------------------
// Eq. 6

TEST(WithinChain, EachRowOfEq6) {
  using R = Relation;
  // 1 >> 2 or 2 >> 3 => 1 >> 3
  EXPECT_EQ(withinChainRelation(R::AOccludesB, R::Disjoint), R::AOccludesB);
  EXPECT_EQ(withinChainRelation(R::Disjoint, R::AOccludesB), R::AOccludesB);
  EXPECT_EQ(withinChainRelation(R::AOccludesB, R::AOccludesB), R::AOccludesB);
  // 2 >> 1 or 3 >> 2 => 3 >> 1
  EXPECT_EQ(withinChainRelation(R::BOccludesA, R::Disjoint), R::BOccludesA);
  EXPECT_EQ(withinChainRelation(R::Disjoint, R::BOccludesA), R::BOccludesA);
  EXPECT_EQ(withinChainRelation(R::BOccludesA, R::BOccludesA), R::BOccludesA);
  // 1 ~ 2 and 2 ~ 3 => 1 ~ 3
  EXPECT_EQ(withinChainRelation(R::Disjoint, R::Disjoint), R::Disjoint);
  // Both rows fire: not decided by Eq. 6 (the analyzer falls back to the template test).
  EXPECT_EQ(withinChainRelation(R::AOccludesB, R::BOccludesA), R::Ambiguous);
  EXPECT_EQ(withinChainRelation(R::Ambiguous, R::Disjoint), R::Ambiguous);
}

TEST(WithinChain, CurledFingerSeenFromTheSideUsesEq6) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityAnalyzer an(m);
  const int prox = m.linkIndex("index_proximal"), dist = m.linkIndex("index_distal");
  int used = 0;
  for (double side : {-1.0, 1.0})
    for (double elev : {-40.0, 0.0, 40.0}) {
      // The camera in the index finger's plane-ish, in front of or behind the curl.
      const Eigen::Vector3d eye(25 + 60 * std::sin(elev * kDeg), 120 + 300 * side, 150);
      HandState s = lookAt(m, eye, Eigen::Vector3d(25, 110, 20));
      s.joints_rad[m.jointIndex("index_mcp")] = 30 * kDeg;
      s.joints_rad[m.jointIndex("index_pip")] = 70 * kDeg;
      s.joints_rad[m.jointIndex("index_dip")] = 50 * kDeg;
      const VisibilityOrder v = an.compute(cam, s, Eigen::VectorXd());
      if (v.ruleOf(prox, dist) == VisibilityRule::WithinChain) ++used;
      expectNoViolations(m, cam, s, v);
    }
  EXPECT_GT(used, 0);
}

TEST(WithinChain, SteepFingerPlaneIsDisjointWithPhiN) {
  // Seen from the thumb side, the index finger's plane faces the camera: more
  // than phi_n = 60 degrees out of every joint plane, so its links are disjoint.
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityConfig cfg;
  cfg.phi_n_rad = 60 * kDeg;
  VisibilityAnalyzer an(m, cfg);
  HandState s = lookAt(m, Eigen::Vector3d(400, 110, 40), Eigen::Vector3d(25, 110, 20));
  s.joints_rad[m.jointIndex("index_pip")] = 60 * kDeg;
  s.joints_rad[m.jointIndex("index_dip")] = 40 * kDeg;
  const VisibilityOrder v = an.compute(cam, s, Eigen::VectorXd());
  const int p = m.linkIndex("index_proximal"), mid = m.linkIndex("index_middle"),
            d = m.linkIndex("index_distal");
  EXPECT_EQ(v.relationOf(p, mid), Relation::Disjoint);
  EXPECT_EQ(v.relationOf(mid, d), Relation::Disjoint);
  EXPECT_EQ(v.relationOf(p, d), Relation::Disjoint);
  EXPECT_EQ(v.ruleOf(p, mid), VisibilityRule::Revolute);
  // The default (phi_n off) still orders them by Eq. 4.
  VisibilityAnalyzer exact(m);
  const VisibilityOrder w = exact.compute(cam, s, Eigen::VectorXd());
  EXPECT_NE(w.relationOf(mid, d), Relation::Disjoint);
  expectNoViolations(m, cam, s, w);
}

// ---------------------------------------------------------------------------
// Fig. 7: the thumb against a finger

TEST(ChainPlanes, PureCases) {
  // Chain 1's slab along n1 is [-5, 5]; chain 2 lies at [20, 40] (clear of it) or
  // [-10, 30] (across it). Camera at 100 or -100 along the normal.
  const SlabRange own{-5, 5}, clear{20, 40}, across{-10, 30};
  auto plane = [](SlabRange o, SlabRange other, double cam) {
    return PlaneTestInput{o, other, cam, 1.0};
  };
  // (a) both separated; the camera on chain 2's side of plane 1 and on chain 2's side of plane 2.
  ChainPairResult a = chainPlanesRelation(plane(own, clear, 100), plane(own, clear, -100));
  EXPECT_EQ(a.kase, ChainCase::SeparatedBoth);
  EXPECT_EQ(a.relation, Relation::BOccludesA);
  // (a), opposite quadrant: the planes disagree -> the chains cannot overlap.
  ChainPairResult a2 = chainPlanesRelation(plane(own, clear, 100), plane(own, clear, 100));
  EXPECT_EQ(a2.kase, ChainCase::SeparatedBoth);
  EXPECT_EQ(a2.relation, Relation::Disjoint);
  // (b) chain 2 crosses plane 1; plane 2 alone decides.
  ChainPairResult b = chainPlanesRelation(plane(own, across, 100), plane(own, clear, 100));
  EXPECT_EQ(b.kase, ChainCase::OneCrosses);
  EXPECT_EQ(b.relation, Relation::AOccludesB);  // camera on chain 1's side of plane 2
  // (c) both cross: undecided at chain level.
  ChainPairResult c = chainPlanesRelation(plane(own, across, 100), plane(own, across, 100));
  EXPECT_EQ(c.kase, ChainCase::BothCross);
  EXPECT_EQ(c.relation, Relation::Ambiguous);
  // A camera in the gap can be put on either side of a separating plane: each
  // side alone decides; a camera whose motion spans the whole gap cannot.
  EXPECT_EQ(chainPlanesRelation(PlaneTestInput{own, clear, 6, 2}, plane(own, across, 0)).relation,
            Relation::AOccludesB);
  EXPECT_EQ(chainPlanesRelation(PlaneTestInput{own, clear, 15, 12}, plane(own, across, 0)).relation,
            Relation::Ambiguous);
}

TEST(ChainPlanes, Fig7aNeitherCrosses) {
  Fig7 f;
  VisibilityAnalyzer an(f.m);
  const int nf = f.m.linkIndex("f2"), nt = f.m.linkIndex("t2");
  // The finger rises at 45 degrees (stays at y >= 50), the thumb curls up (never
  // reaches x = 0): neither crosses the dividing line. The camera sees it from
  // four quadrants: beside the finger or the thumb (ordered; the cameras look
  // through one chain at the other), or between / opposite them (disjoint).
  struct Q {
    Eigen::Vector3d eye;
    Relation expect;  // finger (A) vs thumb (B)
  };
  const Q quadrants[] = {{{-120, 220, 41}, Relation::AOccludesB},   // x < 0, y > 20
                         {{160, -130, -8}, Relation::BOccludesA},   // x > 0, y < 20
                         {{160, 160, 120}, Relation::Disjoint},     // between them (W)
                         {{-160, -160, 120}, Relation::Disjoint}};  // opposite (W')
  for (const auto& q : quadrants) {
    const HandState s = f.pose(q.eye, 45 * kDeg, 0, 0, 60 * kDeg);
    const VisibilityOrder v = an.compute(f.cam, s, Eigen::VectorXd());
    const ChainPairInfo* info = chainInfo(v, "finger", "thumb");
    if (q.expect != Relation::Disjoint) {
      ASSERT_NE(info, nullptr) << q.eye.transpose();
      EXPECT_EQ(info->kase, ChainCase::SeparatedBoth) << q.eye.transpose();
      EXPECT_EQ(info->relation, q.expect) << q.eye.transpose();
      // The chains really overlap there, in the expected order.
      const auto r = test::rasterTemplates(f.m, f.cam, forwardKinematics(f.m, s));
      EXPECT_GT(q.expect == Relation::AOccludesB ? r.at(nf, nt) + r.at(nf, nt + 1)
                                                 : r.at(nt, nf) + r.at(nt + 1, nf),
                0);
    } else {
      if (info) {
        EXPECT_EQ(info->relation, Relation::Disjoint) << q.eye.transpose();
      }
      for (const char* t : {"t1", "t2", "t3"})
        for (const char* g : {"f1", "f2", "f3"})
          EXPECT_EQ(v.relationOf(f.m.linkIndex(g), f.m.linkIndex(t)), Relation::Disjoint)
              << g << " " << t;
    }
    expectNoViolations(f.m, f.cam, s, v);
  }
}

TEST(ChainPlanes, Fig7bOneCrosses) {
  Fig7 f;
  VisibilityAnalyzer an(f.m);
  // Straight thumb across the finger plane; the raised finger clear of the thumb
  // plane: the thumb plane alone decides, by the camera's side of it.
  for (const auto& [eye, expect] :
       {std::pair{Eigen::Vector3d(30, 220, 80), Relation::AOccludesB},
        std::pair{Eigen::Vector3d(30, -130, -60), Relation::BOccludesA}}) {
    const HandState s = f.pose(eye, 45 * kDeg, 0, 0, 0);
    const VisibilityOrder v = an.compute(f.cam, s, Eigen::VectorXd());
    const ChainPairInfo* info = chainInfo(v, "finger", "thumb");
    ASSERT_NE(info, nullptr) << eye.transpose();
    EXPECT_EQ(info->kase, ChainCase::OneCrosses);
    EXPECT_EQ(info->relation, expect) << eye.transpose();
    expectNoViolations(f.m, f.cam, s, v);
  }
}

TEST(ChainPlanes, Fig7cBothCrossResolvedByFig7d) {
  Fig7 f;
  VisibilityAnalyzer an(f.m);
  const int f2 = f.m.linkIndex("f2");
  // The finger curls back over the straight thumb (20 mm above it): both chains
  // cross the dividing line. From above the finger comes first, from below the thumb.
  for (const auto& [eye, finger_first] : {std::pair{Eigen::Vector3d(20, 25, 260), true},
                                          std::pair{Eigen::Vector3d(20, 25, -260), false}}) {
    const HandState s = f.pose(eye, 90 * kDeg, 90 * kDeg, 0, 0);
    const VisibilityOrder v = an.compute(f.cam, s, Eigen::VectorXd());
    const ChainPairInfo* info = chainInfo(v, "finger", "thumb");
    ASSERT_NE(info, nullptr);
    EXPECT_EQ(info->kase, ChainCase::BothCross);
    // The report's line test in the nearer chain's plane.
    EXPECT_EQ(info->fig7d, finger_first ? Relation::AOccludesB : Relation::BOccludesA);
    // The template-level test (what the graph uses) agrees, and with the pixels.
    bool any = false;
    for (const char* t : {"t1", "t2", "t3"}) {
      const int ti = f.m.linkIndex(t);
      const Relation r = v.relationOf(f2, ti);
      if (r == Relation::Disjoint) continue;
      any = true;
      EXPECT_EQ(r, finger_first ? Relation::AOccludesB : Relation::BOccludesA) << t;
      EXPECT_EQ(v.ruleOf(f2, ti), VisibilityRule::TemplatePlanes);
    }
    EXPECT_TRUE(any);
    expectNoViolations(f.m, f.cam, s, v);
  }
}

TEST(ChainPlanes, Fig7dRuleOnPoints) {
  // Chain 1 in the plane x = 0 covering y in [0, 40], z in [0, 10]; chain 2
  // pierces it at (0, 20, -30) (below chain 1) or (0, 60, 5) (beside it).
  const std::vector<Eigen::Vector3d> c1 = {{0, 0, 0}, {0, 40, 0}, {0, 40, 10}, {0, 0, 10}};
  const Eigen::Vector3d cam(200, 20, 300);  // projects to (0, 20, 300), above chain 1
  EXPECT_EQ(fig7dRule(Eigen::Vector3d::UnitX(), c1, {{-20, 20, -30}, {20, 20, -30}}, cam),
            Relation::AOccludesB);
  EXPECT_EQ(fig7dRule(Eigen::Vector3d::UnitX(), c1, {{-20, 60, 5}, {20, 60, 5}}, cam),
            Relation::BOccludesA);
  EXPECT_EQ(fig7dRule(Eigen::Vector3d::UnitX(), c1, {{10, 60, 5}, {20, 60, 5}}, cam),
            Relation::Disjoint);
  EXPECT_EQ(fig7dRule(Eigen::Vector3d::UnitX(), c1, {{-20, 20, 5}, {20, 20, 5}}, cam),
            Relation::Ambiguous);
}

// ---------------------------------------------------------------------------
// The palm's swept volume

TEST(PalmVolume, FistInFrontOfAndBehindThePalm) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityAnalyzer an(m);
  HandState fist = HandState::rest(m);
  for (const char* f : {"index", "middle", "ring", "pinky"}) {
    fist.joints_rad[m.jointIndex(std::string(f) + "_mcp")] = 80 * kDeg;
    fist.joints_rad[m.jointIndex(std::string(f) + "_pip")] = 95 * kDeg;
    fist.joints_rad[m.jointIndex(std::string(f) + "_dip")] = 60 * kDeg;
  }
  const int palm = m.linkIndex("palm");
  // Palm facing the camera: the curled fingers are in front of the palm plane.
  HandState front = fist;
  front.camera_R_palm = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()));
  front.camera_t_palm_mm = Eigen::Vector3d(0, 60, 420);
  VisibilityOrder vf = an.compute(cam, front, Eigen::VectorXd());
  const ChainPairInfo* pf = chainInfo(vf, "palm", "index");
  ASSERT_NE(pf, nullptr);
  EXPECT_TRUE(pf->palm);
  EXPECT_EQ(pf->relation, Relation::BOccludesA);  // the chain before the palm
  EXPECT_FALSE(pf->tip_in_swept_volume);
  EXPECT_TRUE(hasEdge(vf, m.linkIndex("index_distal"), palm));
  EXPECT_EQ(vf.ruleOf(m.linkIndex("index_distal"), palm), VisibilityRule::PalmVolume);
  expectNoViolations(m, cam, front, vf);
  // Back of the hand to the camera: the fingertips lie in the volume the palm
  // sweeps along the lines of sight, so the palm comes before the chain.
  HandState back = fist;
  back.camera_R_palm = Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ()));
  back.camera_t_palm_mm = Eigen::Vector3d(0, 60, 420);
  VisibilityOrder vb = an.compute(cam, back, Eigen::VectorXd());
  const ChainPairInfo* pb = chainInfo(vb, "palm", "index");
  ASSERT_NE(pb, nullptr);
  EXPECT_EQ(pb->relation, Relation::AOccludesB);
  EXPECT_TRUE(pb->tip_in_swept_volume);
  EXPECT_TRUE(hasEdge(vb, palm, m.linkIndex("index_distal")));
  const std::vector<int> pos = vb.positions();
  for (const char* l : {"index_distal", "middle_distal", "ring_distal", "pinky_distal"})
    EXPECT_LT(pos[palm], pos[m.linkIndex(l)]) << l;
  expectNoViolations(m, cam, back, vb);
}

// ---------------------------------------------------------------------------
// General objects: the occlusion graph, App. A's sort, cycles (Fig. 11)

TEST(OcclusionGraph, DepthFirstSortRespectsEdgesAndAsksOnlyUnvisited) {
  // The occlusion graph of Fig. 10 (a) in spirit: B >> F, A >> C, C >> D, D >> E, A >> E.
  enum { A, B, C, D, E, F, kN };
  const std::set<std::pair<int, int>> edges = {{B, F}, {A, C}, {C, D}, {D, E}, {A, E}};
  std::set<std::pair<int, int>> asked;
  int calls = 0;
  const std::vector<int> order = dfsOrder(kN, {A, B, C, D, E, F}, [&](int u, int v) {
    ++calls;
    EXPECT_TRUE(asked.insert({std::min(u, v), std::max(u, v)}).second) << "pair asked twice";
    return edges.count({u, v}) > 0;
  });
  ASSERT_EQ(order.size(), size_t(kN));
  std::vector<int> pos(kN);
  for (int i = 0; i < kN; ++i) pos[order[i]] = i;
  for (const auto& [u, v] : edges) EXPECT_LT(pos[u], pos[v]);
  EXPECT_LE(calls, kN * (kN - 1) / 2);
}

TEST(OcclusionGraph, ThreeStripsFormACycle) {
  // Fig. 11: three strips round a triangle, each passing over the next at one
  // corner and under the previous at another. No visibility order exists.
  std::ostringstream y;
  y << "%YAML:1.0\nname: fig11\npalm: {rotation: fixed, translation: fixed, default_rotation_deg: "
       "[0, 0, 0], "
       "default_translation_mm: [0, 0, 400]}\nlinks:\n  - {name: base, chain: base, length: 4, "
       "width: [4, 4]}\n";
  for (int i = 0; i < 3; ++i) {
    const double a0 = (90 + 120 * i) * kDeg, a1 = (90 + 120 * (i + 1)) * kDeg;
    const Eigen::Vector2d v0(40 * std::cos(a0), 40 * std::sin(a0)),
        v1(40 * std::cos(a1), 40 * std::sin(a1));
    const Eigen::Vector2d start = v0 - 0.3 * (v1 - v0);
    const Eigen::Vector3d d(1.6 * (v1 - v0).x(), 1.6 * (v1 - v0).y(),
                            24);  // 24 mm deeper at the far end
    const Eigen::Vector3d u = d.normalized();
    Eigen::Vector3d nz = Eigen::Vector3d::UnitZ() - u.z() * u;
    nz.normalize();
    y << "  - {name: s" << i << ", parent: base, chain: s" << i << ", anchor: [" << start.x()
      << ", " << start.y() << ", -12], rest_y: [" << u.x() << ", " << u.y() << ", " << u.z()
      << "], rest_z: [" << nz.x() << ", " << nz.y() << ", " << nz.z() << "], length: " << d.norm()
      << ", width: [10, 10]}\n";
  }
  const HandModel m = parseModel(y.str(), "fig11 test model");
  const Camera cam = Camera::fromFov(50, 320, 240);
  const HandState s = HandState::rest(m);
  const auto r = test::rasterTemplates(m, cam, forwardKinematics(m, s));
  // The pixels say s1 >> s0, s2 >> s1, s0 >> s2.
  ASSERT_GT(r.at(2, 1), 0);
  ASSERT_GT(r.at(3, 2), 0);
  ASSERT_GT(r.at(1, 3), 0);
  ASSERT_EQ(r.at(1, 2) + r.at(2, 3) + r.at(3, 1), 0);
  for (bool kin : {true, false}) {
    VisibilityConfig cfg;
    cfg.kinematic_rules = kin;
    const VisibilityOrder v = computeVisibility(m, cam, s, Eigen::VectorXd(), cfg);
    ASSERT_EQ(v.cycles.size(), 1u);
    EXPECT_EQ(v.cycles[0], (std::vector<int>{1, 2, 3}));
    EXPECT_EQ(v.current_cycles, v.cycles);
    EXPECT_FALSE(v.valid());
    EXPECT_TRUE(hasEdge(v, 2, 1) && hasEdge(v, 3, 2) && hasEdge(v, 1, 3));
  }
}

// ---------------------------------------------------------------------------
// Occlusion ambiguity: the "stop" gesture, and the policy's alternative orders

namespace {

HandState stopPose(const HandModel& m, double turn_deg) {
  HandState s = HandState::rest(m);
  // Fingers together: undo the rest splay of index, ring and pinky.
  s.joints_rad[m.jointIndex("index_abd")] = 6 * kDeg;
  s.joints_rad[m.jointIndex("ring_abd")] = -6 * kDeg;
  s.joints_rad[m.jointIndex("pinky_abd")] = -14 * kDeg;
  // Palm to the camera (fingers up), turned about the vertical (palm y) axis.
  s.camera_R_palm =
      Eigen::Quaterniond(Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()) *
                         Eigen::AngleAxisd(turn_deg * kDeg, Eigen::Vector3d::UnitY()));
  s.camera_t_palm_mm = Eigen::Vector3d(0, 90, 450);
  return s;
}

}  // namespace

TEST(Ambiguity, StopGestureIsFlagged) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityAnalyzer an(m);
  const VisibilityOrder v = an.compute(cam, stopPose(m, 0), Eigen::VectorXd());
  std::set<std::pair<std::string, std::string>> amb;
  for (const auto& a : v.ambiguities) amb.insert({m.links[a.a].name, m.links[a.b].name});
  // Neighbouring fingers pressed together, and the flat palm with each finger.
  EXPECT_TRUE(amb.count({"index_proximal", "middle_proximal"})) << amb.size();
  EXPECT_TRUE(amb.count({"middle_proximal", "ring_proximal"}));
  EXPECT_TRUE(amb.count({"ring_proximal", "pinky_proximal"}));
  for (const char* f : {"index_proximal", "middle_proximal", "ring_proximal", "pinky_proximal"})
    EXPECT_TRUE(amb.count({"palm", f})) << f;
  expectNoViolations(m, cam, stopPose(m, 0), v);
  // With the hand spread and bent the same ambiguities vanish.
  HandState spread = stopPose(m, 0);
  for (const char* f : {"index", "middle", "ring", "pinky"})
    spread.joints_rad[m.jointIndex(std::string(f) + "_mcp")] = 25 * kDeg;
  spread.joints_rad[m.jointIndex("index_abd")] = -15 * kDeg;
  spread.joints_rad[m.jointIndex("ring_abd")] = 15 * kDeg;
  spread.joints_rad[m.jointIndex("pinky_abd")] = 20 * kDeg;
  const VisibilityOrder w = an.compute(cam, spread, Eigen::VectorXd());
  for (const auto& a : w.ambiguities) {
    EXPECT_FALSE(m.links[a.a].chain != "palm" && m.links[a.b].chain != "palm" && a.overlap_px > 0)
        << m.links[a.a].name << "~" << m.links[a.b].name;
  }
}

TEST(Ambiguity, TurningTheStopHandAboutTheVerticalReordersTheFingers) {
  // The report: in the stop pose "rotation around the vertical axis changes the
  // visibility order of the fingers" (here through the anchor-depth tie-break).
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityAnalyzer an(m);
  const int idx = m.linkIndex("index_proximal"), pinky = m.linkIndex("pinky_proximal");
  const auto left = an.compute(cam, stopPose(m, -25), Eigen::VectorXd()).positions();
  const auto right = an.compute(cam, stopPose(m, 25), Eigen::VectorXd()).positions();
  EXPECT_NE(left[idx] < left[pinky], right[idx] < right[pinky]);
}

TEST(Ambiguity, AlternativeOrderSwapsThePairAndKeepsTheEdges) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  const VisibilityOrder v = computeVisibility(m, cam, stopPose(m, 10), Eigen::VectorXd());
  ASSERT_FALSE(v.ambiguities.empty());
  int found = 0;
  for (const auto& amb : v.ambiguities) {
    const auto alt = alternativeOrder(v, amb.a, amb.b);
    if (!alt) continue;
    ++found;
    VisibilityOrder w = v;
    w.order = *alt;
    const auto p0 = v.positions(), p1 = w.positions();
    EXPECT_NE(p0[amb.a] < p0[amb.b], p1[amb.a] < p1[amb.b]);
    for (const auto& e : v.edges) EXPECT_LT(p1[e.occluder], p1[e.occluded]);
  }
  EXPECT_GT(found, 0);
  EXPECT_EQ(alternativeOrders(v).size(), static_cast<size_t>(found));
  // A swap that would break a chain of edges does not exist: a >> c >> b, a ~ b.
  VisibilityOrder g;
  g.num_links = 3;
  g.order = {0, 2, 1};
  g.edges = {{0, 2, VisibilityRule::TemplatePlanes}, {2, 1, VisibilityRule::TemplatePlanes}};
  EXPECT_FALSE(alternativeOrder(g, 0, 1).has_value());
  EXPECT_TRUE(alternativeOrder(g, 0, 2) == std::nullopt);  // 0 >> 2 is an edge, not a free pair
}

// ---------------------------------------------------------------------------
// The property: no template before one that occludes it

namespace {

struct Tally {
  int poses = 0, violations = 0, ambiguous_skipped = 0, cyclic = 0, ambiguities = 0;
};

Tally randomPoses(const HandModel& m, int count, uint32_t seed, const VisibilityConfig& cfg,
                  bool any_rotation) {
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityAnalyzer an(m, cfg);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  Tally t;
  for (int i = 0; i < count; ++i) {
    HandState s = test::randomState(m, rng);
    if (any_rotation && m.palm_rotation_free && i % 2)
      s.camera_R_palm = Eigen::Quaterniond::UnitRandom();
    Eigen::VectorXd vel = Eigen::VectorXd::Zero(m.numDofs());
    for (int k = 0; k < vel.size(); ++k) vel[k] = 0.01 * u(rng);
    const Pose pose = forwardKinematics(m, s);
    const VisibilityOrder v = an.compute(cam, s, i % 3 ? vel : Eigen::VectorXd(), &pose);
    const auto r = test::rasterTemplates(m, cam, pose);
    const auto bad = test::orderViolations(v, r, 1, &t.ambiguous_skipped);
    EXPECT_TRUE(bad.empty()) << m.name << " pose " << i << ": " << names(m, bad);
    ++t.poses;
    t.violations += static_cast<int>(bad.size());
    t.cyclic += !v.current_cycles.empty();
    t.ambiguities += static_cast<int>(v.ambiguities.size());
  }
  std::cout << m.name << (cfg.kinematic_rules ? "" : " (App. A only)") << ": " << t.poses
            << " random poses, " << t.violations << " order violations, " << t.ambiguous_skipped
            << " occluding pairs skipped as flagged ambiguous, " << t.ambiguities
            << " ambiguities, " << t.cyclic << " poses with a current cycle\n";
  return t;
}

}  // namespace

TEST(DepthRender, FullHandRandomPosesNeverOrderAnOccluderLate) {
  const Tally t = randomPoses(loadModel(test::data("models/full-hand.yaml")), 200, 11, {}, true);
  EXPECT_EQ(t.violations, 0);
  EXPECT_EQ(t.cyclic, 0);
}

TEST(DepthRender, LeftHandTwoFingerAndTwoLinkModels) {
  EXPECT_EQ(randomPoses(loadModel(test::data("models/full-hand.yaml")).mirrored(), 80, 12, {}, true)
                .violations,
            0);
  EXPECT_EQ(
      randomPoses(loadModel(test::data("models/two-finger.yaml")), 80, 13, {}, false).violations,
      0);
  EXPECT_EQ(
      randomPoses(loadModel(test::data("models/two-link.yaml")), 80, 14, {}, false).violations, 0);
}

TEST(DepthRender, GeneralAlgorithmAloneAlsoHolds) {
  VisibilityConfig cfg;
  cfg.kinematic_rules = false;
  EXPECT_EQ(
      randomPoses(loadModel(test::data("models/full-hand.yaml")), 80, 15, cfg, true).violations, 0);
}

TEST(DepthRender, TemplatePlanesMovedOntoTheSkin) {
  // The tracker's surface_offset moves each template plane by half the link's
  // thickness along its z axis; with the same offsets the order stays right.
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  std::mt19937 rng(16);
  VisibilityConfig cfg;
  for (const auto& l : m.links) cfg.plane_z_mm.push_back((rng() % 2 ? 0.5 : -0.5) * l.thickness_mm);
  VisibilityAnalyzer an(m, cfg);
  EXPECT_FALSE(an.revoluteApplies(m.linkIndex("index_middle")));  // the joint line left the planes
  int violations = 0, skipped = 0;
  for (int i = 0; i < 80; ++i) {
    HandState s = test::randomState(m, rng);
    if (i % 2) s.camera_R_palm = Eigen::Quaterniond::UnitRandom();
    const Pose pose = forwardKinematics(m, s);
    const VisibilityOrder v = an.compute(cam, s, Eigen::VectorXd(), &pose);
    const auto r = test::rasterTemplates(m, cam, pose, 0.05, 1, &cfg.plane_z_mm);
    const auto bad = test::orderViolations(v, r, 1, &skipped);
    EXPECT_TRUE(bad.empty()) << "pose " << i << ": " << names(m, bad);
    violations += static_cast<int>(bad.size());
  }
  std::cout << "full-hand, planes on the skin: 80 random poses, " << violations
            << " order violations, " << skipped
            << " occluding pairs skipped as flagged ambiguous\n";
  cfg.plane_z_mm.resize(3);
  EXPECT_THROW(VisibilityAnalyzer(m, cfg), InputError);
}

TEST(DepthRender, AnOrderThatIgnoresTheGraphIsCaught) {
  // The check can fail: reversing a correct order on overlapping poses is seen.
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  HandState s = stopPose(m, 30);
  for (const char* f : {"index", "middle", "ring", "pinky"})
    s.joints_rad[m.jointIndex(std::string(f) + "_mcp")] = 70 * kDeg;
  VisibilityOrder v = computeVisibility(m, cam, s, Eigen::VectorXd());
  std::reverse(v.order.begin(), v.order.end());
  const auto r = test::rasterTemplates(m, cam, forwardKinematics(m, s));
  EXPECT_FALSE(test::orderViolations(v, r, 1).empty());
}

// ---------------------------------------------------------------------------
// The ground-truth scenarios

namespace {

// Checks every `step`-th frame: (1) against the template depth render, no
// violation at all; (2) against the ground-truth renderer's depth (its 3D
// solids), every pair whose occluder hides at least 1% of the other link's
// pixels (the renderer's own occluded_by threshold) is in order, unless the pair
// is flagged ambiguous, the two links share a joint (their solids overlap at
// the knuckle, so they hide each other both ways), or the two templates do not
// overlap at all (thick solids can touch where the flat templates do not; the
// order of templates that never overlap cannot change the composite).
void checkScenario(const std::string& name, int step, int* frames_flagged, int* frames) {
  const SyntheticSequence seq(name, cv::Size(240, 180), 1, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  const Camera cam = seq.camera();
  VisibilitySequence vs(m);
  HandState prev;
  int solid_disagreements = 0, solid_checked = 0, solid_only = 0;
  *frames_flagged = *frames = 0;
  for (int i = 0; i < seq.numFrames(); ++i) {
    const ScenarioFrame f = seq.frame(i);
    const Eigen::VectorXd vel = i ? stateDifference(m, prev, f.state) : Eigen::VectorXd();
    prev = f.state;
    const VisibilityOrder& v = vs.update(cam, f.state, vel);
    if (i % step) continue;
    ++*frames;
    *frames_flagged += !v.ambiguities.empty();
    const Pose pose = forwardKinematics(m, f.state);
    const auto tr = test::rasterTemplates(m, cam, pose);
    const auto bad = test::orderViolations(v, tr, 1);
    EXPECT_TRUE(bad.empty()) << name << " frame " << i << ": " << names(m, bad);
    const RenderResult rr = seq.renderer().render(f.state, f.light, 1);
    const std::vector<int> pos = v.positions();
    for (int j = 0; j < v.num_links; ++j)
      for (int k = 0; k < v.num_links; ++k) {
        const int px = rr.occluder_px[j][k];  // k is the nearest surface on px pixels of j
        if (j == k || px == 0 || px < 0.01 * rr.covered_px[j]) continue;
        ++solid_checked;
        if (pos[k] < pos[j]) continue;
        const bool joint = m.links[j].parent == k || m.links[k].parent == j;
        if (joint || v.relationOf(j, k) == Relation::Ambiguous) continue;
        if (tr.at(j, k) + tr.at(k, j) == 0) {
          ++solid_only;
          continue;
        }
        ++solid_disagreements;
        ADD_FAILURE() << name << " frame " << i << ": the renderer shows " << m.links[k].name
                      << " hiding " << px << " px of " << m.links[j].name
                      << " but the order has it after";
      }
  }
  EXPECT_GT(solid_checked, 0);
  std::cout
      << name << ": " << *frames << " frames checked, " << *frames_flagged << " flagged ambiguous, "
      << solid_checked << " occluding pairs in the ground-truth render, " << solid_only
      << " out of order where only the solids overlap, " << solid_disagreements
      << " disagreements where the templates overlap (outside ambiguities and shared joints)\n";
}

}  // namespace

TEST(Scenarios, FullHandOrderAgreesWithTheRenders) {
  int flagged = 0, frames = 0;
  checkScenario("full-hand", 3, &flagged, &frames);
  EXPECT_GT(frames, 50);
}

TEST(Scenarios, StopGestureIsFlaggedAmbiguousAndOtherwiseAgrees) {
  int flagged = 0, frames = 0;
  checkScenario("stop-gesture", 3, &flagged, &frames);
  EXPECT_EQ(flagged, frames);  // the report's ambiguity case, every frame
}

// ---------------------------------------------------------------------------
// Occlusion events and the tracker hook

TEST(Events, ThumbCrossingProducesEventsThatNameTheLinks) {
  const SyntheticSequence seq("full-hand", cv::Size(240, 180), 1, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  VisibilitySequence vs(m);
  HandState prev;
  int events = 0, thumb_events = 0;
  for (int i = 0; i < seq.numFrames(); ++i) {
    const ScenarioFrame f = seq.frame(i);
    vs.update(seq.camera(), f.state, i ? stateDifference(m, prev, f.state) : Eigen::VectorXd());
    prev = f.state;
    const OcclusionEvent& e = vs.lastEvent();
    if (!e.order_changed) continue;
    ++events;
    // Free pairs keep last frame's order: a change always comes from the graph.
    EXPECT_FALSE(e.swapped.empty() && e.edges_added.empty() && e.ambiguities_added.empty())
        << e.description;
    EXPECT_EQ(e.description.rfind("occlusion event:", 0), 0u) << e.description;
    thumb_events += e.description.find("thumb") != std::string::npos;
  }
  EXPECT_GT(events, 3);
  EXPECT_GT(thumb_events, 0);
  // The same state twice: nothing happens.
  const HandState s = seq.frame(10).state;
  vs.update(seq.camera(), s, Eigen::VectorXd());
  vs.update(seq.camera(), s, Eigen::VectorXd());
  EXPECT_FALSE(vs.lastEvent().happened());
  EXPECT_TRUE(vs.lastEvent().description.empty());
}

TEST(Events, OrderFunctionForTheTracker) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  auto fn = makeVisibilityOrderFn(m);
  const HandState s = stopPose(m, 20);
  const std::vector<int> order = fn(m, cam, s, Eigen::VectorXd::Zero(m.numDofs()));
  ASSERT_EQ(order.size(), m.links.size());
  std::vector<int> sorted = order;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < static_cast<int>(sorted.size()); ++i) EXPECT_EQ(sorted[i], i);
  EXPECT_EQ(fn(m, cam, s, Eigen::VectorXd::Zero(m.numDofs())), order);  // stable
}

TEST(Events, ChosenAlternativeBecomesTheTieBreak) {
  // The ambiguity policy: the tracker keeps an alternative order; the next
  // frame at the same state keeps it too (the swapped pair is free).
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilitySequence vs(m);
  const HandState s = stopPose(m, 10);
  const VisibilityOrder first = vs.update(cam, s, Eigen::VectorXd());
  std::optional<std::vector<int>> alt;
  for (const auto& a : first.ambiguities)
    if ((alt = alternativeOrder(first, a.a, a.b))) break;
  ASSERT_TRUE(alt.has_value());
  vs.choose(*alt);
  EXPECT_EQ(vs.update(cam, s, Eigen::VectorXd()).order, *alt);
  EXPECT_THROW(vs.choose({0, 1}), InputError);
}

// ---------------------------------------------------------------------------
// Bad input

TEST(BadInput, ClearErrors) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 320, 240);
  VisibilityAnalyzer an(m);
  try {
    an.compute(cam, HandState::rest(m), Eigen::VectorXd::Zero(5));
    FAIL() << "no error for a short velocity";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("velocity has 5 entries"), std::string::npos) << e.what();
  }
  HandState nan = HandState::rest(m);
  nan.joints_rad[0] = std::nan("");
  EXPECT_THROW(an.compute(cam, nan, Eigen::VectorXd()), InputError);
  VisibilityConfig bad;
  bad.joint_bound_rad = -1;
  try {
    VisibilityAnalyzer x(m, bad);
    FAIL() << "no error for a negative bound";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("joint_bound_rad"), std::string::npos) << e.what();
  }
}

TEST(Cli, MetagraphDrawsRegionsAndRejectsBadLinks) {
  const std::string out = testing::TempDir() + "/meta_test.png";
  std::filesystem::remove(out);
  std::string text;
  ASSERT_EQ(test::run(test::bin() + " metagraph --model " + test::data("models/two-link.yaml") +
                          " --links link1,link2 --grid 90 --out " + out,
                      &text),
            0)
      << text;
  EXPECT_TRUE(std::filesystem::exists(out));
  const size_t at = text.find(" regions");
  ASSERT_NE(at, std::string::npos) << text;
  const int regions = std::stoi(text.substr(text.rfind(' ', at - 1) + 1));
  EXPECT_GE(regions, 3) << text;  // at least the three kinds of Fig. 12
  EXPECT_EQ(test::run(test::bin() + " metagraph --model " + test::data("models/two-link.yaml") +
                          " --links link1 --out " + out,
                      &text),
            2);
  EXPECT_NE(text.find("--links: expected two link names"), std::string::npos) << text;
  EXPECT_EQ(test::run(test::bin() + " metagraph --model " + test::data("models/two-link.yaml") +
                          " --links link1,elbow --out " + out,
                      &text),
            2);
  EXPECT_NE(text.find("no link 'elbow'"), std::string::npos) << text;
}
