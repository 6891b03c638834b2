// The one-pass scan-line kernel equals the list-priority reference: H, b, E
// and the segmentation, on many random poses of both models and both
// deformations, including poses where templates overlap and boundary terms
// fire; the residual-only mode gives the same E; the result does not depend
// on the thread count; tracking through either gives the same states; and
// energy differences are confined to changedRegion.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>

#include "core/onepass.hpp"
#include "core/synth/scenarios.hpp"
#include "core/tracker.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;

namespace {

cv::Mat texture(int w, int h, int seed) {
  cv::Mat noise(h, w, CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::UNIFORM, 0, 255);
  cv::GaussianBlur(noise, noise, cv::Size(0, 0), 2.5);
  cv::normalize(noise, noise, 0, 255, cv::NORM_MINMAX);
  cv::Mat out;
  noise.convertTo(out, CV_8U);
  return out;
}

double relErr(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  return (a - b).norm() / std::max(b.norm(), 1e-12);
}

// The pass input of level 0 of tracker `tr` (its filtered frame, roi and
// first template view per link) for these warps and order.
PassInput trackerInput(const Tracker& tr, const HandModel& m, const std::vector<LinkWarp>& warps,
                       const std::vector<int>& order) {
  PassInput in;
  in.image = &tr.filtered(0);
  in.roi = tr.roi(0);
  in.warps = &warps;
  in.order = order;
  in.num_dofs = m.numDofs();
  in.tpl.assign(m.links.size(), nullptr);
  const auto& views = tr.templates().levels[0].views;
  for (size_t j = 0; j < m.links.size(); ++j)
    if (!views[j].empty()) in.tpl[j] = &views[j][0];
  return in;
}

struct Counts {
  int poses = 0, with_overlap = 0;
};

void compareAt(const std::string& model_file, Deformation mode, bool windows, bool boundary, Counts& counts) {
  HandModel m = loadModel(test::data("models/" + model_file));
  Camera cam = Camera::fromFov(60, 640, 480);
  TrackerConfig cfg;
  cfg.deformation = mode;
  cfg.pass = PassKind::Reference;
  cfg.pass_config.windows = windows;
  cfg.pass_config.boundary_term = boundary;
  std::mt19937 rng(7);
  for (int trial = 0; trial < 12; ++trial) {
    HandState s = test::randomState(m, rng);
    Tracker tr(m, cam, cfg);
    tr.initialise(texture(640, 480, trial), s);
    HandState e = test::randomState(m, rng);
    // Near the capture pose, so templates and image interact.
    Eigen::VectorXd d = stateDifference(m, s, e) * 0.05;
    HandState q = applyUpdate(m, s, d);
    tr.prepare(texture(640, 480, 100 + trial), q);
    std::vector<int> order = depthOrder(m, q);
    PassOutput ref = tr.evaluate(q, 0, true, &order);
    // Same inputs through the one-pass kernel.
    auto warps = computeWarps(m, cam, q, mode, cfg.pass_config.ramp_px, &tr.planeOffsets());
    const PassInput in = trackerInput(tr, m, warps, order);
    for (int threads : {1, 2}) {
      OnePassKernel k(threads);
      PassOutput one = k.run(in, cfg.pass_config, true);
      EXPECT_LT(relErr(one.ne.fullH(), ref.ne.fullH()), 1e-4) << model_file << " trial " << trial << " windows " << windows << " boundary " << boundary << " H00 " << one.ne.fullH()(0,0) << " vs " << ref.ne.fullH()(0,0);
      EXPECT_LT(relErr(one.ne.b, ref.ne.b), 1e-4) << model_file << " trial " << trial;
      EXPECT_NEAR(one.ne.E, ref.ne.E, 1e-6 * ref.ne.E);
      EXPECT_EQ(one.ne.pixels, ref.ne.pixels);
      double overlap = 0;
      for (size_t j = 0; j < m.links.size(); ++j) {
        EXPECT_NEAR(one.seg.area[j], ref.seg.area[j], 1e-6 * (1 + ref.seg.area[j]));
        EXPECT_NEAR(one.seg.visible[j], ref.seg.visible[j], 1e-6 * (1 + ref.seg.area[j]));
        // The per-link match sums and score (Segmentation::linkConfidence).
        EXPECT_NEAR(one.seg.link_ii[j], ref.seg.link_ii[j], 1e-5 * (1 + ref.seg.link_ii[j])) << "link " << j;
        EXPECT_NEAR(one.seg.link_tt[j], ref.seg.link_tt[j], 1e-5 * (1 + ref.seg.link_tt[j])) << "link " << j;
        EXPECT_NEAR(one.seg.link_it[j], ref.seg.link_it[j],
                    1e-5 * (1 + std::sqrt(ref.seg.link_ii[j] * ref.seg.link_tt[j]))) << "link " << j;
        EXPECT_NEAR(one.seg.linkConfidence(static_cast<int>(j)), ref.seg.linkConfidence(static_cast<int>(j)), 1e-4)
            << "link " << j;
        for (const auto& [k2, v] : ref.seg.occluders[j]) {
          overlap += v;
          EXPECT_NEAR(one.seg.occluders[j][static_cast<int>(k2)], v, 1e-6 * (1 + v));
        }
      }
      PassOutput e_only = k.run(in, cfg.pass_config, false);
      EXPECT_NEAR(e_only.ne.E, ref.ne.E, 1e-6 * ref.ne.E);
      // Residual-only mode: the same E over the same pixels.
      const OnePassKernel::Residual res = k.residual(in, cfg.pass_config);
      EXPECT_NEAR(res.E, ref.ne.E, 1e-6 * ref.ne.E);
      EXPECT_EQ(res.pixels, ref.ne.pixels);
      if (threads == 1) {
        counts.poses++;
        if (overlap > 50) counts.with_overlap++;
      }
    }
    OnePassKernel k1(1), k2(2);
    PassOutput a = k1.run(in, cfg.pass_config, true), b = k2.run(in, cfg.pass_config, true);
    EXPECT_EQ(a.ne.E, b.ne.E);  // bitwise: bands merged in a fixed order
    EXPECT_TRUE(a.ne.H == b.ne.H);
    EXPECT_TRUE(a.ne.b == b.ne.b);
    EXPECT_EQ(k1.residual(in, cfg.pass_config).E, k2.residual(in, cfg.pass_config).E);
  }
}

}  // namespace

