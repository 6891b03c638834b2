// The evaluator: hand-made truth/track pairs with hand-computed numbers, the
// errors for malformed and mismatched files (naming file and line), the plots,
// and `digiteyes eval` end to end on a synthesised sequence.
#include <filesystem>
#include <fstream>
#include <map>
#include <tuple>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "core/error.hpp"
#include "core/eval/eval.hpp"
#include "core/eval/plot.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;
namespace fs = std::filesystem;

namespace {

std::string writeFile(const std::string& name, const std::string& text) {
  const std::string p = (fs::path(testing::TempDir()) / name).string();
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

// Four truth frames: identity palm at z = 500, joint j1 = 0.1 i; the wrist at
// (100, 100) px, the index tip at (200, 100 + 10 i), hidden in frame 1.
std::string truthLine(int i) {
  char b[1024];
  std::snprintf(
      b, sizeof b,
      R"({"frame": %d, "t": %g, "state": {"palm_qw": 1, "palm_qx": 0, "palm_qy": 0, "palm_qz": 0, )"
      R"("palm_tx": 0, "palm_ty": 0, "palm_tz": 500, "j1": %g}, )"
      R"("keypoints2d": {"wrist": [100, 100], "index_finger_tip": [200, %d]}, )"
      R"("keypoints3d": {"wrist": [0, 0, 500], "index_finger_tip": [50, %d, 500]}, )"
      R"("keypoints_visible": {"wrist": true, "index_finger_tip": %s}, "lost": false})",
      i, i / 30.0, 0.1 * i, 100 + 10 * i, 10 * i, i == 1 ? "false" : "true");
  return b;
}

std::string truthText() {
  std::string s;
  for (int i = 0; i < 4; ++i) s += truthLine(i) + "\n";
  return s;
}

// The track: errors chosen so that every statistic is easy to compute by hand.
const char* kTrack[] = {
    R"({"frame": 0, "state": {"palm_qw": 1, "palm_qx": 0, "palm_qy": 0, "palm_qz": 0, "palm_tx": 3, "palm_ty": 0, "palm_tz": 500, "j1": 0.1},
        "keypoints2d": {"wrist": [103, 104], "index_finger_tip": [200, 100]},
        "keypoints3d": {"wrist": [0, 0, 500], "index_finger_tip": [50, 0, 502]}, "lost": false})",
    R"({"frame": 1, "state": {"palm_qw": 0.99875026039, "palm_qx": 0, "palm_qy": 0, "palm_qz": 0.04997916927, "palm_tx": -4, "palm_ty": 0, "palm_tz": 500, "j1": -0.1},
        "keypoints2d": {"wrist": [100, 100], "index_finger_tip": [200, 112]},
        "keypoints3d": {"wrist": [0, 3, 504], "index_finger_tip": [50, 10, 500]}, "lost": false})",
    R"({"frame": 2, "state": {"palm_qw": 1, "palm_qx": 0, "palm_qy": 0, "palm_qz": 0, "palm_tx": 0, "palm_ty": 0, "palm_tz": 500, "j1": 0.4},
        "keypoints2d": {"wrist": [101, 100], "index_finger_tip": [206, 120]},
        "keypoints3d": {"wrist": [0, 0, 500], "index_finger_tip": [50, 20, 500]}, "lost": false})",
    R"({"frame": 3, "state": {}, "lost": true})",
};

std::string oneLine(std::string s) {
  s.erase(std::remove(s.begin(), s.end(), '\n'), s.end());
  return s;
}

std::string trackText(int n = 4) {
  std::string s;
  for (int i = 0; i < n; ++i) s += oneLine(kTrack[i]) + "\n";
  return s;
}

const DofError& dof(const EvalResult& r, const std::string& n) {
  for (const auto& d : r.dofs)
    if (d.name == n) return d;
  throw std::runtime_error("no DOF " + n);
}

