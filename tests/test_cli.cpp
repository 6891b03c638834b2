// The digiteyes executable: help, version, the pose picture, and bad input
// (each exits non-zero with one message naming the file, field and problem).
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "tests/test_util.hpp"

using digiteyes::test::bin;
using digiteyes::test::data;
using digiteyes::test::run;

namespace {

std::string tmp(const std::string& name, const std::string& content) {
  std::string p = testing::TempDir() + "/" + name;
  std::ofstream(p) << content;
  return p;
}

std::string poseCmd(const std::string& extra) {
  return bin() + " pose --image " + data("images/table.jpg") + " --out " + testing::TempDir() +
         "/pose_out.png " + extra;
}

// Exit status must be non-zero and the one error line must contain every needle.
void expectError(const std::string& cmd, const std::vector<std::string>& needles) {
  std::string out;
  int st = run(cmd, &out);
  EXPECT_NE(st, 0) << cmd << "\n" << out;
  EXPECT_NE(out.find("error"), std::string::npos) << out;
  for (const auto& n : needles) EXPECT_NE(out.find(n), std::string::npos) << "missing '" << n << "' in: " << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << "expected one message line: " << out;
}

}  // namespace

TEST(Cli, HelpAndVersion) {
  std::string out;
  EXPECT_EQ(run(bin() + " --help", &out), 0);
  EXPECT_NE(out.find("pose"), std::string::npos);
  EXPECT_EQ(run(bin() + " --version", &out), 0);
  EXPECT_NE(out.find("digiteyes 0."), std::string::npos);
  EXPECT_NE(run(bin() + " --no-such-option", &out), 0);
  EXPECT_NE(run(bin() + " pose --bogus", &out), 0);
}

TEST(Cli, PoseDrawsTheModelOverTheImage) {
  std::string init = tmp("curl.json", R"({"state": {"index_mcp": 1.2, "index_pip": 1.0}})");
  std::string out_png = testing::TempDir() + "/pose_out.png";
  std::filesystem::remove(out_png);
  std::string out;
  ASSERT_EQ(run(poseCmd("--camera " + data("camera-640x480.yaml") + " --init " + init), &out), 0) << out;
  cv::Mat img = cv::imread(out_png), bg = cv::imread(data("images/table.jpg"));
  ASSERT_FALSE(img.empty());
  ASSERT_EQ(img.size(), bg.size());
  // The drawing changed a visible number of pixels, around the image centre
  // where the default pose puts the hand.
  cv::Mat diff;
  cv::absdiff(img, bg, diff);
  cv::cvtColor(diff, diff, cv::COLOR_BGR2GRAY);
  int changed = cv::countNonZero(diff > 30);
  EXPECT_GT(changed, 2000);
  EXPECT_GT(cv::countNonZero(diff(cv::Rect(200, 100, 240, 300)) > 30), changed / 2);
}

TEST(Cli, BadInputExitsNonZeroNamingTheProblem) {
  const std::string cam = " --camera " + data("camera-640x480.yaml");
  expectError(poseCmd("--model /no/such/model.yaml"), {"/no/such/model.yaml", "cannot open"});
  std::string syntax = tmp("syntax.yaml", "name: x\nlinks:\n  - name: [palm\n");
  expectError(poseCmd("--model " + syntax), {"syntax.yaml", "line", "YAML syntax error"});
  std::string parent = tmp("parent.yaml", "links:\n  - {name: palm, length: 80, width: [60, 70]}\n"
                                          "  - {name: f, parent: nowhere, length: 40, width: [18, 16]}\n");
  expectError(poseCmd("--model " + parent), {"parent.yaml", "link 'f'", "parent", "unknown link 'nowhere'"});
  std::string limits = tmp("limits.yaml", "links:\n  - {name: palm, length: 80, width: [60, 70]}\n"
                                          "  - {name: f, parent: palm, length: 40, width: [18, 16],\n"
                                          "     joints: [{name: f_mcp, axis: [1, 0, 0], min_deg: 90, max_deg: 0}]}\n");
  expectError(poseCmd("--model " + limits), {"limits.yaml", "joint 'f_mcp'", "min_deg", "greater than max_deg"});
  std::string nocam = tmp("nocam.yaml", "%YAML:1.0\nimage_width: 640\nimage_height: 480\n");
  expectError(poseCmd("--camera " + nocam), {"nocam.yaml", "camera_matrix", "missing"});
  std::string dof = tmp("dof.json", R"({"state": {"index_mcp": 0.3, "index_knuckle": 0.1}})");
  expectError(poseCmd(cam + " --init " + dof), {"dof.json", "state.index_knuckle", "unknown DOF name"});
  std::string badjson = tmp("bad.json", R"({"state": {"index_mcp": 0.3,)");
  expectError(poseCmd(cam + " --init " + badjson), {"bad.json", "not valid JSON"});
  expectError(bin() + " pose --image /no/img.png --out /tmp/x.png", {"/no/img.png", "cannot read image"});
}

TEST(Cli, TrackThreadsOutOfRangeExitsNonZero) {
  // --threads goes to the one-pass kernel's row bands (TrackerConfig::threads).
  expectError(bin() + " track --source synth:full-hand --threads -1", {"--threads", "1..64"});
  expectError(bin() + " track --source synth:full-hand --threads 65", {"--threads", "1..64"});
  expectError(bin() + " track --source synth:full-hand --max-width 10", {"--max-width", "64..100000"});
  expectError(bin() + " track --source synth:full-hand --ambiguity maybe", {"--ambiguity", "error or graph", "maybe"});
  expectError(bin() + " track --source synth:full-hand --coupling -1", {"--coupling", "0..100"});
  expectError(bin() + " track --source synth:full-hand --finger-search-slack 2", {"--finger-search-slack", "0..1"});
}
