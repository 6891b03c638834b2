// Model files: the shipped models' structure, mirroring, and bad input that
// must name the file, the field and what is wrong.
#include <fstream>

#include <gtest/gtest.h>

#include "core/error.hpp"
#include "core/kinematics.hpp"
#include "core/model.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;

TEST(Model, FullHandHas16BodiesAnd28Numbers) {
  HandModel m = loadModel(test::data("models/full-hand.yaml"));
  EXPECT_EQ(m.links.size(), 16u);
  EXPECT_EQ(m.joints.size(), 21u);  // 4 x 4 fingers + 5 thumb
  EXPECT_EQ(stateNames(m).size(), 28u);
  EXPECT_EQ(m.numDofs(), 27);
  EXPECT_EQ(m.keypointNames(), keypointConvention());
  for (const auto& l : m.links) EXPECT_GE(l.boundary.size(), 3u) << l.name;
}

TEST(Model, TwoFingerIsTheReportsNineDofModel) {
  HandModel m = loadModel(test::data("models/two-finger.yaml"));
  EXPECT_EQ(m.numDofs(), 9);
  EXPECT_FALSE(m.palm_rotation_free);
  EXPECT_EQ(m.links.size(), 7u);
  EXPECT_EQ(m.keypointNames().size(), 9u);
}

TEST(Model, MirrorIsTheReflectedHand) {
  HandModel r = loadModel(test::data("models/full-hand.yaml"));
  HandModel l = r.mirrored();
  EXPECT_EQ(l.side, Side::Left);
  std::mt19937 rng(5);
  HandState s = test::randomState(r, rng);
  s.camera_R_palm = Eigen::Quaterniond::Identity();
  s.camera_t_palm_mm = Eigen::Vector3d(0, 0, 400);
  Pose pr = forwardKinematics(r, s), pl = forwardKinematics(l, s);
  auto kr = keypoints3d(r, pr), kl = keypoints3d(l, pl);
  for (size_t i = 0; i < kr.size(); ++i) {
    EXPECT_NEAR(kl[i].x(), -kr[i].x(), 1e-9);
    EXPECT_NEAR(kl[i].y(), kr[i].y(), 1e-9);
    EXPECT_NEAR(kl[i].z(), kr[i].z(), 1e-9);
  }
  EXPECT_EQ(l.mirrored().side, Side::Right);
}

namespace {

const char* kGood = R"(name: t
links:
  - name: palm
    length: 80
    width: [60, 70]
  - name: f1
    parent: palm
    anchor: [0, 80, 0]
    joints:
      - {name: f1_mcp, axis: [1, 0, 0], min_deg: 0, max_deg: 90}
    length: 40
    width: [18, 16]
)";

std::string parseError(const std::string& text) {
  try {
    parseModel(text, "m.yaml");
  } catch (const InputError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no error for:\n" << text;
  return "";
}

std::string replace(std::string s, const std::string& a, const std::string& b) {
  auto p = s.find(a);
  EXPECT_NE(p, std::string::npos) << a;
  return s.replace(p, a.size(), b);
}

}  // namespace

TEST(Model, MinimalModelParsesWithoutHeader) {
  HandModel m = parseModel(kGood, "m.yaml");
  EXPECT_EQ(m.links.size(), 2u);
  EXPECT_EQ(m.numDofs(), 7);
}

TEST(Model, TemplatePlaneKindParsesAndBadOnesAreNamed) {
  HandModel m = parseModel(kGood, "m.yaml");
  EXPECT_EQ(m.links[1].template_plane, TemplatePlane::Plane);
  m = parseModel(replace(kGood, "    length: 40\n", "    length: 40\n    template: axial\n"), "m.yaml");
  EXPECT_EQ(m.links[1].template_plane, TemplatePlane::Axial);
  std::string e = parseError(replace(kGood, "    length: 40\n", "    length: 40\n    template: round\n"));
  EXPECT_NE(e.find("link 'f1'.template: 'round' is not one of plane, axial"), std::string::npos) << e;
  // The shipped hands use axial templates on every finger and thumb link.
  HandModel full = loadModel(test::data("models/full-hand.yaml"));
  for (size_t l = 1; l < full.links.size(); ++l)
    EXPECT_EQ(full.links[l].template_plane, TemplatePlane::Axial) << full.links[l].name;
  EXPECT_EQ(full.links[0].template_plane, TemplatePlane::Plane);
  // template_tilt: axial templates only, within [0, 0.95].
  m = parseModel(replace(kGood, "    length: 40\n", "    length: 40\n    template: axial\n    template_tilt: 0.5\n"), "m.yaml");
  EXPECT_DOUBLE_EQ(m.links[1].template_tilt, 0.5);
  e = parseError(replace(kGood, "    length: 40\n", "    length: 40\n    template_tilt: 0.5\n"));
  EXPECT_NE(e.find("link 'f1'.template_tilt: only an axial template"), std::string::npos) << e;
  e = parseError(replace(kGood, "    length: 40\n", "    length: 40\n    template: axial\n    template_tilt: 1.5\n"));
  EXPECT_NE(e.find("link 'f1'.template_tilt: must lie in [0, 0.95]"), std::string::npos) << e;
  for (size_t l = 1; l < full.links.size(); ++l) EXPECT_GT(full.links[l].template_tilt, 0) << full.links[l].name;
}