void expectInputError(const std::string& truth, const std::string& track,
                      const std::vector<std::string>& needles) {
  try {
    evaluateFiles(truth, track);
    ADD_FAILURE() << "no error for " << track;
  } catch (const InputError& e) {
    const std::string m = e.what();
    for (const auto& n : needles)
      EXPECT_NE(m.find(n), std::string::npos) << "missing '" << n << "' in: " << m;
  }
}

}  // namespace

TEST(Eval, ErrorStatsInterpolateLikeNumpy) {
  const ErrorStats s = errorStats({6, 0, 2, 5, 1, 0});
  EXPECT_EQ(s.count, 6);
  EXPECT_DOUBLE_EQ(s.median, 1.5);
  EXPECT_DOUBLE_EQ(s.mean, 14.0 / 6);
  EXPECT_DOUBLE_EQ(s.p95, 5.75);  // position 0.95 * 5 = 4.75 between 5 and 6
  EXPECT_DOUBLE_EQ(s.max, 6);
  EXPECT_DOUBLE_EQ(s.rms, std::sqrt(66.0 / 6));
  EXPECT_EQ(errorStats({}).count, 0);
}

TEST(Eval, HandMadePairGivesHandComputedNumbers) {
  const std::string tp = writeFile("truth.jsonl", truthText()),
                    rp = writeFile("track.jsonl", trackText());
  const EvalResult r = evaluateFiles(tp, rp);
  EXPECT_EQ(r.frames, 4);
  EXPECT_EQ(r.lost_frames, 1);
  EXPECT_EQ(r.evaluated_frames, 3);
  // Joint j1: errors 0.1, 0.2, 0.2 rad.
  EXPECT_EQ(dof(r, "j1").unit, "rad");
  EXPECT_NEAR(dof(r, "j1").rms, std::sqrt(0.03), 1e-12);
  EXPECT_NEAR(dof(r, "j1").max, 0.2, 1e-12);
  // Translation x: 3, 4, 0 mm.
  EXPECT_EQ(dof(r, "palm_tx").unit, "mm");
  EXPECT_NEAR(dof(r, "palm_tx").rms, std::sqrt(25.0 / 3), 1e-12);
  EXPECT_DOUBLE_EQ(dof(r, "palm_tx").max, 4);
  EXPECT_DOUBLE_EQ(dof(r, "palm_ty").rms, 0);
  // Rotation: 0.1 rad about z in frame 1 only.
  EXPECT_NEAR(dof(r, "palm_rotation").rms, 0.1 / std::sqrt(3.0), 1e-9);
  EXPECT_NEAR(dof(r, "palm_rotation").max, 0.1, 1e-9);
  EXPECT_EQ(dof(r, "palm_rotation").count, 3);
  // 2D: errors 5, 0 | 0, 2 (tip hidden) | 1, 6.
  EXPECT_EQ(r.kp2d_px.all.count, 6);
  EXPECT_DOUBLE_EQ(r.kp2d_px.all.median, 1.5);
  EXPECT_DOUBLE_EQ(r.kp2d_px.all.mean, 14.0 / 6);
  EXPECT_DOUBLE_EQ(r.kp2d_px.all.p95, 5.75);
  EXPECT_DOUBLE_EQ(r.kp2d_px.visible.median, 1);
  EXPECT_DOUBLE_EQ(r.kp2d_px.visible.mean, 2.4);
  EXPECT_DOUBLE_EQ(r.kp2d_px.visible.p95, 5.8);
  EXPECT_EQ(r.kp2d_px.occluded.count, 1);
  EXPECT_DOUBLE_EQ(r.kp2d_px.occluded.mean, 2);
  // 3D: 0, 2 | 5, 0 (hidden) | 0, 0 mm.
  EXPECT_DOUBLE_EQ(r.kp3d_mm.all.mean, 7.0 / 6);
  EXPECT_DOUBLE_EQ(r.kp3d_mm.all.max, 5);
  EXPECT_DOUBLE_EQ(r.kp3d_mm.visible.mean, 7.0 / 5);
  EXPECT_DOUBLE_EQ(r.kp3d_mm.occluded.mean, 0);
  // Jitter: only frames 0-1-2 (frame 3 is lost). Wrist (103,104) (100,100)
  // (101,100): |(4, 4)|; tip (200,100) (200,112) (206,120): |(6, -4)|, hidden at frame 1.
  EXPECT_EQ(r.jitter_px.all.count, 2);
  EXPECT_NEAR(r.jitter_px.visible.mean, std::sqrt(32.0), 1e-12);
  EXPECT_NEAR(r.jitter_px.occluded.mean, std::sqrt(52.0), 1e-12);
  EXPECT_NEAR(r.jitter_px.all.mean, (std::sqrt(32.0) + std::sqrt(52.0)) / 2, 1e-12);
  EXPECT_DOUBLE_EQ(r.truth_jitter_px.all.mean, 0);  // the truth moves at constant speed
  // The JSON carries the same numbers.
  const auto j = nlohmann::json::parse(evalToJson(r));
  EXPECT_EQ(j["lost_frames"], 1);
  EXPECT_NEAR(j["dofs"]["j1"]["rms"].get<double>(), std::sqrt(0.03), 1e-12);
  EXPECT_EQ(j["dofs"]["palm_tx"]["unit"], "mm");
  EXPECT_DOUBLE_EQ(j["keypoints2d_px"]["all"]["p95"].get<double>(), 5.75);
  EXPECT_DOUBLE_EQ(j["keypoints2d_px"]["occluded"]["median"].get<double>(), 2);
  EXPECT_NEAR(j["jitter_px_per_frame2"]["occluded"]["mean"].get<double>(), std::sqrt(52.0), 1e-12);
  // The table shows them.
  const std::string t = formatEvalTable(r);
  EXPECT_NE(t.find("lost 1"), std::string::npos) << t;
  EXPECT_NE(t.find("0.1732"), std::string::npos) << t;
  EXPECT_NE(t.find("5.75"), std::string::npos) << t;
}