TEST(OnePass, EqualsReferenceFullHandPerspective) {
  Counts c;
  compareAt("full-hand.yaml", Deformation::Perspective, true, true, c);
  EXPECT_GE(c.with_overlap, c.poses / 2) << "too few poses with overlapping templates";
}
TEST(OnePass, EqualsReferenceFullHandAffine) {
  Counts c;
  compareAt("full-hand.yaml", Deformation::Affine, true, true, c);
}
TEST(OnePass, EqualsReferenceTwoFinger) {
  Counts c;
  compareAt("two-finger.yaml", Deformation::Perspective, true, true, c);
  compareAt("two-finger.yaml", Deformation::Affine, true, true, c);
}
TEST(OnePass, EqualsReferenceAblations) {
  Counts c;
  compareAt("full-hand.yaml", Deformation::Perspective, true, false, c);
  compareAt("full-hand.yaml", Deformation::Perspective, false, false, c);
}

// changedRegion: two pass inputs over the same image (two visibility orders,
// or one finger moved with its own order) see the same composite outside the
// returned rectangle, so their energy difference over it equals the
// difference over the whole roi. This is what lets the ambiguity trials and
// the finger re-search compare energies over a small part of the hand.
TEST(ChangedRegion, EnergyDifferencesAreAllInside) {
  HandModel m = loadModel(test::data("models/full-hand.yaml"));
  Camera cam = Camera::fromFov(60, 640, 480);
  TrackerConfig cfg;
  std::mt19937 rng(11);
  int smaller = 0, swaps = 0, moves = 0;
  for (int trial = 0; trial < 12; ++trial) {
    HandState s = test::randomState(m, rng);
    Tracker tr(m, cam, cfg);
    tr.initialise(texture(640, 480, trial), s);
    tr.prepare(texture(640, 480, 200 + trial), s);
    const auto wa = computeWarps(m, cam, s, cfg.deformation, cfg.pass_config.ramp_px, &tr.planeOffsets());
    const std::vector<int> oa = depthOrder(m, s);
    const PassInput a = trackerInput(tr, m, wa, oa);
    // (1) The same warps, two overlapping links swapped in the order.
    std::vector<int> ob = oa;
    for (size_t i = 0; i + 1 < ob.size() && ob == oa; ++i)
      for (size_t k = i + 1; k < ob.size(); ++k)
        if (!(wa[ob[i]].bbox & wa[ob[k]].bbox).empty()) {
          std::swap(ob[i], ob[k]);
          break;
        }
    // (2) One finger (the chain of the last link) bent to other angles, under its own order.
    HandState f = s;
    const std::string chain = m.links.back().chain;
    for (const Link& l : m.links)
      if (l.chain == chain)
        for (int j : l.joints) f.joints_rad[j] = m.joints[j].min_rad + 0.7 * (m.joints[j].max_rad - m.joints[j].min_rad);
    const auto wf = computeWarps(m, cam, f, cfg.deformation, cfg.pass_config.ramp_px, &tr.planeOffsets());
    const PassInput inputs[2] = {trackerInput(tr, m, wa, ob), trackerInput(tr, m, wf, depthOrder(m, f))};
    OnePassKernel k(1);
    for (int c = 0; c < 2; ++c) {
      const PassInput& b = inputs[c];
      if (c == 0 && ob == oa) continue;
      (c == 0 ? swaps : moves)++;
      const cv::Rect region = changedRegion(a, b) & a.roi;
      const double Ea = k.residual(a, cfg.pass_config).E, Eb = k.residual(b, cfg.pass_config).E;
      PassInput ar = a, br = b;
      ar.roi = br.roi = region;
      const double dR = region.empty() ? 0 : k.residual(ar, cfg.pass_config).E - k.residual(br, cfg.pass_config).E;
      EXPECT_NEAR(Ea - Eb, dR, 1e-9 * Ea + 1e-9) << "trial " << trial << (c == 0 ? " swap" : " finger");
      // The reference pass agrees on the restricted difference.
      if (!region.empty()) {
        const double dRef = referencePass(ar, cfg.pass_config, false).ne.E - referencePass(br, cfg.pass_config, false).ne.E;
        EXPECT_NEAR(dRef, dR, 1e-6 * Ea + 1e-9) << "trial " << trial;
      }
      if (region.area() < a.roi.area() / 2) smaller++;
    }
    EXPECT_TRUE(changedRegion(a, a).empty());
  }
  EXPECT_GE(swaps, 6);
  EXPECT_GE(moves, 12);
  EXPECT_GE(smaller, 6) << "the region should usually be a small part of the hand";
}