TEST(Model, BadInputNamesFileFieldAndProblem) {
  std::string e = parseError(replace(kGood, "parent: palm", "parent: hand"));
  EXPECT_NE(e.find("m.yaml: link 'f1': parent: unknown link 'hand'"), std::string::npos) << e;
  e = parseError(replace(kGood, "min_deg: 0, max_deg: 90", "min_deg: 50, max_deg: 10"));
  EXPECT_NE(e.find("joint 'f1_mcp': min_deg"), std::string::npos) << e;
  EXPECT_NE(e.find("greater than max_deg"), std::string::npos) << e;
  e = parseError(replace(kGood, "width: [18, 16]", "width: [18, 16"));
  EXPECT_NE(e.find("m.yaml: line"), std::string::npos) << e;
  EXPECT_NE(e.find("YAML syntax error"), std::string::npos) << e;
  e = parseError(replace(kGood, "    length: 40\n", ""));
  EXPECT_NE(e.find("link 'f1'.length: missing"), std::string::npos) << e;
  e = parseError(replace(kGood, "axis: [1, 0, 0]", "axis: [1, 0]"));
  EXPECT_NE(e.find("axis: expected 3 numbers"), std::string::npos) << e;
  e = parseError("name: x\n");
  EXPECT_NE(e.find("links: missing"), std::string::npos) << e;
  try {
    loadModel("/no/such/model.yaml");
    ADD_FAILURE();
  } catch (const InputError& err) {
    EXPECT_NE(std::string(err.what()).find("/no/such/model.yaml: cannot open file"), std::string::npos);
  }
}

TEST(Model, StateWithUnknownDofIsRejected) {
  HandModel m = loadModel(test::data("models/full-hand.yaml"));
  try {
    stateFromNamed(m, {{"index_mcp", 0.2}, {"index_knuckle", 0.1}}, HandState::rest(m), "init.json");
    ADD_FAILURE();
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("init.json: state.index_knuckle: unknown DOF name"), std::string::npos)
        << e.what();
  }
}

TEST(Model, CouplingsParseAndBadOnesAreNamed) {
  HandModel full = loadModel(test::data("models/full-hand.yaml"));
  ASSERT_EQ(full.couplings.size(), 4u);
  EXPECT_EQ(full.joints[full.couplings[0].joint].name, "index_dip");
  EXPECT_EQ(full.joints[full.couplings[0].follows].name, "index_pip");
  EXPECT_NEAR(full.couplings[0].ratio, 0.67, 1e-12);
  EXPECT_NEAR(full.couplings[0].sigma_rad, 15 * M_PI / 180, 1e-12);
  EXPECT_EQ(full.mirrored().couplings.size(), 4u);
  const std::string two = kGood + std::string(R"(
  - name: f2
    parent: f1
    anchor: [0, 40, 0]
    joints:
      - {name: f2_pip, axis: [1, 0, 0], min_deg: 0, max_deg: 90}
    length: 30
    width: [16, 14]
couplings:
  - {joint: f2_pip, follows: f1_mcp, ratio: 0.5, sigma_deg: 10}
)");
  EXPECT_EQ(parseModel(two, "m.yaml").couplings.size(), 1u);
  std::string e = parseError(replace(two, "joint: f2_pip,", "joint: f9,"));
  EXPECT_NE(e.find("m.yaml: couplings[0].joint: no joint named 'f9'"), std::string::npos) << e;
  e = parseError(replace(two, "follows: f1_mcp", "follows: f2_pip"));
  EXPECT_NE(e.find("cannot follow itself"), std::string::npos) << e;
  e = parseError(replace(two, "sigma_deg: 10", "sigma_deg: -1"));
  EXPECT_NE(e.find("couplings[0].sigma_deg: expected a positive angle"), std::string::npos) << e;
  e = parseError(replace(two, ", ratio: 0.5", ""));
  EXPECT_NE(e.find("couplings[0].ratio"), std::string::npos) << e;
}
