// The ground-truth renderer and scenarios: coverage against a hand calculation,
// depth order, truth visibility against a brute-force count, keypoint
// visibility, texture that moves with the link, determinism, the seed-curl
// fingertip speed, scenario limits and framing, and the synth command.
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/camera.hpp"
#include "core/capture_templates.hpp"
#include "core/draw.hpp"
#include "core/kinematics.hpp"
#include "core/record.hpp"
#include "core/synth/render.hpp"
#include "core/synth/scenarios.hpp"
#include "core/warp.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;
namespace fs = std::filesystem;

namespace {

// A palm with one finger "f" (a leaf: a cylinder of radius 10 from v = 0 to 30
// ending in a hemisphere, 40 mm long) and a second finger "g" that can be put
// in front of or behind it.
HandModel twoRodModel() {
  return parseModel(R"(
name: rods
links:
  - {name: palm, length: 40, width: [40, 40], thickness: 10}
  - {name: f, parent: palm, anchor: [0, 0, 40], length: 40, width: [20, 20], thickness: 20,
     joints: [{name: f_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 90}]}
  - {name: g, parent: palm, anchor: [-20, 20, -40], rest_rpy_deg: [0, 0, -90], length: 40, width: [16, 16],
     thickness: 16, joints: [{name: g_flex, axis: [1, 0, 0], min_deg: -90, max_deg: 90}]}
)",
                    "rods.yaml");
}

RenderSettings flatSettings(const HandModel& m) {
  RenderSettings st;
  st.noise_sigma = 0;
  st.background.kind = BackgroundKind::Flat;
  st.background.flat_bgr = cv::Vec3f(0, 0, 0);
  st.flat_link_bgr.assign(m.links.size(), cv::Vec3f(1, 1, 1));
  return st;
}

Lighting unlit() {  // albedo only: the image is the coverage
  Lighting l;
  l.ambient = 1;
  l.intensity = 0;
  return l;
}

std::vector<bool> only(const HandModel& m, std::initializer_list<const char*> names) {
  std::vector<bool> mask(m.links.size(), false);
  for (const char* n : names) mask[m.linkIndex(n)] = true;
  return mask;
}

int countLabel(const cv::Mat& labels, int l) { return cv::countNonZero(labels == l); }

double correlation(const cv::Mat& a, const cv::Mat& b) {
  cv::Mat fa, fb;
  a.convertTo(fa, CV_64F);
  b.convertTo(fb, CV_64F);
  fa -= cv::mean(fa)[0];
  fb -= cv::mean(fb)[0];
  return fa.dot(fb) / std::sqrt(fa.dot(fa) * fb.dot(fb));
}