// Tracking through the one-pass kernel gives the states of tracking through
// the list-priority reference (the same frames, the tracker's defaults):
// segments of full-hand with the fingers apart and with the thumb crossing
// the palm (overlaps, boundary terms, ambiguity trials).
TEST(OnePass, TracksLikeTheReference) {
  const SyntheticSequence seq("full-hand", cv::Size(640, 480), 1, DIGITEYES_DATA_DIR);
  const HandModel& m = seq.model();
  double worst_joint = 0, worst_t = 0, worst_rot = 0;
  int frames = 0;
  for (int start : {0, 170}) {
    std::vector<TrackOutput> outs[2];
    for (int k = 0; k < 2; ++k) {
      TrackerConfig cfg;
      cfg.pass = k == 0 ? PassKind::Reference : PassKind::OnePass;
      Tracker tr(m, seq.camera(), cfg);
      tr.initialise(seq.render(start).image, seq.frame(start).state);
      for (int i = start + 1; i <= start + 4; ++i) outs[k].push_back(tr.track(seq.render(i).image));
    }
    for (size_t f = 0; f < outs[0].size(); ++f) {
      const HandState& a = outs[0][f].state;
      const HandState& b = outs[1][f].state;
      EXPECT_EQ(outs[0][f].lost, outs[1][f].lost) << "frame " << start + 1 + f;
      EXPECT_EQ(outs[0][f].order, outs[1][f].order) << "frame " << start + 1 + f;
      worst_joint = std::max(worst_joint, (a.joints_rad - b.joints_rad).cwiseAbs().maxCoeff());
      worst_t = std::max(worst_t, (a.camera_t_palm_mm - b.camera_t_palm_mm).norm());
      worst_rot = std::max(worst_rot, a.camera_R_palm.angularDistance(b.camera_R_palm));
      EXPECT_NEAR(outs[0][f].confidence, outs[1][f].confidence, 1e-4) << "frame " << start + 1 + f;
      ++frames;
    }
  }
  EXPECT_EQ(frames, 8);
  EXPECT_LT(worst_joint, 1e-4) << "rad";
  EXPECT_LT(worst_rot, 1e-5) << "rad";
  EXPECT_LT(worst_t, 1e-3) << "mm";
  std::printf("one-pass vs reference tracking, %d frames: joints %.2g rad, palm %.2g rad, %.2g mm\n", frames,
              worst_joint, worst_rot, worst_t);
}