TEST(Eval, TruthAgainstItselfIsExact) {
  const std::string tp = writeFile("truth_self.jsonl", truthText());
  const EvalResult r = evaluateFiles(tp, tp);
  EXPECT_EQ(r.lost_frames, 0);
  for (const auto& d : r.dofs) EXPECT_EQ(d.max, 0) << d.name;
  EXPECT_EQ(r.kp2d_px.all.max, 0);
  EXPECT_EQ(r.kp3d_mm.all.max, 0);
  EXPECT_DOUBLE_EQ(r.jitter_px.all.mean, r.truth_jitter_px.all.mean);
}

TEST(Eval, MalformedOrMismatchedFilesNameFileAndLine) {
  const std::string tp = writeFile("truth_m.jsonl", truthText());
  // One frame fewer.
  expectInputError(tp, writeFile("short.jsonl", trackText(3)),
                   {"short.jsonl:3", "ends after 3 frames", "4 frames", "truth_m.jsonl:4"});
  // One frame more.
  expectInputError(
      tp, writeFile("long.jsonl", trackText(4) + oneLine(kTrack[3]).replace(10, 1, "4") + "\n"),
      {"long.jsonl:5", "frame 4", "no counterpart"});
  // A DOF the truth does not have, in the third line.
  std::string bad = trackText();
  bad.replace(bad.find("\"j1\": 0.4"), 9, "\"bogus_dof\": 0.4");
  expectInputError(tp, writeFile("dof.jsonl", bad),
                   {"dof.jsonl:3", "state.bogus_dof", "unknown DOF"});
  // A DOF missing.
  std::string missing = trackText();
  missing.replace(missing.find(", \"j1\": -0.1"), 12, "");
  expectInputError(tp, writeFile("missing.jsonl", missing), {"missing.jsonl:2", "lacks 'j1'"});
  // Frame numbers out of step.
  std::string shifted = trackText();
  shifted.replace(shifted.find("\"frame\": 1"), 10, "\"frame\": 7");
  expectInputError(tp, writeFile("shifted.jsonl", shifted),
                   {"shifted.jsonl:2", "frame 7", "truth_m.jsonl:2", "frame 1"});
  // A truncated last line (a writer killed mid-line).
  std::string cut = trackText(3) + oneLine(kTrack[3]).substr(0, 20);
  expectInputError(tp, writeFile("cut.jsonl", cut), {"cut.jsonl:4", "truncated"});
  // Not JSON.
  std::string junk = trackText();
  junk.insert(junk.find('\n') + 1, "{\"frame\": 1, \"state\": {\n");
  expectInputError(tp, writeFile("junk.jsonl", junk), {"junk.jsonl:2", "not valid JSON"});
  // An unknown keypoint name.
  std::string kp = trackText();
  kp.replace(kp.find("\"wrist\": [100, 100]"), 7, "\"wrist2\"");
  expectInputError(tp, writeFile("kp.jsonl", kp),
                   {"kp.jsonl:2", "keypoints2d.wrist2", "unknown keypoint"});
  // Missing files.
  expectInputError(tp, "/no/such/track.jsonl", {"/no/such/track.jsonl", "cannot open"});
  expectInputError(writeFile("empty.jsonl", ""), tp, {"empty.jsonl", "no frames"});
}

