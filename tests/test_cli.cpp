// The digiteyes executable: help, version, the pose picture, and bad input
// (each exits non-zero with one message naming the file, field and problem).
#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/draw.hpp"
#include "core/model.hpp"
#include "core/record.hpp"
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
  // where the default pose puts the hand; the legend of the links' colours is
  // bottom left (--no-legend: not there).
  cv::Mat diff;
  cv::absdiff(img, bg, diff);
  cv::cvtColor(diff, diff, cv::COLOR_BGR2GRAY);
  cv::Mat scratch = bg.clone();
  const cv::Rect legend =
      digiteyes::drawLinkLegend(scratch, digiteyes::loadModel(data("models/full-hand.yaml")), cv::Point(6, bg.rows - 6));
  ASSERT_FALSE(legend.empty());
  EXPECT_GT(cv::countNonZero(diff(legend) > 30), legend.area() / 2) << "no legend";
  diff(legend).setTo(0);
  int changed = cv::countNonZero(diff > 30);
  EXPECT_GT(changed, 2000);
  EXPECT_GT(cv::countNonZero(diff(cv::Rect(200, 100, 240, 300)) > 30), changed / 2);
  ASSERT_EQ(run(poseCmd("--no-legend --camera " + data("camera-640x480.yaml") + " --init " + init), &out), 0) << out;
  cv::absdiff(cv::imread(out_png), bg, diff);
  cv::cvtColor(diff, diff, cv::COLOR_BGR2GRAY);
  EXPECT_LT(cv::countNonZero(diff(legend) > 30), legend.area() / 20) << "a legend with --no-legend";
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

// Issue 18: every command as a user meets it.
namespace {

std::string freshDir(const std::string& name) {
  const std::string d = testing::TempDir() + "/" + name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

// Exit 2, the message names every needle, and the usage line follows it.
void expectUsageError(const std::string& cmd, const std::vector<std::string>& needles, const std::string& command) {
  std::string out;
  EXPECT_EQ(run(cmd, &out), 2) << cmd << "\n" << out;
  EXPECT_EQ(out.rfind("digiteyes: error: ", 0), 0u) << out;
  for (const auto& n : needles) EXPECT_NE(out.find(n), std::string::npos) << "missing '" << n << "' in: " << out;
  EXPECT_NE(out.find("usage: digiteyes " + command + " [OPTIONS]"), std::string::npos) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 2) << out;
}

}  // namespace

TEST(CliUser, CommandLineErrorsExitTwoWithTheUsageLine) {
  expectUsageError(bin() + " track --source synth:full-hand --bogus", {"--bogus"}, "track");
  expectUsageError(bin() + " track", {"--source is required"}, "track");
  expectUsageError(bin() + " eval --truth x", {"--track"}, "eval");
  std::string out;
  EXPECT_EQ(run(bin() + " nosuchcommand", &out), 2) << out;
  EXPECT_EQ(run(bin() + " track --help", &out), 0) << out;  // help is not an error
}

TEST(CliUser, InvalidNumbersAreRefusedNotReplaced) {
  const std::string t = bin() + " track --source synth:seed-curl --model " + data("models/two-finger.yaml");
  expectUsageError(t + " --iterations -7", {"--iterations", "1..100", "'-7'"}, "track");
  expectUsageError(t + " --iterations 0", {"--iterations", "'0'"}, "track");
  expectUsageError(t + " --max-frames -3", {"--max-frames", "'-3'"}, "track");
  expectUsageError(t + " --max-frames 0", {"--max-frames", "'0'"}, "track");
  expectUsageError(t + " --fov -10", {"--fov", "(1, 179)", "'-10'"}, "track");
  expectUsageError(t + " --fov nan", {"--fov", "'nan'"}, "track");
  expectUsageError(t + " --fps 0", {"--fps", "'0'"}, "track");
  expectUsageError(bin() + " detect --source synth:seed-curl --fov inf", {"--fov", "'inf'"}, "detect");
  expectUsageError(bin() + " detect --source synth:seed-curl --max-frames 1.5", {"--max-frames", "'1.5'"}, "detect");
  expectUsageError(bin() + " synth --scenario seed-curl --frames 0 --out " + testing::TempDir() + "/f0",
                   {"--frames", "'0'"}, "synth");
  expectError(bin() + " synth --scenario seed-curl --size 100000x100000 --out " + testing::TempDir() + "/big",
              {"--size", "100000x100000", "from 32 to 8192"});
  // track's capture size: the same WIDTHxHEIGHT rules as synth's.
  expectError(t + " --size 640x", {"--size", "expected WIDTHxHEIGHT", "'640x'"});
  expectError(t + " --size 16x16", {"--size", "16x16", "from 32 to 8192"});
  expectError(t + " --huber nan", {"--huber"});
  // A folder with a camera.yaml does not make a bad --fov acceptable.
  const std::string d = freshDir("cli_fov");
  ASSERT_EQ(run(bin() + " synth --scenario seed-curl --frames 2 --out " + d + "/seq"), 0);
  expectUsageError(bin() + " track --source " + d + "/seq --fov -10", {"--fov", "'-10'"}, "track");
}