// The same equality on the scenarios' own rendered frames (five frames spread
// over each scenario, at the truth and near it): real hand images, the
// scenarios' overlaps (the thumb across the palm, curled fingers), motion
// blur and clutter.
TEST(OnePass, EqualsReferenceOnEveryScenario) {
  int frames = 0, with_overlap = 0;
  std::mt19937 rng(5);
  for (const ScenarioInfo& info : scenarios()) {
    const SyntheticSequence seq(info.name, cv::Size(640, 480), 1, DIGITEYES_DATA_DIR);
    const HandModel& m = seq.model();
    TrackerConfig cfg;
    cfg.pass = PassKind::Reference;
    Tracker tr(m, seq.camera(), cfg);
    tr.initialise(seq.render(0).image, seq.frame(0).state);
    const int n = seq.numFrames();
    for (int f : {n / 5, 2 * n / 5, 3 * n / 5, 4 * n / 5, n - 1}) {
      for (int near : {0, 1}) {
        HandState q = seq.frame(f).state;
        if (near) q = applyUpdate(m, q, stateDifference(m, q, test::randomState(m, rng)) * 0.02);
        tr.prepare(seq.render(f).image, q);
        const std::vector<int> order = tr.orderFor(q, Eigen::VectorXd::Zero(m.numDofs()));
        const PassOutput ref = tr.evaluate(q, 0, true, &order);
        auto warps = computeWarps(m, tr.workCamera(), q, cfg.deformation, cfg.pass_config.ramp_px, &tr.planeOffsets());
        const PassInput in = trackerInput(tr, m, warps, order);
        OnePassKernel k(2);
        const PassOutput one = k.run(in, cfg.pass_config, true);
        const std::string where = info.name + " frame " + std::to_string(f) + (near ? " near" : " truth");
        EXPECT_LT(relErr(one.ne.fullH(), ref.ne.fullH()), 1e-4) << where;
        EXPECT_LT(relErr(one.ne.b, ref.ne.b), 1e-4) << where;
        EXPECT_NEAR(one.ne.E, ref.ne.E, 1e-6 * ref.ne.E) << where;
        EXPECT_NEAR(k.residual(in, cfg.pass_config).E, ref.ne.E, 1e-6 * ref.ne.E) << where;
        double overlap = 0;
        for (const auto& occ : ref.seg.occluders)
          for (const auto& [o, v] : occ) overlap += v;
        with_overlap += overlap > 50;
        ++frames;
      }
    }
  }
  EXPECT_EQ(frames, 10 * static_cast<int>(scenarios().size()));
  EXPECT_GE(with_overlap, frames / 2) << "most of these frames should have overlapping templates";
  std::printf("%d scenario frames, %d with overlapping templates\n", frames, with_overlap);
}