// A truth without state (a detector's keypoints on a real video, e.g.
// scripts/asl-eval): keypoint errors as with the full truth, no DOF errors,
// the track's state names are not checked; no state and no keypoints is an error.
TEST(Eval, KeypointsOnlyTruthGivesTheKeypointErrors) {
  std::string kp_truth;
  for (int i = 0; i < 4; ++i) {
    auto j = nlohmann::json::parse(truthLine(i));
    j.erase("state");
    kp_truth += j.dump() + "\n";
  }
  const std::string tp = writeFile("truth_kp.jsonl", kp_truth),
                    rp = writeFile("track_kp.jsonl", trackText());
  const EvalResult full = evaluateFiles(writeFile("truth_full.jsonl", truthText()), rp);
  const EvalResult r = evaluateFiles(tp, rp);
  EXPECT_TRUE(r.dofs.empty());
  EXPECT_EQ(r.lost_frames, 1);
  EXPECT_EQ(r.evaluated_frames, 3);
  EXPECT_EQ(r.kp2d_px.all.count, 6);
  EXPECT_DOUBLE_EQ(r.kp2d_px.all.median, 1.5);  // the hand-computed numbers above
  EXPECT_DOUBLE_EQ(r.kp2d_px.all.p95, 5.75);
  EXPECT_DOUBLE_EQ(r.kp2d_px.visible.mean, full.kp2d_px.visible.mean);
  EXPECT_DOUBLE_EQ(r.kp3d_mm.all.mean, 7.0 / 6);
  EXPECT_DOUBLE_EQ(r.jitter_px.all.mean, full.jitter_px.all.mean);
  const std::string dir = (fs::path(testing::TempDir()) / "eval_plots_kp").string();
  EXPECT_EQ(writeEvalPlots(r, dir).size(), 1u);  // errors.png only
  // Unknown keypoints are still errors.
  std::string kp = trackText();
  kp.replace(kp.find("\"wrist\": [100, 100]"), 7, "\"wrist2\"");
  expectInputError(tp, writeFile("kp_kp.jsonl", kp),
                   {"kp_kp.jsonl:2", "keypoints2d.wrist2", "unknown keypoint"});
  // Neither state nor keypoints.
  expectInputError(writeFile("bare.jsonl", "{\"frame\": 0}\n"),
                   writeFile("one.jsonl", oneLine(kTrack[0]) + "\n"),
                   {"bare.jsonl:1", "state: missing"});
}