TEST(CliUser, WriteFailuresAreUserErrorsAndLeaveNoEmptyFile) {
  const std::string d = freshDir("cli_write");
  ASSERT_EQ(run(bin() + " synth --scenario seed-curl --frames 2 --out " + d + "/seq"), 0);
  const std::string seq = d + "/seq", truth = seq + "/truth.jsonl";
  std::ofstream(d + "/afile") << "x";
  expectError(bin() + " track --source " + seq + " --overlay-dir " + d + "/afile", {"--overlay-dir", "is a file"});
  expectError(bin() + " track --source " + seq + " --overlay-dir /proc/no/such", {"--overlay-dir", "cannot create"});
  expectError(bin() + " pose --image " + data("images/table.jpg") + " --out " + d + "/x.xyz", {"x.xyz", "'.xyz'"});
  expectError(bin() + " metagraph --model " + data("models/two-link.yaml") + " --links a,b --out " + d + "/m.xyz",
              {"m.xyz", "'.xyz'"});
  expectError(bin() + " eval --truth " + truth + " --track " + truth + " --json " + d + "/no/such/e.json",
              {"e.json", "does not exist"});
  // A run that fails before its first line leaves no empty --out behind.
  std::string out;
  EXPECT_EQ(run(bin() + " track --source " + seq + " --out " + d + "/o.jsonl --templates-out " + d + "/no/t.yaml", &out),
            2)
      << out;
  EXPECT_NE(out.find("t.yaml"), std::string::npos) << out;
  EXPECT_FALSE(std::filesystem::exists(d + "/o.jsonl"));
}

TEST(CliUser, SynthDoesNotReplaceAUsersFrames) {
  const std::string d = freshDir("cli_synth_user");
  cv::imwrite(d + "/000000.png", cv::Mat(8, 8, CV_8UC3, cv::Scalar(9, 9, 9)));
  std::ofstream(d + "/notes.txt") << "mine";
  expectError(bin() + " synth --scenario seed-curl --frames 2 --out " + d, {"--out", "--force", "sequence.json"});
  EXPECT_EQ(cv::imread(d + "/000000.png").cols, 8);  // untouched
  std::string out;
  EXPECT_EQ(run(bin() + " synth --scenario seed-curl --frames 2 --force --out " + d, &out), 0) << out;
  EXPECT_EQ(cv::imread(d + "/000000.png").cols, 640);
  EXPECT_TRUE(std::filesystem::exists(d + "/notes.txt"));
  // A synth folder is re-rendered without --force.
  EXPECT_EQ(run(bin() + " synth --scenario seed-curl --frames 3 --out " + d, &out), 0) << out;
}

TEST(CliUser, TrackUsesTheSynthFoldersModel) {
  const std::string d = freshDir("cli_folder_model");
  ASSERT_EQ(run(bin() + " synth --scenario seed-curl --frames 4 --out " + d + "/seq"), 0);
  std::string out;
  ASSERT_EQ(run(bin() + " track --source " + d + "/seq --out " + d + "/t.jsonl --quiet", &out), 0) << out;
  std::ifstream in(d + "/t.jsonl");
  std::string line;
  ASSERT_TRUE(std::getline(in, line));
  EXPECT_NE(line.find("\"index_mcp\""), std::string::npos) << line;
  EXPECT_EQ(line.find("\"ring_mcp\""), std::string::npos) << "tracked with the full hand: " << line;
  EXPECT_EQ(run(bin() + " eval --truth " + d + "/seq/truth.jsonl --track " + d + "/t.jsonl", &out), 0) << out;
}

