// `digiteyes detect` and the detector in `digiteyes track` as a user meets
// them: frames without a hand, missing or corrupt model files, bad options,
// the 3D fit scored by `digiteyes eval`, and `--detector off` giving the same
// lines as the detector left on where the tracker never loses the hand.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <nlohmann/json.hpp>

#include "tests/test_util.hpp"

using digiteyes::test::bin;
using digiteyes::test::data;
using digiteyes::test::run;

namespace {

std::string tmpDir(const std::string& name) {
  const std::string d = testing::TempDir() + "/detect_cli_" + name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

std::vector<nlohmann::json> lines(const std::string& path) {
  std::vector<nlohmann::json> v;
  std::ifstream f(path);
  for (std::string l; std::getline(f, l);) v.push_back(nlohmann::json::parse(l));
  return v;
}

// Exit 2 and one message line holding every needle (a command-line error
// adds the usage line).
void expectError(const std::string& cmd, const std::vector<std::string>& needles) {
  std::string out;
  const int st = run(cmd + " --quiet", &out);
  EXPECT_EQ(st, 2) << cmd << "\n" << out;
  for (const auto& n : needles) EXPECT_NE(out.find(n), std::string::npos) << "missing '" << n << "' in: " << out;
  const bool usage = out.find("\nusage: digiteyes ") != std::string::npos;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), usage ? 2 : 1) << "expected one message line: " << out;
}

// A synth folder rendered once per test binary run.
std::string synthFolder(const std::string& scenario, int frames) {
  const std::string d = testing::TempDir() + "/detect_cli_synth_" + scenario + "_" + std::to_string(frames);
  const std::string why =
      digiteyes::test::sharedSynthFolder(d, "--scenario " + scenario + " --frames " + std::to_string(frames));
  EXPECT_EQ(why, "");
  return d;
}

TEST(DetectCli, ATableHasNoHand) {
  const std::string d = tmpDir("table");
  std::string out;
  ASSERT_EQ(run(bin() + " detect --source " + data("images/table.jpg") + " --out " + d + "/k.jsonl --overlay-dir " +
                    d + "/ov",
                &out),
            0)
      << out;
  const auto l = lines(d + "/k.jsonl");
  ASSERT_EQ(l.size(), 1u);
  EXPECT_TRUE(l[0]["lost"].get<bool>());
  EXPECT_LT(l[0]["presence"].get<double>(), 0.5);
  EXPECT_TRUE(l[0]["keypoints2d"].empty());
  EXPECT_TRUE(std::filesystem::exists(d + "/ov/000000.png"));
  EXPECT_NE(out.find("hand found in 0"), std::string::npos) << out;
}

TEST(DetectCli, TrackWithoutInitOnAFrameWithoutAHandSaysSo) {
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60",
              {"table.jpg", "found no hand", "--init"});
  // With the detector off there is nothing to start from.
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --detector off",
              {"no initial pose", "--init"});
}