// The 2D bias per keypoint, in the hand's terms: the wrist read 20 % of the
// hand's size toward the fingers, the index PIP 10 % back toward its MCP, the
// middle MCP 5 % to the side; the same in a frame at twice the size (the
// percentages do not change). A keypoint whose parent the truth lacks (the
// ring tip, its DIP absent) is not reported; without the middle MCP there is
// no hand axis and no bias.
TEST(Eval, KeypointBiasIsTheMedianOffsetAlongAndAcrossTheBoneInHandSizes) {
  auto line = [](int f, double s, bool track) {
    // Truth: wrist (100, 300), middle MCP (100, 200), index MCP (120, 205),
    // index PIP (120, 155), ring tip (80, 100); scaled by s about (100, 300).
    auto P = [&](double x, double y) {
      return nlohmann::json::array({100 + s * (x - 100), 300 + s * (y - 300)});
    };
    nlohmann::json k;
    k["wrist"] = track ? P(100, 280) : P(100, 300);
    k["middle_finger_mcp"] = track ? P(105, 200) : P(100, 200);
    k["index_finger_mcp"] = P(120, 205);
    k["index_finger_pip"] = track ? P(120, 165) : P(120, 155);
    k["ring_finger_tip"] = track ? P(80, 90) : P(80, 100);
    nlohmann::json j{{"frame", f}, {"keypoints2d", k}, {"lost", false}};
    if (track) j["state"] = {{"palm_tx", 0}};  // a track line has a state
    return j.dump() + "\n";
  };
  const std::string tp = writeFile("bias_truth.jsonl", line(0, 1, false) + line(1, 2, false)),
                    rp = writeFile("bias_track.jsonl", line(0, 1, true) + line(1, 2, true));
  const EvalResult r = evaluateFiles(tp, rp);
  std::map<std::string, KeypointBias> b;
  for (const auto& x : r.kp2d_bias) b[x.name] = x;
  ASSERT_EQ(b.size(), 4u);  // wrist, index MCP and PIP, middle MCP; not the ring tip
  EXPECT_FALSE(b.count("ring_finger_tip"));
  EXPECT_EQ(b["wrist"].count, 2);
  EXPECT_NEAR(b["wrist"].along_pct, 20, 1e-9);
  EXPECT_NEAR(b["wrist"].across_pct, 0, 1e-9);
  EXPECT_NEAR(b["index_finger_pip"].along_pct, -10, 1e-9);  // toward the palm
  EXPECT_NEAR(b["index_finger_pip"].across_pct, 0, 1e-9);
  EXPECT_NEAR(b["index_finger_pip"].median_px, 15, 1e-9);   // 10 and 20 px
  // The middle MCP's bone points up the image (-y); +across is that turned 90
  // degrees clockwise as the image is seen: +x.
  EXPECT_NEAR(b["middle_finger_mcp"].across_pct, 5, 1e-9);
  EXPECT_NEAR(b["middle_finger_mcp"].along_pct, 0, 1e-9);
  EXPECT_NEAR(b["index_finger_mcp"].along_pct, 0, 1e-9);
  const auto j = nlohmann::json::parse(evalToJson(r));
  EXPECT_NEAR(j["keypoints2d_bias"]["wrist"]["along_pct"].get<double>(), 20, 1e-9);
  EXPECT_NE(formatEvalTable(r).find("2D bias per keypoint"), std::string::npos);
  // No middle MCP in the truth: no hand axis, no bias (and no table block).
  std::string t2 = line(0, 1, false);
  auto jt = nlohmann::json::parse(t2);
  jt["keypoints2d"].erase("middle_finger_mcp");
  const EvalResult r2 = evaluateFiles(writeFile("bias_truth2.jsonl", jt.dump() + "\n"),
                                      writeFile("bias_track2.jsonl", line(0, 1, true)));
  EXPECT_TRUE(r2.kp2d_bias.empty());
  EXPECT_EQ(formatEvalTable(r2).find("2D bias per keypoint"), std::string::npos);
}