std::string textOf(const std::string& path) {
  std::ifstream f(path);
  return std::string((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

cv::Mat logOf(const cv::Mat& bgr) {
  cv::Mat g, b, l;
  cv::cvtColor(bgr, g, cv::COLOR_BGR2GRAY);
  g.convertTo(g, CV_32F);
  cv::GaussianBlur(g, b, cv::Size(13, 13), 2.0);
  cv::Laplacian(b, l, CV_32F);
  return l;
}

}  // namespace

// A rod perpendicular to the optical axis, seen through a long lens (nearly
// orthographic): its silhouette is a 30 x 20 mm rectangle plus a half disc of
// radius 10, at 4 px/mm: (30 * 20 + pi 10^2 / 2) * 16 = 12113 px.
TEST(Render, SingleLinkCoversTheHandComputedArea) {
  const HandModel m = twoRodModel();
  Camera cam;
  cam.fx = cam.fy = 20000;
  cam.width = 640;
  cam.height = 480;
  cam.cx = 319.5;
  cam.cy = 239.5;
  RenderSettings st = flatSettings(m);
  st.link_mask = only(m, {"f"});
  HandRenderer r(m, cam, st);
  HandState s = HandState::rest(m);
  // Palm y along camera x, palm z along the optical axis; the rod's axis runs
  // from camera (-20, 0, 5000) to (20, 0, 5000).
  Eigen::Matrix3d R;
  R << 0, 1, 0, -1, 0, 0, 0, 0, 1;
  s.camera_R_palm = Eigen::Quaterniond(R);
  s.camera_t_palm_mm = Eigen::Vector3d(-20, 0, 5000 - 40);
  const RenderResult out = r.render(s, unlit(), 0);
  const double expect = (30 * 20 + M_PI * 100 / 2) * 16;
  const int fi = m.linkIndex("f");
  // Pixel centres inside the solid (labels) and anti-aliased coverage (image).
  EXPECT_NEAR(countLabel(out.labels, fi), expect, 0.01 * expect);
  cv::Mat gray;
  cv::cvtColor(out.image, gray, cv::COLOR_BGR2GRAY);
  EXPECT_NEAR(cv::sum(gray)[0] / 255.0, expect, 0.004 * expect);
  EXPECT_EQ(out.covered_px[fi], countLabel(out.labels, fi));
  // Extents: rows 239.5 +- 40, columns from 239.5 (x = -20 mm) to 399.5 (x = +20 mm).
  cv::Rect box = cv::boundingRect(out.labels == fi);
  EXPECT_NEAR(box.y + box.height / 2.0, 240, 1.0);
  EXPECT_NEAR(box.height, 80, 1.0);
  EXPECT_NEAR(box.x, 240, 1.0);
  EXPECT_NEAR(box.x + box.width, 400, 1.0);
  // True depth on the axis line: the near surface of the rod, 10 mm in front.
  EXPECT_NEAR(out.depth.at<float>(240, 300), 5000 - 10, 0.05);
  EXPECT_EQ(out.depth.at<float>(10, 10), 0.0f);
  EXPECT_EQ(out.labels.at<int>(10, 10), -1);
}

// Two rods crossing in the image at different depths: the nearer one's label,
// depth and colour win, whichever is rendered first.
TEST(Render, WhereLinksOverlapTheNearerWins) {
  const HandModel m = twoRodModel();
  const Camera cam = Camera::fromFov(60, 640, 480);
  RenderSettings st = flatSettings(m);
  st.link_mask = only(m, {"f", "g"});
  st.flat_link_bgr[m.linkIndex("f")] = cv::Vec3f(0, 0, 1);  // red
  st.flat_link_bgr[m.linkIndex("g")] = cv::Vec3f(0, 1, 0);  // green
  HandRenderer r(m, cam, st);
  const int fi = m.linkIndex("f"), gi = m.linkIndex("g");
  for (int flip = 0; flip < 2; ++flip) {
    HandState s = HandState::rest(m);
    // Palm z along the optical axis (flip: against it), so f (palm z = +40) is
    // behind g (palm z = -40), or in front of it.
    s.camera_R_palm =
        Eigen::Quaterniond(Eigen::AngleAxisd(flip ? M_PI : 0, Eigen::Vector3d::UnitY()));
    s.camera_t_palm_mm = Eigen::Vector3d(0, -20, 400);
    const RenderResult out = r.render(s, unlit(), 0);
    // f runs along palm y from (0, 0, +-40); g along palm x at y = 20: they
    // cross at palm (0, 20), camera (0, 0, 400 +- 40) for f, (0, 0, 400 -+ 40) for g.
    const Eigen::Vector2d c = cam.project(Eigen::Vector3d(0, 0, 400));
    const int x = static_cast<int>(std::lround(c.x())), y = static_cast<int>(std::lround(c.y()));
    const int near_link = flip ? fi : gi;
    const double near_z = 400 - 40 - (flip ? 10 : 8);  // minus the radius
    EXPECT_EQ(out.labels.at<int>(y, x), near_link) << "flip " << flip;
    EXPECT_NEAR(out.depth.at<float>(y, x), near_z, 0.5);
    const cv::Vec3b px = out.image.at<cv::Vec3b>(y, x);
    EXPECT_EQ(px, flip ? cv::Vec3b(0, 0, 255) : cv::Vec3b(0, 255, 0)) << "flip " << flip;
    // The far link is hidden there, and says so.
    const int far_link = flip ? gi : fi;
    EXPECT_LT(out.links[far_link].visible, 1.0);
    ASSERT_FALSE(out.links[far_link].occluded_by.empty());
    EXPECT_EQ(out.links[far_link].occluded_by[0], m.links[near_link].name);
    EXPECT_TRUE(out.links[near_link].occluded_by.empty());
    EXPECT_EQ(out.visibility_order[0], m.links[near_link].name);
  }
}

// The truth's visible fractions and occluders against a brute-force count:
// every link rendered alone, compared pixel by pixel with the full label map.
TEST(Render, VisibleFractionsMatchABruteForceCountFromLabelRenders) {
  for (const auto& [scenario, frame] :
       {std::pair<const char*, int>{"full-hand", 200}, {"seed-curl", 79}}) {
    SyntheticSequence seq(scenario, cv::Size(640, 480), 3, test::data(""));
    const ScenarioFrame f = seq.frame(frame);
    const HandModel& m = seq.model();
    const RenderResult full = seq.renderer().render(f.state, f.light, 0);
    const RenderedFrame rf = seq.render(frame);
    ASSERT_EQ(cv::norm(rf.labels != full.labels, cv::NORM_L1), 0);
    int hidden_links = 0;
    for (size_t j = 0; j < m.links.size(); ++j) {
      RenderSettings st = seq.renderer().settings();
      st.background.kind = BackgroundKind::Flat;  // labels come from the pixel-centre rays
      st.supersample = 1;                         // and depend on neither
      st.link_mask.assign(m.links.size(), false);
      st.link_mask[j] = true;
      const HandRenderer alone_r(m, seq.camera(), st);
      const cv::Mat alone = alone_r.render(f.state, f.light, 0).labels;
      const int covered = countLabel(alone, static_cast<int>(j));
      const int visible =
          cv::countNonZero((full.labels == static_cast<int>(j)) & (alone == static_cast<int>(j)));
      ASSERT_GT(covered, 0) << m.links[j].name;
      EXPECT_EQ(covered, full.covered_px[j]) << m.links[j].name;
      EXPECT_EQ(visible, countLabel(full.labels, static_cast<int>(j))) << m.links[j].name;
      const LinkVisibility& lv = rf.truth.links[j].second;
      EXPECT_EQ(rf.truth.links[j].first, m.links[j].name);
      EXPECT_DOUBLE_EQ(lv.visible, static_cast<double>(visible) / covered) << m.links[j].name;
      // Occluders: links nearest where j's solid is hidden, above 1% of its area.
      std::vector<std::string> expect;
      std::vector<std::pair<int, int>> counts;
      for (size_t k = 0; k < m.links.size(); ++k) {
        if (k == j) continue;
        const int n =
            cv::countNonZero((alone == static_cast<int>(j)) & (full.labels == static_cast<int>(k)));
        if (n > 0.01 * covered) counts.emplace_back(-n, static_cast<int>(k));
      }
      std::sort(counts.begin(), counts.end());
      for (const auto& [n, k] : counts) expect.push_back(m.links[k].name);
      EXPECT_EQ(lv.occluded_by, expect) << scenario << " " << m.links[j].name;
      if (lv.visible < 0.5) ++hidden_links;
    }
    EXPECT_GT(hidden_links, 0) << scenario << ": the test pose should have real occlusion";
  }
}

// seed-curl is the report's experiment: "all of the phalanges of the middle
// finger are partially occluded during some portion of the motion sequence" by
// the curling index; by the end it hides the middle finger's proximal phalanx.
TEST(Render, SeedCurlIndexPassesInFrontOfTheMiddleFinger) {
  SyntheticSequence seq("seed-curl", cv::Size(640, 480), 1, test::data(""));
  auto kpVis = [](const FrameRecord& r, const std::string& n) {
    for (const auto& [k, v] : r.keypoints_visible)
      if (k == n) return v;
    ADD_FAILURE() << "no keypoint " << n;
    return false;
  };
  auto link = [](const FrameRecord& r, const std::string& n) {
    for (const auto& [k, v] : r.links)
      if (k == n) return v;
    ADD_FAILURE() << "no link " << n;
    return LinkVisibility{};
  };
  auto byIndex = [](const LinkVisibility& v) {
    return std::any_of(v.occluded_by.begin(), v.occluded_by.end(),
                       [](const std::string& s) { return s.rfind("index_", 0) == 0; });
  };
  const FrameRecord first = seq.render(0).truth;
  for (const auto& [k, v] : first.keypoints_visible) EXPECT_TRUE(v) << k << " at frame 0";
  for (const char* n : {"middle_proximal", "middle_middle", "middle_distal"})
    EXPECT_FALSE(byIndex(link(first, n))) << n;
  std::map<std::string, bool> hidden_by_index;
  for (int i = 0; i < seq.numFrames(); i += 6) {
    const FrameRecord r = seq.render(i).truth;
    for (const char* n : {"middle_proximal", "middle_middle", "middle_distal"})
      if (byIndex(link(r, n))) hidden_by_index[n] = true;
  }
  for (const char* n : {"middle_proximal", "middle_middle", "middle_distal"})
    EXPECT_TRUE(hidden_by_index[n]) << n;
  const FrameRecord last = seq.render(seq.numFrames() - 1).truth;
  EXPECT_LT(link(last, "middle_proximal").visible, 0.1);
  EXPECT_TRUE(byIndex(link(last, "middle_proximal")));
  EXPECT_FALSE(kpVis(last, "middle_finger_pip"));
  EXPECT_TRUE(kpVis(last, "index_finger_tip"));
  EXPECT_EQ(last.visibility_order.front(), "index_distal");
}

// "About 3 px per frame" (the report's experiment, Sec. 6), with everything but the index still.
TEST(Render, SeedCurlFingertipMovesAboutThreePixelsPerFrame) {
  SyntheticSequence seq("seed-curl", cv::Size(640, 480), 1, test::data(""));
  ASSERT_EQ(seq.numFrames(), 80);
  const HandModel& m = seq.model();
  const auto [tl, tp] = m.keypoint("index_finger_tip");
  const HandState s0 = seq.frame(0).state;
  double sum = 0, mx = 0;
  Eigen::Vector2d prev;
  for (int i = 0; i < seq.numFrames(); ++i) {
    const HandState s = seq.frame(i).state;
    const Eigen::Vector2d w = seq.camera().project(forwardKinematics(m, s).camera_T_link[tl] * tp);
    if (i > 0) {
      sum += (w - prev).norm();
      mx = std::max(mx, (w - prev).norm());
    }
    prev = w;
    EXPECT_TRUE(s.camera_t_palm_mm.isApprox(s0.camera_t_palm_mm)) << i;
    EXPECT_TRUE(s.camera_R_palm.isApprox(s0.camera_R_palm)) << i;
    for (size_t j = 0; j < m.joints.size(); ++j)
      if (m.joints[j].name.rfind("index_", 0) != 0) {
        EXPECT_EQ(s.joints_rad[j], s0.joints_rad[j]) << m.joints[j].name;
      }
  }
  const double mean = sum / (seq.numFrames() - 1);
  EXPECT_GT(mean, 2.5);
  EXPECT_LT(mean, 3.5);
  EXPECT_LT(mx, 6.0);
}

// Every scenario: joints inside their limits, the hand well inside the image.
TEST(Render, ScenariosStayInsideLimitsAndImage) {
  for (const auto& info : scenarios()) {
    SyntheticSequence seq(info.name, cv::Size(640, 480), 1, test::data(""));
    const HandModel& m = seq.model();
    EXPECT_GE(seq.numFrames(), info.name == "seed-curl" ? 80 : 90) << info.name;
    if (info.name == "full-hand") {
      EXPECT_GE(seq.numFrames(), 150);
    }
    for (int i = 0; i < seq.numFrames(); ++i) {
      const ScenarioFrame f = seq.frame(i);
      for (size_t j = 0; j < m.joints.size(); ++j) {
        EXPECT_GE(f.state.joints_rad[j], m.joints[j].min_rad)
            << info.name << " " << i << " " << m.joints[j].name;
        EXPECT_LE(f.state.joints_rad[j], m.joints[j].max_rad)
            << info.name << " " << i << " " << m.joints[j].name;
      }
      for (const auto& k : keypoints3d(m, forwardKinematics(m, f.state))) {
        const Eigen::Vector2d w = seq.camera().project(k);
        EXPECT_TRUE(w.x() > 40 && w.y() > 40 && w.x() < 600 && w.y() < 440)
            << info.name << " frame " << i << ": " << w.transpose();
      }
    }
    // The hand's solids (not just the keypoints) stay off the border.
    for (int i : {0, seq.numFrames() / 2, seq.numFrames() - 1}) {
      const cv::Mat lab = seq.render(i).labels;
      const cv::Rect box = cv::boundingRect(lab >= 0);
      EXPECT_GT(box.area(), 2000) << info.name << " " << i;
      EXPECT_TRUE(box.x > 10 && box.y > 10 && box.x + box.width < 630 && box.y + box.height < 470)
          << info.name << " frame " << i << " box " << box;
    }
  }
}

TEST(Render, DeterministicForASeed) {
  SyntheticSequence a("clutter", cv::Size(320, 240), 7, test::data(""));
  SyntheticSequence b("clutter", cv::Size(320, 240), 7, test::data(""));
  SyntheticSequence c("clutter", cv::Size(320, 240), 8, test::data(""));
  const RenderedFrame fa = a.render(100), fb = b.render(100), fa2 = a.render(100),
                      fc = c.render(100);
  EXPECT_EQ(cv::norm(fa.image, fb.image, cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(fa.image, fa2.image, cv::NORM_INF), 0);
  EXPECT_EQ(toJsonLine(fa.truth), toJsonLine(fb.truth));
  // Another seed: another background and noise, the same truth.
  EXPECT_GT(cv::norm(fa.image, fc.image, cv::NORM_L1) / fa.image.total(), 5.0);
  EXPECT_EQ(toJsonLine(fa.truth), toJsonLine(fc.truth));
  EXPECT_EQ(cv::norm(fa.labels != fc.labels, cv::NORM_L1), 0);
  // Sensor noise differs from frame to frame (not a fixed pattern).
  const cv::Mat n1 = a.render(5).image, n2 = a.render(6).image;
  EXPECT_GT(cv::norm(n1(cv::Rect(0, 0, 40, 40)), n2(cv::Rect(0, 0, 40, 40)), cv::NORM_L1), 0);
}

// Another person's hand (SynthLook::person, the substitute for hands rendered
// by others): the same joints, other bones, widths and palm; the same N gives
// the same hand; the truth of a sequence is that hand's.
TEST(Render, APersonIsAnotherHandOnTheSameJoints) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const HandModel same = personModel(m, 0);
  for (size_t i = 0; i < m.links.size(); ++i) EXPECT_EQ(same.links[i].length_mm, m.links[i].length_mm);
  const HandModel p1 = personModel(m, 1), again = personModel(m, 1), p2 = personModel(m, 2);
  ASSERT_EQ(p1.links.size(), m.links.size());
  ASSERT_EQ(p1.numDofs(), m.numDofs());
  EXPECT_EQ(p1.keypointNames(), m.keypointNames());
  double most = 0, differs = 0;
  for (size_t i = 0; i < m.links.size(); ++i) {
    EXPECT_EQ(p1.links[i].length_mm, again.links[i].length_mm) << m.links[i].name;
    differs = std::max(differs, std::abs(p1.links[i].length_mm - p2.links[i].length_mm));
    const double r = p1.links[i].length_mm / m.links[i].length_mm;
    most = std::max(most, std::abs(r - 1));
    EXPECT_GE(r, 0.92 * 0.93 * 0.97 - 1e-9) << m.links[i].name;
    EXPECT_LE(r, 1.08 * 1.07 * 1.03 + 1e-9) << m.links[i].name;
    // A fingertip stays at its bone's end; a child joint at its parent's end.
    for (size_t k = 0; k < m.links[i].keypoints.size(); ++k) {
      if (std::abs(m.links[i].keypoints[k].p_link.y() - m.links[i].length_mm) < 1e-9) {
        EXPECT_NEAR(p1.links[i].keypoints[k].p_link.y(), p1.links[i].length_mm, 1e-9) << m.links[i].name;
      }
    }
    const int parent = m.links[i].parent;
    if (parent > 0 && std::abs(m.links[i].anchor_mm.y() - m.links[static_cast<size_t>(parent)].length_mm) < 1e-9) {
      EXPECT_NEAR(p1.links[i].anchor_mm.y(), p1.links[static_cast<size_t>(parent)].length_mm, 1e-9) << m.links[i].name;
    }
  }
  EXPECT_GT(most, 0.03);
  EXPECT_GT(differs, 0.5);
  // At the same pose the keypoints move by millimetres, not centimetres.
  const HandState rest = HandState::rest(m);
  const auto a = keypoints3d(m, forwardKinematics(m, rest)), b = keypoints3d(p1, forwardKinematics(p1, rest));
  double mean = 0;
  for (size_t k = 0; k < a.size(); ++k) mean += (a[k] - b[k]).norm() / a.size();
  EXPECT_GT(mean, 2.0);
  EXPECT_LT(mean, 20.0);
  // The sequence renders that hand and its truth is that hand's, inside the image.
  SynthLook look;
  look.person = 1;
  SyntheticSequence seq("full-hand", cv::Size(320, 240), 1, test::data(""), look);
  EXPECT_EQ(seq.model().links[5].length_mm, p1.links[5].length_mm);
  const RenderedFrame f = seq.render(0);
  const Pose pose = forwardKinematics(p1, seq.frame(0).state);
  const auto [l, p] = p1.keypoint("index_finger_tip");
  EXPECT_LT((seq.camera().project(pose.camera_T_link[static_cast<size_t>(l)] * p) -
             *f.truth.keypoint2d("index_finger_tip")).norm(), 1e-6);
  for (const auto& info : scenarios())
    for (uint64_t n : {1, 2, 3}) {
      look.person = n;
      SyntheticSequence s(info.name, cv::Size(640, 480), 1, test::data(""), look);
      for (int i = 0; i < s.numFrames(); i += 5)
        for (const auto& k : keypoints3d(s.model(), forwardKinematics(s.model(), s.frame(i).state))) {
          const Eigen::Vector2d w = s.camera().project(k);
          EXPECT_TRUE(w.x() > 20 && w.y() > 20 && w.x() < 620 && w.y() < 460)
              << info.name << " person " << n << " frame " << i << ": " << w.transpose();
        }
    }
}

// --skin plain: the hand without its texture (a smooth hand), the same truth.
TEST(Render, PlainSkinIsASmoothHandWithTheSameTruth) {
  SynthLook plain;
  plain.plain_skin = true;
  SyntheticSequence a("full-hand", cv::Size(640, 480), 1, test::data("")),
      b("full-hand", cv::Size(640, 480), 1, test::data(""), plain);
  const RenderedFrame fa = a.render(0), fb = b.render(0);
  EXPECT_EQ(toJsonLine(fa.truth), toJsonLine(fb.truth));
  cv::Mat inner;  // the palm inside its outline, clear of the LoG's reach of its edges
  cv::erode(fa.labels == a.model().linkIndex("palm"), inner, cv::Mat::ones(15, 15, CV_8U));
  ASSERT_GT(cv::countNonZero(inner), 1000);
  cv::Scalar m1, sd_tex, m2, sd_plain;
  cv::meanStdDev(logOf(fa.image), m1, sd_tex, inner);
  cv::meanStdDev(logOf(fb.image), m2, sd_plain, inner);
  EXPECT_GT(sd_tex[0], 1.5 * sd_plain[0]) << sd_tex[0] << " against " << sd_plain[0];
}

// The skin texture is fixed to the surface: move the hand 12 px down the image
// and the LoG of the palm moves with it; without the texture the palm is nearly blank
// to the LoG.
TEST(Render, SkinTextureMovesWithTheLinkAndGivesTheLoGStructure) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 640, 480);
  RenderSettings st;
  st.noise_sigma = 0;
  st.background.kind = BackgroundKind::Flat;
  HandRenderer r(m, cam, st);
  HandState s = HandState::rest(m);
  s.camera_t_palm_mm = Eigen::Vector3d(0, 80, 420);
  HandState t = s;
  const double z_front = 420 - 13;  // the palm's front face
  t.camera_t_palm_mm.y() += 12 * z_front / cam.fy;
  Lighting flat;  // light along the optical axis: translation does not change the shading
  flat.to_light_camera = Eigen::Vector3d(0, 0, -1);
  flat.intensity = 0.5;  // and no channel saturates
  flat.ambient = 0.3;
  const cv::Mat a = logOf(r.render(s, flat, 0).image), b = logOf(r.render(t, flat, 0).image);
  // A patch of the palm on the little-finger side, clear of the thumb's edge.
  const Eigen::Vector2d c =
      cam.project(s.camera_R_palm * Eigen::Vector3d(-8, 58, 13) + s.camera_t_palm_mm);
  const cv::Rect pa(static_cast<int>(c.x()) - 20, static_cast<int>(c.y()) - 20, 40, 40);
  const cv::Rect pb = pa + cv::Point(0, 12);
  EXPECT_GT(correlation(a(pa), b(pb)), 0.9);
  EXPECT_LT(correlation(a(pa), b(pa)), 0.6);
  st.texture = false;
  HandRenderer plain(m, cam, st);
  const cv::Mat p = logOf(plain.render(s, flat, 0).image);
  cv::Scalar m1, sd_tex, m2, sd_plain;
  cv::meanStdDev(a(pa), m1, sd_tex);
  cv::meanStdDev(p(pa), m2, sd_plain);
  EXPECT_GT(sd_tex[0], 4 * sd_plain[0]);
}