TEST(CliUser, LibraryNoiseIsFoldedIntoOneMessage) {
  const std::string d = freshDir("cli_noise");
  // A video cut short (FFmpeg: "moov atom not found") and a corrupt PNG frame (libpng: "libpng error").
  ASSERT_EQ(run(bin() + " synth --scenario seed-curl --frames 3 --out " + d + "/seq"), 0);
  {
    std::ifstream in(d + "/seq/000001.png", std::ios::binary);
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::ofstream(d + "/seq/000001.png", std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  }
  std::string out;
  EXPECT_EQ(run(bin() + " track --source " + d + "/seq --quiet --out " + d + "/t.jsonl", &out), 0) << out;
  EXPECT_EQ(out.find("libpng"), std::string::npos) << out;
  EXPECT_NE(out.find("000001.png"), std::string::npos) << out;
  std::ofstream(d + "/cut.mp4", std::ios::binary) << std::string("\0\0\0\x18" "ftypmp42", 12) << std::string(4000, 'x');
  EXPECT_EQ(run(bin() + " track --source " + d + "/cut.mp4 --fov 40", &out), 2) << out;
  EXPECT_EQ(out.find("moov"), std::string::npos) << out;
  EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << out;
}

// `digiteyes fit`: a rendered sequence's own 2D keypoints (its truth, the same
// model and camera) give back its keypoints and its 3D hand; a lost line stays
// lost; bad input names what is wrong and leaves no output.
TEST(CliUser, FitGivesBackTheHandOfARenderedSequencesKeypoints) {
  const std::string d = freshDir("cli_fit");
  ASSERT_EQ(run(bin() + " synth --scenario full-hand --frames 5 --out " + d + "/seq"), 0);
  const std::string seq = d + "/seq";
  // The truth's lines, and a lost one between them.
  std::ifstream in(seq + "/truth.jsonl");
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 5u);
  lines.insert(lines.begin() + 2, R"({"frame": 99, "t": 0, "lost": true})");
  {
    std::ofstream o(d + "/kp.jsonl");
    for (const auto& l : lines) o << l << "\n";
  }
  std::string out;
  ASSERT_EQ(run(bin() + " fit --keypoints " + d + "/kp.jsonl --camera " + seq + "/camera.yaml --model " + seq +
                    "/model.yaml --out " + d + "/fit.jsonl",
                &out),
            0)
      << out;
  EXPECT_NE(out.find("6 lines, 5 fitted, 1 lost"), std::string::npos) << out;
  const auto truth = digiteyes::readJsonLines(seq + "/truth.jsonl");
  const auto fit = digiteyes::readJsonLines(d + "/fit.jsonl");
  ASSERT_EQ(fit.size(), 6u);
  EXPECT_TRUE(fit[2].lost);
  EXPECT_EQ(fit[2].frame, 99);
  for (size_t i = 0, k = 0; i < fit.size(); ++i) {
    if (i == 2) continue;
    const auto& f = fit[i];
    const auto& t = truth[k++];
    ASSERT_FALSE(f.lost) << "line " << i;
    EXPECT_EQ(f.frame, t.frame);
    EXPECT_LT(f.residual, 1.0) << "line " << i;
    ASSERT_EQ(f.keypoints2d.size(), 21u);
    double worst2 = 0, worst3 = 0;
    for (const auto& [name, p] : f.keypoints2d) worst2 = std::max(worst2, (p - *t.keypoint2d(name)).norm());
    for (const auto& [name, p] : f.keypoints3d) worst3 = std::max(worst3, (p - *t.keypoint3d(name)).norm());
    EXPECT_LT(worst2, 2.0) << "line " << i << ": a keypoint is " << worst2 << " px from the truth";
    EXPECT_LT(worst3, 10.0) << "line " << i << ": a keypoint is " << worst3 << " mm from the truth";
  }
  // Bad input: no camera, a malformed line, a missing file; none leaves an output.
  expectError(bin() + " fit --keypoints " + d + "/kp.jsonl --out " + d + "/x.jsonl", {"--camera", "--fov", "--size"});
  std::ofstream(d + "/bad.jsonl") << lines[0] << "\n{\"frame\": 1,\n";
  expectError(bin() + " fit --keypoints " + d + "/bad.jsonl --fov 60 --size 640x480 --out " + d + "/x.jsonl",
              {"bad.jsonl:2"});
  expectError(bin() + " fit --keypoints " + d + "/none.jsonl --fov 60 --size 640x480 --out " + d + "/x.jsonl",
              {"none.jsonl"});
  expectError(bin() + " fit --keypoints " + d + "/kp.jsonl --fov 60 --size 640 --out " + d + "/x.jsonl",
              {"--size", "'640'"});
  EXPECT_FALSE(std::filesystem::exists(d + "/x.jsonl"));
}