// A keypoint of design.md's 21 that the truth lacks (a detector's 21 against
// a two-finger model's truth) is listed and not scored; the scored ones are
// as without it.
TEST(Eval, AKeypointTheTruthLacksIsListedNotScored) {
  const std::string tp = writeFile("truth_u.jsonl", truthText());
  const EvalResult plain = evaluateFiles(tp, writeFile("track_u0.jsonl", trackText()));
  std::string extra = trackText();
  for (size_t at = 0; (at = extra.find("\"keypoints2d\": {", at)) != std::string::npos; at += 10)
    extra.insert(at + 16, "\"pinky_tip\": [900, 900], ");
  const EvalResult r = evaluateFiles(tp, writeFile("track_u1.jsonl", extra));
  EXPECT_TRUE(plain.unscored_keypoints.empty());
  ASSERT_EQ(r.unscored_keypoints, std::vector<std::string>{"pinky_tip"});
  EXPECT_EQ(r.kp2d_px.all.count, plain.kp2d_px.all.count);
  EXPECT_DOUBLE_EQ(r.kp2d_px.all.median, plain.kp2d_px.all.median);
  EXPECT_DOUBLE_EQ(r.kp2d_px.all.max, plain.kp2d_px.all.max);
  EXPECT_EQ(r.jitter_px.all.count, plain.jitter_px.all.count);
  EXPECT_DOUBLE_EQ(r.jitter_px.all.mean, plain.jitter_px.all.mean);
  EXPECT_NE(formatEvalTable(r).find("not scored (the track has them, the truth does not): pinky_tip"),
            std::string::npos);
  EXPECT_EQ(nlohmann::json::parse(evalToJson(r))["unscored_keypoints"][0], "pinky_tip");
}

TEST(Eval, PlotsAreWrittenWithTruthAndEstimate) {
  const std::string tp = writeFile("truth_p.jsonl", truthText()),
                    rp = writeFile("track_p.jsonl", trackText());
  const EvalResult r = evaluateFiles(tp, rp);
  const std::string dir = (fs::path(testing::TempDir()) / "eval_plots").string();
  fs::remove_all(dir);
  const auto files = writeEvalPlots(r, dir, "hand-made");
  ASSERT_EQ(files.size(), 4u);
  for (const char* f : {"joints.png", "palm_translation.png", "palm_rotation.png", "errors.png"}) {
    const cv::Mat img = cv::imread(dir + "/" + f);
    ASSERT_FALSE(img.empty()) << f;
    EXPECT_GT(img.cols, 300) << f;
    // The estimate's colour (BGR 40, 90, 220) is drawn.
    cv::Mat est;
    cv::inRange(img, cv::Scalar(30, 80, 200), cv::Scalar(60, 110, 240), est);
    EXPECT_GT(cv::countNonZero(est), 20) << f;
  }
  EXPECT_THROW(writeEvalPlots(r, "/proc/no/such/dir"), InputError);
}

TEST(Plot, NiceTicksAndLabels) {
  const auto u = niceTicks(0, 1, 5);
  ASSERT_EQ(u.size(), 6u);
  for (int i = 0; i < 6; ++i) EXPECT_NEAR(u[i], 0.2 * i, 1e-12);
  const auto t = niceTicks(-3.3, 47, 6);  // raw step 8.4: rounds up to 10
  EXPECT_EQ(t.front(), 0);
  EXPECT_EQ(t.back(), 40);
  EXPECT_EQ(t[1] - t[0], 10);
  EXPECT_EQ(tickLabel(0.25, 0.05), "0.25");
  EXPECT_EQ(tickLabel(40, 10), "40");
  EXPECT_EQ(tickLabel(-0.5, 0.5), "-0.5");
  PlotSpec p;
  p.series.push_back({"a", {0, 1, 2}, {0, std::nan(""), 2}, {0, 0, 255}, 2, false});
  const cv::Mat img = renderPlot(p);
  EXPECT_EQ(img.size(), p.size);
}