TEST(DetectCli, MissingOrCorruptModelsNameTheFile) {
  expectError(bin() + " detect --source " + data("images/table.jpg") + " --detector-models /nonexistent/models",
              {"/nonexistent/models/palm_detection.onnx", "not found", "convert-hand-models"});
  const std::string d = tmpDir("corrupt");
  std::filesystem::copy_file(data("models/mediapipe-hands/palm_detection.onnx"), d + "/palm_detection.onnx");
  std::ofstream(d + "/hand_landmark.onnx") << "garbage, not a network";
  expectError(bin() + " detect --source " + data("images/table.jpg") + " --detector-models " + d,
              {d + "/hand_landmark.onnx", "convert-hand-models"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --detector-models " + d,
              {d + "/hand_landmark.onnx"});
}

// The shipped networks by name (--detector-models full / lite / 2020): each
// reads the same frame its own way; 2020 is the default's reading; a name
// that is not one of them is a folder, and a missing one is named.
TEST(DetectCli, ShippedNetworksByName) {
  const std::string s = synthFolder("stop-gesture", 1);
  const std::string d = tmpDir("names");
  std::map<std::string, double> presence;
  for (const std::string name : {"", "2020", "full", "lite"}) {
    const std::string out = d + "/k" + name + ".jsonl";
    std::string log;
    ASSERT_EQ(run(bin() + " detect --source " + s + (name.empty() ? "" : " --detector-models " + name) +
                      " --out " + out + " --quiet",
                  &log),
              0)
        << name << ": " << log;
    const auto l = lines(out);
    ASSERT_EQ(l.size(), 1u) << name;
    presence[name] = l[0]["presence"].get<double>();
  }
  EXPECT_EQ(presence[""], presence["2020"]) << "2020 is the default";
  EXPECT_NE(presence["full"], presence["2020"]);
  EXPECT_NE(presence["lite"], presence["2020"]);
  EXPECT_NE(presence["lite"], presence["full"]);
  expectError(bin() + " detect --source " + s + " --detector-models fulll", {"fulll/palm_detection.onnx", "not found"});
}

TEST(DetectCli, BadOptions) {
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --detector maybe",
              {"--detector", "on or off", "maybe"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --init detect --detector off",
              {"--init detect", "--detector is off"});
  expectError(bin() + " detect --source " + data("images/table.jpg") + " --max-frames -3", {"--max-frames"});
  expectError(bin() + " detect --source " + data("images/table.jpg") + " --fov -10", {"--fov"});
  expectError(bin() + " detect --source /nonexistent/video.mp4", {"/nonexistent/video.mp4"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --detector-wait soon",
              {"--detector-wait", "0..10000 ms or frame", "soon"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --detector-wait 20000",
              {"--detector-wait", "20000"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --fit-select-within -0.1",
              {"--fit-select-within", "0..10", "-0.1"});
  expectError(bin() + " live --source " + data("images/table.jpg") + " --fov 60 --fit-select-within lots",
              {"--fit-select-within", "a fraction in 0..10", "lots"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --max-fit-share 2",
              {"--max-fit-share", "a share in 0..1", "2"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --start-presence -1",
              {"--start-presence", "a presence in 0..1", "-1"});
  expectError(bin() + " live --source " + data("images/table.jpg") + " --fov 60 --side-window many",
              {"--side-window", "many"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --recrop-depth-ratio 0.5",
              {"--recrop-depth-ratio", "0 (off) or a ratio in (1, 10]", "0.5"});
  expectError(bin() + " live --source " + data("images/table.jpg") + " --fov 60 --recrop-depth-ratio nan",
              {"--recrop-depth-ratio", "nan"});
  expectError(bin() + " track --source " + data("images/table.jpg") + " --fov 60 --recrop-depth-ratio 1",
              {"--recrop-depth-ratio", "(1, 10]", "'1'"});
}

// seed-curl's hand has two fingers and a palm whose rotation the model holds
// fixed: the detector reads a five-fingered hand into it, which the model's
// fit misses by about 0.15 of the hand's size (a real hand's fit: 0.01-0.09,
// docs/detection.md "A fit the model cannot make"). Such a fit does not start
// the tracker, and the summary says why; allowed (--max-fit-share 0) it starts
// a track that is wrong from its first frame.
TEST(DetectCli, AFitTheModelCannotMakeDoesNotStartTheTracker) {
  const std::string seq = synthFolder("seed-curl", 12), d = tmpDir("unfit");
  std::string out;
  // Never started: exit 2, as on a video without a hand, every line lost.
  // (--start-presence 0: the detections' presence, 0.5-0.99 here, not judged.)
  ASSERT_EQ(run(bin() + " track --source " + seq + " --init detect --start-presence 0 --out " + d + "/t.jsonl", &out),
            2)
      << out;
  EXPECT_NE(out.find("found no hand to start from in 12 frames (last: "), std::string::npos) << out;
  const auto l = lines(d + "/t.jsonl");
  ASSERT_EQ(l.size(), 12u);
  int refused = 0;
  for (const auto& r : l) {
    EXPECT_TRUE(r["lost"].get<bool>());
    for (const auto& e : r["events"])
      refused += e.get<std::string>().find("the model does not fit the detected hand") != std::string::npos;
  }
  EXPECT_GE(refused, 3) << out;
  EXPECT_NE(out.find("did not start (last frame: the model does not fit the detected hand (RMS"), std::string::npos)
      << out;
  ASSERT_EQ(run(bin() + " track --source " + seq + " --init detect --start-presence 0 --max-fit-share 0 --out " + d +
                    "/any.jsonl",
                &out),
            0)
      << out;
  const auto a = lines(d + "/any.jsonl");
  ASSERT_EQ(a.size(), 12u);
  EXPECT_FALSE(a.back()["lost"].get<bool>()) << out;
  ASSERT_EQ(run(bin() + " eval --truth " + seq + "/truth.jsonl --track " + d + "/any.jsonl --json " + d + "/e.json",
                &out),
            0)
      << out;
  std::ifstream ej(d + "/e.json");
  const auto e = nlohmann::json::parse(ej);
  EXPECT_GT(e["keypoints2d_px"]["all"]["median"].get<double>(), 25.0);  // the track it starts is off the hand
}

// The detector alone on a synthetic sequence, with the 3D fit from the
// folder's camera and model: every frame found, and `digiteyes eval` scores
// it (keypoints and state) like a track.
TEST(DetectCli, DetectorAloneIsScoredByEval) {
  const std::string s = synthFolder("full-hand", 12);
  const std::string d = tmpDir("alone");
  std::string out;
  ASSERT_EQ(run(bin() + " detect --source " + s + " --out " + d + "/k.jsonl --quiet", &out), 0) << out;
  const auto l = lines(d + "/k.jsonl");
  ASSERT_EQ(l.size(), 12u);
  for (const auto& r : l) {
    EXPECT_FALSE(r["lost"].get<bool>()) << r["frame"];
    EXPECT_EQ(r["keypoints2d"].size(), 21u);
    EXPECT_EQ(r["state"].size(), 28u);  // the fit to the folder's full-hand model
    EXPECT_EQ(r["keypoints3d"].size(), 21u);
    EXPECT_GT(r["handedness"].get<double>(), 0.5);  // the renderer's right hand
  }
  ASSERT_EQ(run(bin() + " eval --truth " + s + "/truth.jsonl --track " + d + "/k.jsonl --json " + d + "/e.json", &out),
            0)
      << out;
  std::ifstream f(d + "/e.json");
  const nlohmann::json e = nlohmann::json::parse(f);
  EXPECT_EQ(e["lost_frames"].get<int>(), 0);
}

// --detector-flip reaches the detector from `detect` and `track`: other
// keypoints than without it (the mirrored crop's reading is averaged in),
// every line still a hand with 21 finite keypoints.
TEST(DetectCli, DetectorFlipChangesTheReadingInDetectAndTrack) {
  const std::string s = synthFolder("full-hand", 12);
  const std::string d = tmpDir("flip");
  std::string out;
  ASSERT_EQ(run(bin() + " detect --source " + s + " --max-frames 3 --out " + d + "/plain.jsonl --quiet", &out), 0) << out;
  ASSERT_EQ(run(bin() + " detect --source " + s + " --max-frames 3 --detector-flip --out " + d + "/flip.jsonl --quiet",
                &out),
            0)
      << out;
  const auto a = lines(d + "/plain.jsonl"), b = lines(d + "/flip.jsonl");
  ASSERT_EQ(a.size(), 3u);
  ASSERT_EQ(b.size(), 3u);
  double moved = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_FALSE(b[i]["lost"].get<bool>()) << i;
    ASSERT_EQ(b[i]["keypoints2d"].size(), 21u);
    for (const auto& [name, p] : b[i]["keypoints2d"].items()) {
      ASSERT_TRUE(std::isfinite(p[0].get<double>()) && std::isfinite(p[1].get<double>())) << name;
      const auto& q = a[i]["keypoints2d"][name];
      moved = std::max(moved, std::hypot(p[0].get<double>() - q[0].get<double>(), p[1].get<double>() - q[1].get<double>()));
    }
  }
  EXPECT_GT(moved, 0.5) << "--detector-flip did not change the detector's keypoints";
  ASSERT_EQ(run(bin() + " track --source " + s + " --init detect --max-frames 3 --detector-flip --out " + d +
                    "/track.jsonl --quiet",
                &out),
            0)
      << out;
  const auto t = lines(d + "/track.jsonl");
  ASSERT_EQ(t.size(), 3u);
  for (const auto& r : t) EXPECT_EQ(r["keypoints2d"].size(), 21u);
}

// --realtime: a folder delivered at its frame rate, as a camera delivers
// frames (the run is live: the ring drops rather than waits, and the tracker
// does not wait for the detector as it does for a file), and the camera's
// default --detector-wait (frame): on the frames handed to the detector
// (every 2nd) the tracker waits for that frame's detection as long as the
// two 200 ms frame periods of the cycle leave, so about half the lines use an older frame's
// detection (through the motion model); with --detector-wait 0 nearly all do.
TEST(DetectCli, RealtimeFolderIsACameraAndTheTrackerWaitsWithinTheFramePeriod) {
  const std::string s = synthFolder("full-hand", 12);
  const std::string d = tmpDir("realtime");
  // 5 frames/s: a detection (tens of ms even on a loaded machine) fits in the period.
  auto aged = [&](const std::string& wait, std::string* log) {
    const std::string o = d + "/w" + wait + ".jsonl";
    const auto t0 = std::chrono::steady_clock::now();
    EXPECT_EQ(run(bin() + " track --source " + s + " --init detect --realtime --fps 5 " +
                      (wait.empty() ? "" : "--detector-wait " + wait + " ") + "--out " + o,
                  log),
              0)
        << *log;
    const double s_wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    EXPECT_GE(s_wall, 2.2) << "12 frames at 5 frames/s took " << s_wall << " s";
    int n = 0, old = 0;
    for (const auto& r : lines(o)) {
      ++n;
      for (const auto& e : r.value("events", nlohmann::json::array()))
        if (e.is_string() && e.get<std::string>().find("through the motion model") != std::string::npos) {
          ++old;
          break;
        }
    }
    EXPECT_GE(n, 10) << "lines";
    return n > 0 ? static_cast<double>(old) / n : 1.0;
  };
  std::string log;
  const double within = aged("", &log);
  EXPECT_NE(log.find("latest-wins"), std::string::npos) << log;
  EXPECT_LE(within, 0.67) << log;  // the odd frames, and the first turn frame before the period is known
  EXPECT_GE(aged("0", &log), 0.8) << log;
}

// Where the tracker never loses the hand (seed-curl, the report's
// experiment), the detector never runs: --detector on and off give the same
// states, keypoints and visibility, line for line.
TEST(DetectCli, DetectorOffIsThePureMethod) {
  const std::string s = synthFolder("seed-curl", 80);
  const std::string d = tmpDir("onoff");
  std::string out;
  ASSERT_EQ(run(bin() + " track --source " + s + " --out " + d + "/on.jsonl --quiet", &out), 0) << out;
  ASSERT_EQ(run(bin() + " track --source " + s + " --detector off --out " + d + "/off.jsonl --quiet", &out), 0) << out;
  const auto on = lines(d + "/on.jsonl"), off = lines(d + "/off.jsonl");
  ASSERT_EQ(on.size(), 80u);
  ASSERT_EQ(off.size(), on.size());
  for (size_t i = 0; i < on.size(); ++i) {
    EXPECT_FALSE(off[i]["lost"].get<bool>()) << i;
    for (const char* k : {"state", "keypoints2d", "keypoints3d", "links", "visibility_order", "lost", "residual"})
      EXPECT_EQ(on[i][k], off[i][k]) << "frame " << i << ": " << k;
  }
}

// The detector thread's look-ahead on a file (session_parts.hpp EvidenceFeed):
// frames are handed over while the tracker is on the frames before them, and
// the lines are those of the run that hands each over only when the tracker
// gets to it (every hand-over is decided two frames before its own either way).
// Clutter: the detector loses its own crop there and takes the tracker's
// (a hand-over's crop decided at its own frame instead changes the lines from
// frame 72 on).
TEST(DetectCli, TheDetectorsLookAheadLeavesTheLinesAsTheyAre) {
  const std::string s = synthFolder("clutter", 240);
  const std::string d = tmpDir("ahead");
  const auto count = [](const std::string& out) {
    const size_t at = out.find(" handed over ahead");
    if (at == std::string::npos) return -1L;
    const size_t from = out.rfind(' ', at - 1);
    return std::stol(out.substr(from + 1, at - from - 1));
  };
  // The default (evidence on every other frame), and on every frame: there
  // frames 1 and 2 are both turns, and frame 2 once went to the detector
  // before frame 1 (the lines differed from frame 3 on).
  for (const std::string every : {"", " --detect-every 1"}) {
    SCOPED_TRACE(every.empty() ? "default" : every);
    const std::string cmd = bin() + " track --source " + s + " --init detect --max-frames 90" + every;
    std::string ahead, turns;
    ASSERT_EQ(run(cmd + " --out " + d + "/ahead.jsonl", &ahead), 0) << ahead;
    ASSERT_EQ(run(cmd + " --no-detector-ahead --out " + d + "/turns.jsonl", &turns), 0) << turns;
    EXPECT_GT(count(ahead), 0) << "a PNG folder decodes faster than the tracker tracks: " << ahead;
    EXPECT_EQ(count(turns), 0) << turns;
    const auto a = lines(d + "/ahead.jsonl"), t = lines(d + "/turns.jsonl");
    ASSERT_EQ(a.size(), 90u);
    ASSERT_EQ(t.size(), a.size());
    for (size_t i = 0; i < a.size(); ++i)
      for (const char* k : {"state", "keypoints2d", "keypoints3d", "links", "lost", "confidence", "residual",
                            "evidence_px", "presence", "events"})
        EXPECT_EQ(a[i].value(k, nlohmann::json()), t[i].value(k, nlohmann::json())) << "frame " << i << ": " << k;
  }
}

// Two networks (docs/detection.md "Two networks"): the start and the
// re-acquisitions from --detector-models' (2020 by default), the keypoint
// evidence from --evidence-models' (full by default; `same`: the
// --detector-models ones, the default when those are chosen). Each choice
// changes the lines only where it should: the start is the same whatever the
// evidence networks; a missing evidence network is named before any frame.
TEST(DetectCli, TheEvidenceNetworksAreTheirOwnChoice) {
  const std::string s = synthFolder("stop-gesture", 24);
  const std::string d = tmpDir("evidence_models");
  std::map<std::string, std::vector<nlohmann::json>> l;
  for (const auto& [name, opts] : std::vector<std::pair<std::string, std::string>>{
           {"default", ""},
           {"full", " --evidence-models full"},
           {"same", " --evidence-models same"},
           {"2020", " --evidence-models 2020"},
           {"lite", " --detector-models lite"},
           {"lite-same", " --detector-models lite --evidence-models same"},
           {"lite-full", " --detector-models lite --evidence-models full"}}) {
    std::string log;
    ASSERT_EQ(run(bin() + " track --source " + s + " --init detect --no-detector-ahead --out " + d + "/" + name +
                      ".jsonl --quiet" + opts,
                  &log),
              0)
        << name << ": " << log;
    l[name] = lines(d + "/" + name + ".jsonl");
    ASSERT_EQ(l[name].size(), 24u) << name;
  }
  const auto same = [&](const std::string& a, const std::string& b) {
    for (size_t i = 0; i < l[a].size(); ++i)
      for (const char* k : {"state", "keypoints2d", "evidence_px", "presence", "lost"})
        if (l[a][i].value(k, nlohmann::json()) != l[b][i].value(k, nlohmann::json())) return false;
    return true;
  };
  EXPECT_TRUE(same("default", "full")) << "the full network is the default evidence";
  EXPECT_TRUE(same("same", "2020")) << "same: the default --detector-models, 2020";
  EXPECT_TRUE(same("lite", "lite-same")) << "chosen --detector-models are the evidence too";
  EXPECT_FALSE(same("default", "same")) << "the evidence networks change the track";
  EXPECT_FALSE(same("lite", "lite-full"));
  // The start (from --detector-models' networks) is the same whatever the evidence's.
  for (const std::string n : {"full", "same"}) {
    ASSERT_FALSE(l[n][0]["lost"].get<bool>()) << n;
  }
  EXPECT_EQ(l["full"][0]["events"], l["same"][0]["events"]);
  expectError(bin() + " track --source " + s + " --init detect --evidence-models /nonexistent/ev",
              {"/nonexistent/ev/palm_detection.onnx", "not found"});
  // Also where the evidence is not used (the folder's truth starts the track).
  expectError(bin() + " track --source " + s + " --evidence-models /nonexistent/ev",
              {"/nonexistent/ev/palm_detection.onnx", "not found"});
  // live (no --quiet): named before the window opens.
  std::string log;
  EXPECT_EQ(run(bin() + " live --source " + s + " --evidence-models fulll", &log), 2) << log;
  EXPECT_NE(log.find("fulll/palm_detection.onnx: palm detection model file not found"), std::string::npos) << log;
}

// Outputs never destroy inputs (issue 18 item 2, for detect and track): an
// overlay folder or an output file in the source folder, or equal to a file
// the run reads, is refused before anything is written.
TEST(DetectCli, OutputsNeverOverwriteInputs) {
  const std::string s = synthFolder("full-hand", 12);
  const auto before = std::filesystem::last_write_time(s + "/000000.png");
  const auto truth_size = std::filesystem::file_size(s + "/truth.jsonl");
  expectError(bin() + " detect --source " + s + " --overlay-dir " + s, {"--overlay-dir", "would overwrite", s});
  expectError(bin() + " detect --source " + s + " --overlay-dir " + s + "/sub", {"--overlay-dir", "would overwrite"});
  expectError(bin() + " track --source " + s + " --overlay-dir " + s + "/.", {"--overlay-dir", "would overwrite"});
  expectError(bin() + " track --source " + s + " --out " + s + "/truth.jsonl", {"--out", "would overwrite"});
  expectError(bin() + " track --source " + s + " --out " + data("camera-640x480.yaml") + " --camera " +
                  data("camera-640x480.yaml"),
              {"--out", "would overwrite"});
  expectError(bin() + " detect --source " + data("images/table.jpg") + " --out " + data("images/table.jpg"),
              {"--out", "would overwrite"});
  // A folder holding an input file is refused too.
  expectError(bin() + " detect --source " + data("images/table.jpg") + " --overlay-dir " + data("images"),
              {"--overlay-dir", "would overwrite"});
  EXPECT_EQ(std::filesystem::last_write_time(s + "/000000.png"), before);
  EXPECT_EQ(std::filesystem::file_size(s + "/truth.jsonl"), truth_size);
  EXPECT_FALSE(std::filesystem::exists(s + "/sub"));
}

}  // namespace