TEST(Render, MotionBlurAveragesSubFramePosesAndKeepsTheTruth) {
  SyntheticSequence seq("fast", cv::Size(320, 240), 1, test::data(""));
  const ScenarioFrame f = seq.frame(40);
  ASSERT_EQ(f.blur_states.size(), 3u);
  const RenderResult blurred = seq.renderer().render(f.state, f.light, 0, f.blur_states);
  const RenderResult sharp = seq.renderer().render(f.state, f.light, 0);
  const RenderResult same = seq.renderer().render(f.state, f.light, 0, {f.state, f.state});
  EXPECT_EQ(cv::norm(blurred.labels != sharp.labels, cv::NORM_L1), 0);
  EXPECT_LE(cv::norm(same.image, sharp.image, cv::NORM_INF), 1);  // rounding only
  EXPECT_GT(cv::norm(blurred.image, sharp.image, cv::NORM_L1) / 255.0, 50);
}

TEST(Render, DistortedCameraPutsTheHandWhereProjectSays) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  Camera cam = Camera::fromFov(60, 320, 240);
  cam.k1 = -0.25;
  cam.k2 = 0.05;
  RenderSettings st;
  st.noise_sigma = 0;
  st.link_mask.assign(m.links.size(), false);
  st.link_mask[m.linkIndex("index_distal")] = true;
  HandRenderer r(m, cam, st);
  HandState s = HandState::rest(m);
  s.camera_t_palm_mm = Eigen::Vector3d(-90, 30, 380);  // off-centre, where distortion bites
  const RenderResult out = r.render(s, Lighting(), 0);
  const cv::Moments mo = cv::moments(out.labels == m.linkIndex("index_distal"), true);
  ASSERT_GT(mo.m00, 20);
  const Pose pose = forwardKinematics(m, s);
  const Eigen::Vector2d c =
      cam.project(pose.camera_T_link[m.linkIndex("index_distal")] * Eigen::Vector3d(0, 8, 0));
  EXPECT_NEAR(mo.m10 / mo.m00, c.x(), 1.5);
  EXPECT_NEAR(mo.m01 / mo.m00, c.y(), 1.5);
}