TEST(Plot, StillSeriesGetsTheMinimumSpan) {
  // A joint that does not move: 0.3 rad with 0.002 rad of noise.
  PlotSpec p;
  p.series.push_back({"a", {0, 1, 2, 3}, {0.301, 0.299, 0.302, 0.300}, {0, 0, 255}, 2, false});
  auto [lo, hi] = plotYRange(p);  // no minimum: the noise fills the panel
  EXPECT_LT(hi - lo, 0.01);
  p.min_y_span = 0.1;
  std::tie(lo, hi) = plotYRange(p);
  EXPECT_NEAR(hi - lo, 0.1, 1e-12);
  EXPECT_NEAR(0.5 * (lo + hi), 0.3005, 1e-12);  // about the data's middle
  // Errors (all >= 0) do not reach below 0.
  PlotSpec e;
  e.min_y_span = 2;
  e.y_nonnegative = true;
  e.series.push_back({"e", {0, 1, 2}, {0.1, 0.3, 0.2}, {0, 0, 255}, 2, false});
  std::tie(lo, hi) = plotYRange(e);
  EXPECT_EQ(lo, 0);
  EXPECT_NEAR(hi, 2, 1e-12);
  // A joint angle near 0 is centred, not pushed to the bottom axis.
  e.y_nonnegative = false;
  std::tie(lo, hi) = plotYRange(e);
  EXPECT_NEAR(lo, -0.8, 1e-12);
  EXPECT_NEAR(hi, 1.2, 1e-12);
  // A moving series wider than the minimum keeps its own range and margin.
  PlotSpec m;
  m.min_y_span = 0.1;
  m.series.push_back({"m", {0, 1}, {-1, 1}, {0, 0, 255}, 2, false});
  std::tie(lo, hi) = plotYRange(m);
  EXPECT_NEAR(lo, -1.12, 1e-12);
  EXPECT_NEAR(hi, 1.12, 1e-12);
  // A range given is kept.
  m.y_range = std::make_pair(-5.0, 5.0);
  std::tie(lo, hi) = plotYRange(m);
  EXPECT_EQ(lo, -5);
  EXPECT_EQ(hi, 5);
}

TEST(Eval, PalmRotationThatNeverDiffersHasNoPlot) {
  // The truth against itself: the palm rotation error is zero in every frame
  // (as for a model whose palm rotation is fixed): no palm_rotation.png.
  const std::string tp = writeFile("truth_same.jsonl", truthText());
  const EvalResult r = evaluateFiles(tp, tp);
  const std::string dir = (fs::path(testing::TempDir()) / "eval_plots_still").string();
  fs::remove_all(dir);
  const auto files = writeEvalPlots(r, dir);
  ASSERT_EQ(files.size(), 3u);
  EXPECT_FALSE(fs::exists(dir + "/palm_rotation.png"));
  for (const char* f : {"joints.png", "palm_translation.png", "errors.png"}) EXPECT_TRUE(fs::exists(dir + "/" + f)) << f;
}

// --- the eval command -------------------------------------------------------

TEST(EvalCli, TruthOfASynthesisedSequenceAgainstItselfAndAgainstAShortTrack) {
  const fs::path dir = fs::path(testing::TempDir()) / "eval_cli";
  fs::remove_all(dir);
  std::string out;
  ASSERT_EQ(test::run(test::bin() + " synth --scenario seed-curl --frames 4 --size 320x240 --out " +
                          dir.string(),
                      &out),
            0)
      << out;
  const std::string truth = (dir / "truth.jsonl").string(), json = (dir / "eval.json").string();
  ASSERT_EQ(test::run(test::bin() + " eval --truth " + truth + " --track " + truth + " --json " +
                          json + " --plots " + (dir / "plots").string(),
                      &out),
            0)
      << out;
  EXPECT_NE(out.find("index_mcp"), std::string::npos) << out;
  std::ifstream f(json);
  const auto j = nlohmann::json::parse(f);
  EXPECT_EQ(j["frames"], 4);
  EXPECT_EQ(j["dofs"]["index_mcp"]["max"], 0.0);
  EXPECT_EQ(j["keypoints2d_px"]["all"]["max"], 0.0);
  EXPECT_TRUE(fs::exists(dir / "plots" / "joints.png"));
  // Three of the four lines: a clear error naming the file and line.
  std::ifstream in(truth);
  std::string l, three;
  for (int i = 0; i < 3 && std::getline(in, l); ++i) three += l + "\n";
  const std::string short_track = writeFile("short_cli.jsonl", three);
  EXPECT_EQ(test::run(test::bin() + " eval --truth " + truth + " --track " + short_track, &out), 2);
  EXPECT_NE(out.find("short_cli.jsonl:3"), std::string::npos) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
}