// Well under a second per 640x480 frame (docs/ground-truth.md has the numbers).
TEST(Render, A640x480FrameRendersWellUnderASecond) {
  SyntheticSequence seq("full-hand", cv::Size(640, 480), 1, test::data(""));
  double worst = 0;
  for (int i : {0, 120, 200}) {
    const auto t0 = std::chrono::steady_clock::now();
    seq.render(i);
    worst = std::max(worst,
                     std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  RecordProperty("worst_frame_s", std::to_string(worst));
#if defined(NDEBUG) && !defined(__SANITIZE_ADDRESS__) && !defined(__SANITIZE_THREAD__)
  EXPECT_LT(worst, 1.0);
#endif
}

// --- the synth command ------------------------------------------------------

namespace {
std::string tmpDir(const std::string& name) {
  const fs::path p = fs::path(testing::TempDir()) / name;
  fs::remove_all(p);
  return p.string();
}
}  // namespace

TEST(SynthCli, WritesFramesCameraModelAndTruth) {
  const std::string dir = tmpDir("synth_seed_curl");
  std::string out;
  ASSERT_EQ(test::run(test::bin() + " synth --scenario seed-curl --out " + dir +
                          " --frames 3 --size 320x240 --seed 5 --maps",
                      &out),
            0)
      << out;
  for (const char* f : {"000000.png", "000001.png", "000002.png", "camera.yaml", "model.yaml",
                        "truth.jsonl", "sequence.json"})
    EXPECT_TRUE(fs::exists(fs::path(dir) / f)) << f;
  EXPECT_FALSE(fs::exists(fs::path(dir) / "000003.png"));
  EXPECT_FALSE(fs::exists(fs::path(dir) / "truth.jsonl.part"));
  const cv::Mat img = cv::imread(dir + "/000001.png");
  EXPECT_EQ(img.size(), cv::Size(320, 240));
  const Camera cam = loadCamera(dir + "/camera.yaml");
  EXPECT_EQ(cam.width, 320);
  const HandModel m = loadModel(dir + "/model.yaml");
  EXPECT_EQ(m.name, "two-finger");
  const auto truth = readJsonLines(dir + "/truth.jsonl");
  ASSERT_EQ(truth.size(), 3u);
  // The truth is the sequence's own (same seed, size, frame).
  SyntheticSequence seq("seed-curl", cv::Size(320, 240), 5, test::data(""));
  const RenderedFrame f = seq.render(2);
  EXPECT_EQ(toJsonLine(truth[2]), toJsonLine(f.truth));
  EXPECT_EQ(cv::norm(cv::imread(dir + "/000002.png"), f.image, cv::NORM_INF), 0);
  // --maps: labels + 1 and depth in 0.1 mm, 16 bits.
  const cv::Mat lab = cv::imread(dir + "/labels/000002.png", cv::IMREAD_UNCHANGED);
  const cv::Mat dep = cv::imread(dir + "/depth/000002.png", cv::IMREAD_UNCHANGED);
  ASSERT_EQ(lab.type(), CV_16UC1);
  cv::Mat lab32;
  lab.convertTo(lab32, CV_32S, 1, -1);
  EXPECT_EQ(cv::norm(lab32 != f.labels, cv::NORM_L1), 0);
  cv::Mat dep_mm;
  dep.convertTo(dep_mm, CV_32F, 0.1);
  EXPECT_LE(cv::norm(dep_mm, f.depth, cv::NORM_INF), 0.051);
  EXPECT_EQ(truth[1].frame, 1);
  EXPECT_NEAR(truth[1].t, 1 / 15.0, 1e-12);
  {
    const std::string meta = textOf(dir + "/sequence.json");
    EXPECT_NE(meta.find("\"skin\": \"textured\""), std::string::npos) << meta;
    EXPECT_NE(meta.find("\"person\": 0"), std::string::npos) << meta;
  }
  EXPECT_EQ(truth[0].links.size(), m.links.size());
  EXPECT_EQ(truth[0].keypoints_visible.size(), m.keypointNames().size());
  EXPECT_EQ(truth[0].visibility_order.size(), m.links.size());
  EXPECT_FALSE(truth[0].lost);
  // Positions agree with the camera file and the state.
  const Pose pose = forwardKinematics(
      m,
      stateFromNamed(m, std::map<std::string, double>(truth[0].state.begin(), truth[0].state.end()),
                     HandState::rest(m), "truth"));
  const auto [l, p] = m.keypoint("index_finger_tip");
  EXPECT_LT(
      (cam.project(pose.camera_T_link[l] * p) - *truth[0].keypoint2d("index_finger_tip")).norm(),
      1e-6);
}

// --skin and --person reach the renderer and are written to sequence.json;
// model.yaml stays the shipped model (what a tracker of that hand is given).
TEST(SynthCli, SkinAndPersonAreTheSequencesLook) {
  const std::string dir = tmpDir("synth_person");
  std::string out;
  ASSERT_EQ(test::run(test::bin() + " synth --scenario full-hand --out " + dir +
                          " --frames 1 --size 320x240 --skin plain --person 2",
                      &out),
            0)
      << out;
  const std::string meta = textOf(dir + "/sequence.json");
  EXPECT_NE(meta.find("\"skin\": \"plain\""), std::string::npos) << meta;
  EXPECT_NE(meta.find("\"person\": 2"), std::string::npos) << meta;
  EXPECT_EQ(loadModel(dir + "/model.yaml").name, "full-hand");
  SynthLook look;
  look.plain_skin = true;
  look.person = 2;
  const RenderedFrame f = SyntheticSequence("full-hand", cv::Size(320, 240), 1, test::data(""), look).render(0);
  EXPECT_EQ(toJsonLine(readJsonLines(dir + "/truth.jsonl")[0]), toJsonLine(f.truth));
  EXPECT_EQ(cv::norm(cv::imread(dir + "/000000.png"), f.image, cv::NORM_INF), 0);
}

TEST(SynthCli, BadOptionsNameTheProblem) {
  const std::string dir = tmpDir("synth_bad");
  std::string out;
  EXPECT_EQ(test::run(test::bin() + " synth --scenario nope --out " + dir, &out), 2);
  for (const char* s :
       {"unknown scenario 'nope'", "seed-curl", "full-hand", "stop-gesture", "fast", "clutter"})
    EXPECT_NE(out.find(s), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir));
  EXPECT_EQ(
      test::run(test::bin() + " synth --scenario fast --out " + dir + " --size 640by480", &out), 2);
  EXPECT_NE(out.find("--size"), std::string::npos) << out;
  EXPECT_NE(out.find("640by480"), std::string::npos) << out;
  EXPECT_EQ(test::run(test::bin() + " synth --scenario fast --out " + dir + " --size 8x8", &out),
            2);
  EXPECT_NE(out.find("8x8"), std::string::npos) << out;
  EXPECT_EQ(
      test::run(test::bin() + " synth --scenario seed-curl --out " + dir + " --frames 81", &out),
      2);
  EXPECT_NE(out.find("--frames"), std::string::npos) << out;
  EXPECT_EQ(test::run(test::bin() + " synth --scenario fast --out " + dir + " --skin shiny", &out), 2);
  EXPECT_NE(out.find("--skin: expected textured or plain, got 'shiny'"), std::string::npos) << out;
  EXPECT_EQ(test::run(test::bin() + " synth --scenario fast --out " + dir + " --person -1", &out), 2);
  EXPECT_NE(out.find("--person"), std::string::npos) << out;
  EXPECT_EQ(test::run(test::bin() + " synth --scenario fast --out " + dir + " --seed -1", &out), 2);
  EXPECT_NE(out.find("--seed: expected a whole number 0..1000000000000000, got '-1'"), std::string::npos) << out;
  EXPECT_EQ(test::run(test::bin() + " synth --scenario fast --out " + dir + " --person lain", &out), 2);
  EXPECT_NE(out.find("--person: expected a whole number 0..1000000000, got 'lain'"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(dir));
  EXPECT_EQ(test::run(test::bin() + " synth --list", &out), 0);
  EXPECT_NE(out.find("stop-gesture"), std::string::npos) << out;
}

// A run killed part way leaves no truth.jsonl (only the .part file), and a
// stale truth.jsonl from an earlier run is removed before frames are written.
TEST(SynthCli, AKilledRunLeavesNoTruthThatLooksComplete) {
  const std::string dir = tmpDir("synth_killed");
  fs::create_directories(dir);
  std::ofstream(dir + "/truth.jsonl") << "{\"frame\": 0}\n";
  // Start a full run, wait until it has written a few frames, kill it.
  std::string out;
  test::run("sh -c '" + test::bin() + " synth --scenario full-hand --out " + dir +
                " >/dev/null 2>&1 & p=$!; i=0; while [ $i -lt 600 ] && [ ! -e " + dir +
                "/000002.png ]; do sleep 0.05; i=$((i+1)); done; kill -9 $p; wait $p; true'",
            &out);
  EXPECT_TRUE(fs::exists(fs::path(dir) / "000002.png")) << out;
  EXPECT_FALSE(fs::exists(fs::path(dir) / "truth.jsonl")) << out;
  EXPECT_TRUE(fs::exists(fs::path(dir) / "truth.jsonl.part")) << out;
}

// The overlays' legend (core/draw.hpp): a row per chain in its colour, links named.
TEST(Draw, LinkLegendNamesEachChainInItsColour) {
  const HandModel m = loadModel(test::data("models/two-finger.yaml"));
  cv::Mat img(480, 640, CV_8UC3, cv::Scalar(0, 0, 0));
  const cv::Rect box = drawLinkLegend(img, m, cv::Point(6, img.rows - 6));
  ASSERT_FALSE(box.empty());
  EXPECT_EQ(box.x, 6);
  EXPECT_EQ(box.y + box.height, img.rows - 6);
  // Three rows (palm, index, middle) and the note: each swatch in its chain's colour.
  EXPECT_GE(box.height, 4 * 15);
  for (const char* chain : {"palm", "index", "middle"}) {
    const cv::Scalar c = chainColor(chain);
    cv::Mat hit;
    cv::inRange(img(box), c - cv::Scalar(2, 2, 2), c + cv::Scalar(2, 2, 2), hit);
    EXPECT_GT(cv::countNonZero(hit), 50) << chain;
  }
  // Nothing outside the box.
  cv::Mat outside = img.clone();
  outside(box).setTo(cv::Scalar(0, 0, 0));
  EXPECT_EQ(cv::countNonZero(outside.reshape(1)), 0);
  // Too small an image: no legend, nothing drawn.
  cv::Mat small(80, 100, CV_8UC3, cv::Scalar(9, 9, 9));
  EXPECT_TRUE(drawLinkLegend(small, m, cv::Point(6, small.rows - 6)).empty());
  EXPECT_EQ(cv::countNonZero(small.reshape(1) != 9), 0);
}

// A finger the trusted detector disagrees with (links' detector_agrees false in
// the line): dashed cyan over its links' outlines in track's overlay, nowhere else.
TEST(Draw, OverlayDashesTheFingersTheDetectorDisagreesWith) {
  const HandModel m = loadModel(test::data("models/full-hand.yaml"));
  const Camera cam = Camera::fromFov(60, 640, 480);
  HandState s = HandState::rest(m);
  s.camera_t_palm_mm = Eigen::Vector3d(0, 60, 400);
  std::vector<int> order(m.links.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = int(i);
  FrameRecord rec;
  for (const auto& l : m.links) {
    LinkVisibility v;
    v.detector_agrees = l.chain != "index";
    rec.links.emplace_back(l.name, v);
  }
  const std::vector<bool> flagged = linksTheDetectorDisagreesWith(m, rec);
  ASSERT_EQ(flagged.size(), m.links.size());
  EXPECT_EQ(disagreeingFingers(m, flagged), "index");
  for (size_t i = 0; i < m.links.size(); ++i) EXPECT_EQ(flagged[i], m.links[i].chain == "index") << m.links[i].name;
  // A line without detector_agrees (no trusted detector): nothing flagged.
  FrameRecord plain_rec;
  plain_rec.links.emplace_back("index_distal", LinkVisibility{});
  EXPECT_TRUE(linksTheDetectorDisagreesWith(m, plain_rec).empty());

  const cv::Mat bg(480, 640, CV_8UC3, cv::Scalar(40, 40, 40));
  cv::Mat plain = bg.clone(), dashed = bg.clone();
  drawTrackOverlay(plain, m, cam, s, order, false, "status");
  drawTrackOverlay(dashed, m, cam, s, order, false, "status", flagged);
  cv::Mat cyan_plain, cyan_dashed;
  cv::inRange(plain, kDisagreeBgr - cv::Scalar(40, 40, 40), kDisagreeBgr + cv::Scalar(0, 0, 40), cyan_plain);
  cv::inRange(dashed, kDisagreeBgr - cv::Scalar(40, 40, 40), kDisagreeBgr + cv::Scalar(0, 0, 40), cyan_dashed);
  EXPECT_EQ(cv::countNonZero(cyan_plain), 0);
  ASSERT_GT(cv::countNonZero(cyan_dashed), 60);
  // The legend says what the dashes mean, in their colour, only when some are drawn.
  cv::Mat scratch = bg.clone();
  const cv::Rect legend = drawLinkLegend(scratch, m, cv::Point(6, bg.rows - 6), true);
  ASSERT_FALSE(legend.empty());
  EXPECT_GT(cv::countNonZero(cyan_dashed(legend)), 20);
  EXPECT_EQ(legend, drawLinkLegend(scratch, m, cv::Point(6, bg.rows - 6), true));
  // Every other cyan pixel lies on an index link's outline (within 3 px).
  const auto warps = computeWarps(m, cam, s, Deformation::Perspective, 1.0);
  int off = 0;
  for (int y = 0; y < dashed.rows; ++y)
    for (int x = 0; x < dashed.cols; ++x) {
      if (!cyan_dashed.at<uchar>(y, x) || legend.contains(cv::Point(x, y))) continue;
      bool near = false;
      for (size_t i = 0; i < m.links.size(); ++i)
        near = near || (flagged[i] && warps[i].valid && std::abs(signedDistance(warps[i].poly, Eigen::Vector2d(x, y)).d) <= 3);
      off += !near;
    }
  EXPECT_EQ(off, 0) << "cyan pixels away from the index's outlines";
}

// insideDistance (what topLinkAt asks of every texel a capture samples) is
// signedDistance's d wherever the pixel is inside, bit for bit, and -1 where
// signedDistance says outside or on the boundary: random star polygons (not
// convex), pixels scattered over and around them and on their vertices and
// edge midpoints; and topLinkAt with it picks, on a real hand's warps, the link
// a loop over signedDistance picks (the slow, obvious version).
TEST(Render, InsideDistanceIsSignedDistanceWhereInside) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1, 1);
  int inside = 0, outside = 0;
  for (int p = 0; p < 200; ++p) {
    std::vector<Eigen::Vector2d> poly;
    const int n = 3 + p % 9;
    for (int i = 0; i < n; ++i) {
      const double a = 2 * M_PI * (i + 0.4 * u(rng)) / n, r = 20 + 15 * u(rng);
      poly.emplace_back(50 + r * std::cos(a), 40 + r * std::sin(a));
    }
    std::vector<Eigen::Vector2d> pts = poly;
    for (int i = 0; i < n; ++i) pts.push_back(0.5 * (poly[i] + poly[(i + 1) % n]));
    for (int k = 0; k < 200; ++k) pts.emplace_back(50 + 45 * u(rng), 40 + 45 * u(rng));
    for (const auto& w : pts) {
      const double d = signedDistance(poly, w).d, fast = insideDistance(poly, w);
      if (fast >= 0) {
        EXPECT_EQ(fast, d) << "polygon " << p << " pixel " << w.transpose();
        inside += d > 0;
      } else {
        EXPECT_EQ(fast, -1.0);
        EXPECT_LE(d, 0.0) << "polygon " << p << " pixel " << w.transpose();
        ++outside;
      }
    }
  }
  EXPECT_GT(inside, 3000);
  EXPECT_GT(outside, 10000);
  // On a hand's warps: the first link in the order whose window is over one half.
  const SyntheticSequence seq("seed-curl", {320, 240}, 1, DIGITEYES_DATA_DIR);
  const auto& m = seq.model();
  const auto warps = computeWarps(m, seq.camera(), seq.frame(0).state, Deformation::Perspective, 1.5);
  std::vector<int> order(m.links.size());
  for (size_t j = 0; j < order.size(); ++j) order[j] = static_cast<int>(j);
  int covered = 0;
  for (int y = 0; y < 240; y += 2)
    for (int x = 0; x < 320; x += 2) {
      const Eigen::Vector2d w(x + 0.25, y + 0.5);
      int slow = -1;
      for (int j : order)
        if (warps[j].valid && 0.5 + signedDistance(warps[j].poly, w).d / 1.5 > 0.5) {
          slow = j;
          break;
        }
      EXPECT_EQ(topLinkAt(warps, order, w, 1.5), slow) << "pixel " << w.transpose();
      covered += slow >= 0;
    }
  EXPECT_GT(covered, 500);
}
