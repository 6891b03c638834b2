// Camera calibration (`digiteyes calibrate`): chessboard views rendered by the
// ground-truth board renderer with a known camera and distortion must give back
// fx, fy, cx, cy within 1% and predict held-out views to under 0.5 px; the view
// selector takes steady, sharp, different views only; bad input fails with one
// clear message and leaves no calibration file.
#include <unistd.h>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/calib/calibration.hpp"
#include "core/synth/board_render.hpp"
#include "core/camera.hpp"
#include "core/error.hpp"
#include "tests/test_util.hpp"

using namespace digiteyes;
using namespace digiteyes::calib;
namespace fs = std::filesystem;
using digiteyes::test::bin;
using digiteyes::test::run;

namespace {

// The camera the views are rendered with: a wide webcam with strong barrel
// distortion, fx != fy and an off-centre principal point, so nothing is a default.
Camera trueCamera(int w = 640, int h = 480) {
  Camera c;
  c.width = w;
  c.height = h;
  const double s = w / 640.0;
  c.fx = 560 * s;
  c.fy = 566 * s;
  c.cx = 326.5 * s;
  c.cy = 236.0 * s;
  c.k1 = -0.28;
  c.k2 = 0.09;
  c.p1 = 0.0008;
  c.p2 = -0.0012;
  c.k3 = 0;
  return c;
}

ChessboardSpec boardSpec() {
  ChessboardSpec b;
  b.inner_cols = 9;
  b.inner_rows = 6;
  b.square_mm = 25;
  b.margin_mm = 20;
  return b;
}

BoardGeometry geometry(const ChessboardSpec& b) {
  BoardGeometry g;
  g.cols = b.inner_cols;
  g.rows = b.inner_rows;
  g.square_mm = b.square_mm;
  return g;
}

// A random pose with the whole board (outer squares and some paper) in the image:
// centre anywhere in the image, 350-700 mm away, tilted up to 45 degrees.
Eigen::Isometry3d randomPose(const Camera& cam, const ChessboardSpec& b, std::mt19937& rng,
                             double max_tilt_deg = 45) {
  std::uniform_real_distribution<double> u(0, 1);
  const double s = b.square_mm;
  const Eigen::Vector3d centre_board((b.inner_cols - 1) * s / 2, (b.inner_rows - 1) * s / 2, 0);
  for (int attempt = 0; attempt < 10000; ++attempt) {
    const double az = 2 * M_PI * u(rng);
    const double tilt = max_tilt_deg * M_PI / 180 * std::sqrt(u(rng));
    const double spin = (u(rng) - 0.5) * 40 * M_PI / 180;
    Eigen::Matrix3d R = (Eigen::AngleAxisd(tilt, Eigen::Vector3d(std::cos(az), std::sin(az), 0)) *
                         Eigen::AngleAxisd(spin, Eigen::Vector3d::UnitZ()))
                            .toRotationMatrix();
    Eigen::Vector2d px(u(rng) * cam.width, u(rng) * cam.height);
    const double z = 350 + 350 * u(rng);
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = R;
    T.translation() = cam.unproject(px) * z - R * centre_board;
    // The outer squares' corners plus a few mm of paper must be in the image.
    bool ok = true;
    const double m = 8;
    for (double X : {-s - m, b.inner_cols * s + m})
      for (double Y : {-s - m, b.inner_rows * s + m}) {
        Eigen::Vector3d p = T * Eigen::Vector3d(X, Y, 0);
        if (p.z() < 100) {
          ok = false;
          continue;
        }
        Eigen::Vector2d w = cam.project(p);
        ok = ok && w.x() > 4 && w.y() > 4 && w.x() < cam.width - 5 && w.y() < cam.height - 5;
      }
    if (ok) return T;
  }
  ADD_FAILURE() << "no pose found";
  return Eigen::Isometry3d::Identity();
}

// A camera image: the exact render, a little optical blur and sensor noise.
cv::Mat renderView(const Camera& cam, const ChessboardSpec& b, const Eigen::Isometry3d& T,
                   uint64_t seed, int supersample = 4) {
  BoardRenderOptions opt;
  opt.supersample = supersample;
  cv::Mat img = renderChessboard(cam, b, T, opt);
  cv::Mat f;
  img.convertTo(f, CV_32F);
  cv::GaussianBlur(f, f, cv::Size(0, 0), 0.5);
  cv::Mat noise(f.size(), CV_32F);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, 2.0);
  f += noise;
  f.convertTo(img, CV_8U);
  return img;
}

// Every folder of a run under one per-process folder (ctest runs tests of several
// build trees at once), removed when the process ends.
const fs::path& runDir() {
  static struct Dir {
    fs::path path =
        fs::path(testing::TempDir()) / ("digiteyes_calib_" + std::to_string(::getpid()));
    ~Dir() {
      std::error_code ec;
      fs::remove_all(path, ec);
    }
  } dir;
  return dir.path;
}

fs::path freshDir(const std::string& name) {
  fs::path d = runDir() / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

std::string viewName(int i) {
  char b[32];
  std::snprintf(b, sizeof b, "view_%03d.png", i);
  return b;
}

// Writes n random views into dir; returns their poses.
std::vector<Eigen::Isometry3d> writeViews(const fs::path& dir, int n, uint32_t seed,
                                          int first_index = 0) {
  const Camera cam = trueCamera();
  const ChessboardSpec b = boardSpec();
  std::mt19937 rng(seed);
  std::vector<Eigen::Isometry3d> poses;
  for (int i = 0; i < n; ++i) {
    poses.push_back(randomPose(cam, b, rng));
    cv::imwrite((dir / viewName(first_index + i)).string(),
                renderView(cam, b, poses.back(), seed * 1000 + i));
  }
  return poses;
}

std::string calibrateCmd(const fs::path& source, const std::string& out,
                         const std::string& extra = "") {
  return bin() + " calibrate --source " + source.string() + " --board 9x6 --square 25 --out " +
         out + " " + extra;
}

// No calibration file and no temporary left beside where it would have gone.
void expectNoOutput(const fs::path& out) {
  EXPECT_FALSE(fs::exists(out)) << out;
  for (const auto& e : fs::directory_iterator(out.parent_path()))
    EXPECT_EQ(e.path().filename().string().find("partial"), std::string::npos) << e.path();
}

void expectError(const std::string& cmd, const std::vector<std::string>& needles,
                 const fs::path& out) {
  std::string text;
  int st = run(cmd, &text);
  EXPECT_EQ(st, 2) << cmd << "\n" << text;
  size_t at = text.find("digiteyes: error: ");
  ASSERT_NE(at, std::string::npos) << text;
  std::string line = text.substr(at, text.find('\n', at) - at);
  for (const auto& n : needles)
    EXPECT_NE(line.find(n), std::string::npos) << "missing '" << n << "' in: " << line;
  expectNoOutput(out);
}

double relErr(double a, double b) { return std::abs(a - b) / std::abs(b); }

}  // namespace

// The renderer is the ground truth only if its board lands where Camera::project
// says: detected corners of a render sit on the projected corners.
TEST(BoardRender, CornersLandWhereTheCameraProjectsThem) {
  const Camera cam = trueCamera();
  const ChessboardSpec b = boardSpec();
  std::mt19937 rng(7);
  const auto truth = chessboardCorners(b);
  for (int k = 0; k < 3; ++k) {
    Eigen::Isometry3d T = randomPose(cam, b, rng);
    BoardDetection d =
        detectChessboard(renderView(cam, b, T, 99 + k), {b.inner_cols, b.inner_rows});
    ASSERT_TRUE(d.found);
    double same = 0, reversed = 0;
    const size_t n = truth.size();
    for (size_t i = 0; i < n; ++i) {
      Eigen::Vector2d p(d.corners[i].x, d.corners[i].y);
      same += (p - cam.project(T * truth[i])).squaredNorm();
      reversed += (p - cam.project(T * truth[n - 1 - i])).squaredNorm();
    }
    const double rms = std::sqrt(std::min(same, reversed) / n);
    EXPECT_LT(rms, 0.15) << "view " << k;
    EXPECT_GT(d.edge_width_px, 0.5);
    EXPECT_LT(d.edge_width_px, 3.0);
  }
}

// Frames above DetectionConfig::max_detect_side_px are searched downscaled and
// refined at full size: the corners must still be full-resolution accurate.
TEST(BoardRender, LargeFramesAreRefinedAtFullResolution) {
  const Camera cam = trueCamera(1280, 960);
  const ChessboardSpec b = boardSpec();
  std::mt19937 rng(17);
  const auto truth = chessboardCorners(b);
  Eigen::Isometry3d T = randomPose(cam, b, rng, 30);
  BoardDetection d = detectChessboard(renderView(cam, b, T, 42, 2), {b.inner_cols, b.inner_rows});
  ASSERT_TRUE(d.found);
  double same = 0, reversed = 0;
  const size_t n = truth.size();
  for (size_t i = 0; i < n; ++i) {
    Eigen::Vector2d p(d.corners[i].x, d.corners[i].y);
    same += (p - cam.project(T * truth[i])).squaredNorm();
    reversed += (p - cam.project(T * truth[n - 1 - i])).squaredNorm();
  }
  EXPECT_LT(std::sqrt(std::min(same, reversed) / n), 0.15);
}

TEST(Calibrate, RecoversKnownIntrinsicsAndPredictsHeldOutViews) {
  const Camera truth = trueCamera();
  const ChessboardSpec b = boardSpec();
  fs::path views = freshDir("calib_views");
  fs::path outdir = freshDir("calib_out");
  writeViews(views, 24, 11);
  const std::string out = (outdir / "camera.yaml").string();
  std::string text;
  ASSERT_EQ(run(calibrateCmd(views, out), &text), 0) << text;
  // Random poses: now and then two are alike, and one is rejected as too similar.
  int taken = 0, frames = 0;
  const size_t at = text.find("views: ");
  ASSERT_NE(at, std::string::npos) << text;
  ASSERT_EQ(std::sscanf(text.c_str() + at, "views: %d taken from %d frames", &taken, &frames), 2)
      << text;
  EXPECT_EQ(frames, 24);
  EXPECT_GE(taken, 20) << text;
  EXPECT_EQ(text.find("no board"), std::string::npos) << text;
  EXPECT_NE(text.find("reprojection error per view"), std::string::npos) << text;
  EXPECT_NE(text.find("view_023.png"), std::string::npos) << text;
  EXPECT_EQ(text.find("poor coverage"), std::string::npos) << text;

  Camera est = loadCamera(out);
  EXPECT_EQ(est.width, 640);
  EXPECT_EQ(est.height, 480);
  EXPECT_LT(relErr(est.fx, truth.fx), 0.01) << est.fx;
  EXPECT_LT(relErr(est.fy, truth.fy), 0.01) << est.fy;
  EXPECT_LT(relErr(est.cx, truth.cx), 0.01) << est.cx;
  EXPECT_LT(relErr(est.cy, truth.cy), 0.01) << est.cy;
  std::printf(
      "recovered fx %.2f (true %.2f, %.3f%%) fy %.2f (%.2f, %.3f%%) cx %.2f (%.2f, %.3f%%) cy %.2f "
      "(%.2f, %.3f%%)\n",
      est.fx, truth.fx, 100 * relErr(est.fx, truth.fx), est.fy, truth.fy,
      100 * relErr(est.fy, truth.fy), est.cx, truth.cx, 100 * relErr(est.cx, truth.cx), est.cy,
      truth.cy, 100 * relErr(est.cy, truth.cy));
  std::printf(
      "recovered k1 %.4f (true %.4f) k2 %.4f (%.4f) p1 %.5f (%.5f) p2 %.5f (%.5f) k3 %.4f (%.4f)\n",
      est.k1, truth.k1, est.k2, truth.k2, est.p1, truth.p1, est.p2, truth.p2, est.k3, truth.k3);

  // The extra keys are in the same YAML document as the camera.
  cv::FileStorage fsr(out, cv::FileStorage::READ);
  EXPECT_EQ(static_cast<int>(fsr["nr_of_frames"]), taken);
  EXPECT_EQ(static_cast<int>(fsr["board_width"]), 9);
  const double rms = static_cast<double>(fsr["avg_reprojection_error"]);
  EXPECT_GT(rms, 0.01);
  EXPECT_LT(rms, 0.3);
  cv::Mat per_view;
  fsr["per_view_reprojection_errors"] >> per_view;
  EXPECT_EQ(per_view.total(), static_cast<size_t>(taken));

  // Held-out views, never seen by the calibration: the estimated camera explains
  // them (board pose fitted) to under 0.5 px. A camera without the distortion
  // must not, or the bar would not tell anything.
  const BoardGeometry g = geometry(b);
  Camera undistorted = est;
  undistorted.k1 = undistorted.k2 = undistorted.p1 = undistorted.p2 = undistorted.k3 = 0;
  std::mt19937 rng(1234);
  double worst = 0, worst_truth = 0, best_undistorted = 1e9;
  for (int i = 0; i < 6; ++i) {
    Eigen::Isometry3d T = randomPose(truth, b, rng);
    BoardDetection d = detectChessboard(renderView(truth, b, T, 5000 + i), g.patternSize());
    ASSERT_TRUE(d.found) << "held-out view " << i;
    worst = std::max(worst, reprojectionRmsPx(est, g, d.corners));
    worst_truth = std::max(worst_truth, reprojectionRmsPx(truth, g, d.corners));
    best_undistorted = std::min(best_undistorted, reprojectionRmsPx(undistorted, g, d.corners));
  }
  std::printf(
      "held-out RMS reprojection: worst of 6 views %.3f px (true camera %.3f px, no distortion >= "
      "%.3f px)\n",
      worst, worst_truth, best_undistorted);
  EXPECT_LT(worst, 0.5);
  EXPECT_LT(worst_truth, 0.5);
  EXPECT_GT(best_undistorted, 0.5);
}

TEST(Calibrate, ReportsRejectedViewsAndDropsOutliers) {
  const Camera truth = trueCamera();
  const ChessboardSpec b = boardSpec();
  fs::path views = freshDir("calib_rejects");
  fs::path outdir = freshDir("calib_rejects_out");
  auto poses = writeViews(views, 12, 23);
  // No board: the paper's background alone.
  cv::Mat blank(480, 640, CV_8UC1, cv::Scalar(128));
  cv::randn(blank, 128, 20);
  cv::imwrite((views / "x_blank.png").string(), blank);
  // Blurred: a sharp view defocused well past the edge-width limit.
  cv::Mat sharp = cv::imread((views / viewName(3)).string(), cv::IMREAD_GRAYSCALE), blurred;
  cv::GaussianBlur(sharp, blurred, cv::Size(0, 0), 3.0);
  cv::imwrite((views / "x_blurred.png").string(), blurred);
  // Too similar: the same pose again, with other noise.
  cv::imwrite((views / "x_again.png").string(), renderView(truth, b, poses[5], 777));
  // Outlier: a view from a camera with other distortion (a zoomed or refocused lens).
  Camera other = truth;
  other.k1 = 0.2;
  other.k2 = 0;
  std::mt19937 rng(5);
  cv::imwrite((views / "x_other_lens.png").string(),
              renderView(other, b, randomPose(other, b, rng, 10), 888));

  const std::string out = (outdir / "camera.yaml").string();
  std::string text;
  ASSERT_EQ(run(calibrateCmd(views, out), &text), 0) << text;
  EXPECT_NE(text.find("rejected x_blank.png: no board"), std::string::npos) << text;
  EXPECT_NE(text.find("rejected x_blurred.png: blurred"), std::string::npos) << text;
  EXPECT_NE(text.find("rejected x_again.png: too similar"), std::string::npos) << text;
  EXPECT_NE(text.find("rejected x_other_lens.png: outlier error"), std::string::npos) << text;
  Camera est = loadCamera(out);
  EXPECT_LT(relErr(est.fx, truth.fx), 0.01) << est.fx;
  EXPECT_LT(relErr(est.cx, truth.cx), 0.01) << est.cx;
  cv::FileStorage fsr(out, cv::FileStorage::READ);
  EXPECT_EQ(static_cast<int>(fsr["nr_of_frames"]), 12);  // the 12 good views, not the outlier
}

// A video: the board held still at several poses, moved in between. Only frames
// of a hold (after the first, which still differs from the moving frame before)
// become views, one per hold.
TEST(Calibrate, VideoTakesSteadyViewsOnly) {
  const Camera truth = trueCamera(320, 240);
  ChessboardSpec b = boardSpec();
  fs::path dir = freshDir("calib_video");
  const std::string video = (dir / "board.mkv").string();
  cv::VideoWriter writer(video, cv::VideoWriter::fourcc('F', 'F', 'V', '1'), 15, cv::Size(320, 240),
                         false);
  if (!writer.isOpened()) GTEST_SKIP() << "OpenCV cannot write FFV1 video here (no FFmpeg backend)";
  std::mt19937 rng(31);
  const int holds = 8, hold_frames = 4, move_frames = 5;
  std::vector<std::pair<int, int>> hold_ranges;
  Eigen::Isometry3d prev = randomPose(truth, b, rng);
  int frame = 0;
  for (int h = 0; h < holds; ++h) {
    Eigen::Isometry3d next = randomPose(truth, b, rng);
    if (h > 0) {
      for (int m = 1; m <= move_frames; ++m, ++frame) {
        const double a = double(m) / (move_frames + 1);
        Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
        T.linear() = Eigen::Quaterniond(prev.linear())
                         .slerp(a, Eigen::Quaterniond(next.linear()))
                         .toRotationMatrix();
        T.translation() = (1 - a) * prev.translation() + a * next.translation();
        writer.write(renderView(truth, b, T, 100 + frame, 2));
      }
    } else {
      next = prev;
    }
    hold_ranges.emplace_back(frame, frame + hold_frames - 1);
    for (int k = 0; k < hold_frames; ++k, ++frame)
      writer.write(renderView(truth, b, next, 100 + frame, 2));
    prev = next;
  }
  writer.release();

  const std::string out = (dir / "camera.yaml").string();
  std::string text;
  ASSERT_EQ(run(calibrateCmd(video, out, "--verbose"), &text), 0) << text;
  EXPECT_NE(text.find("views: 8 taken"), std::string::npos) << text;
  EXPECT_NE(text.find("moving"), std::string::npos) << text;
  EXPECT_NE(text.find("too similar"), std::string::npos) << text;
  // Every accepted frame lies inside a hold, past its first frame.
  std::istringstream lines(text);
  std::string line;
  int accepted = 0;
  while (std::getline(lines, line)) {
    int n = -1, v = 0;
    if (std::sscanf(line.c_str(), "  view %d: frame %d", &v, &n) != 2) continue;
    ++accepted;
    bool in_hold = false;
    for (auto [first, last] : hold_ranges) in_hold = in_hold || (n > first && n <= last);
    EXPECT_TRUE(in_hold) << "frame " << n << " is not a steady frame\n" << text;
  }
  EXPECT_EQ(accepted, 8) << text;
  Camera est = loadCamera(out);
  EXPECT_LT(relErr(est.fx, truth.fx), 0.03) << est.fx;  // 8 views of a small image: a looser bar
}

// The selector on exact corner positions: what it takes and why it refuses.
TEST(ViewSelector, TakesSteadySharpDifferentViews) {
  const Camera cam = trueCamera();
  const ChessboardSpec b = boardSpec();
  const auto pts = chessboardCorners(b);
  auto detect = [&](const Eigen::Isometry3d& T, Eigen::Vector2d shift = {0, 0}) {
    BoardDetection d;
    d.found = true;
    d.edge_width_px = 1.6;
    for (const auto& p : pts) {
      Eigen::Vector2d w = cam.project(T * p) + shift;
      d.corners.emplace_back(float(w.x()), float(w.y()));
    }
    return d;
  };
  std::mt19937 rng(3);
  Eigen::Isometry3d A = randomPose(cam, b, rng), B = randomPose(cam, b, rng);

  ViewSelector seq(cv::Size(640, 480), {9, 6}, ViewSelectionConfig{}, /*sequence=*/true);
  EXPECT_EQ(seq.offer(BoardDetection{}, "f0"), ViewVerdict::NoBoard);
  EXPECT_EQ(seq.offer(detect(A), "f1"), ViewVerdict::Moving);  // no board in the frame before
  EXPECT_EQ(seq.offer(detect(A, {1, 1}), "f2"), ViewVerdict::Accepted);
  EXPECT_EQ(seq.offer(detect(A, {1.5, 1}), "f3"), ViewVerdict::TooSimilar);
  EXPECT_EQ(seq.offer(detect(A, {20, 0}), "f4"), ViewVerdict::Moving);
  BoardDetection blurred = detect(A, {20, 0});
  blurred.edge_width_px = 9;
  EXPECT_EQ(seq.offer(blurred, "f5"), ViewVerdict::Blurred);
  EXPECT_EQ(seq.offer(detect(B), "f6"), ViewVerdict::Moving);
  // The detector may number the corners from the other end: still steady.
  BoardDetection flipped = detect(B);
  std::reverse(flipped.corners.begin(), flipped.corners.end());
  EXPECT_EQ(seq.offer(flipped, "f7"), ViewVerdict::Accepted);
  ASSERT_EQ(seq.views().size(), 2u);
  EXPECT_EQ(seq.views()[1].label, "f7");

  // Same place and size, tilted 25 degrees more: different. 3 degrees: not.
  ViewSelector stills(cv::Size(640, 480), {9, 6}, ViewSelectionConfig{}, /*sequence=*/false);
  const Eigen::Vector3d c((b.inner_cols - 1) * b.square_mm / 2,
                          (b.inner_rows - 1) * b.square_mm / 2, 0);
  Eigen::Isometry3d front = Eigen::Isometry3d::Identity();
  front.translation() = Eigen::Vector3d(0, 0, 600) - c;
  auto tilted = [&](double deg) {
    Eigen::Isometry3d T = front;
    T.linear() = Eigen::AngleAxisd(deg * M_PI / 180, Eigen::Vector3d::UnitY()).toRotationMatrix();
    T.translation() = Eigen::Vector3d(0, 0, 600) - T.linear() * c;
    return T;
  };
  EXPECT_EQ(stills.offer(detect(front), "a"), ViewVerdict::Accepted);
  EXPECT_EQ(stills.offer(detect(tilted(3)), "b"), ViewVerdict::TooSimilar);
  EXPECT_EQ(stills.offer(detect(tilted(25)), "c"), ViewVerdict::Accepted);
  EXPECT_EQ(stills.offer(detect(front, {120, 0}), "d"),
            ViewVerdict::Accepted);  // moved across the image

  // Coverage: all views near the centre leave the corners of the image empty.
  Coverage cov = stills.coverage();
  EXPECT_LT(cov.coveredCells(), 7);
  EXPECT_NE(cov.emptyCellNames().find("top-left"), std::string::npos) << cov.emptyCellNames();

  ViewSelectionConfig two;
  two.max_views = 2;
  ViewSelector capped(cv::Size(640, 480), {9, 6}, two, false);
  EXPECT_EQ(capped.offer(detect(front), "a"), ViewVerdict::Accepted);
  EXPECT_EQ(capped.offer(detect(tilted(25)), "c"), ViewVerdict::Accepted);
  EXPECT_TRUE(capped.full());
  EXPECT_EQ(capped.offer(detect(A), "x"), ViewVerdict::Full);
}

TEST(Calibrate, PoorCoverageIsWarnedAbout) {
  // Boards only in the left third of the image.
  const Camera cam = trueCamera();
  ChessboardSpec b = boardSpec();
  b.square_mm = 12;
  b.margin_mm = 10;
  fs::path views = freshDir("calib_left");
  fs::path outdir = freshDir("calib_left_out");
  std::mt19937 rng(41);
  int written = 0;
  for (int attempt = 0; written < 8 && attempt < 2000; ++attempt) {
    Eigen::Isometry3d T = randomPose(cam, b, rng, 40);
    bool left = true;
    for (const auto& p : chessboardCorners(b)) left = left && cam.project(T * p).x() < 200;
    if (!left) continue;
    cv::imwrite((views / viewName(written)).string(), renderView(cam, b, T, 300 + written));
    ++written;
  }
  ASSERT_EQ(written, 8);
  std::string text;
  const std::string out = (outdir / "camera.yaml").string();
  ASSERT_EQ(
      run(bin() + " calibrate --source " + views.string() + " --board 9x6 --square 12 --out " + out,
          &text),
      0)
      << text;
  EXPECT_NE(text.find("warning: poor coverage"), std::string::npos) << text;
  EXPECT_NE(text.find("right"), std::string::npos) << text;
}

TEST(Calibrate, BadInputFailsWithOneMessageAndNoFile) {
  fs::path outdir = freshDir("calib_bad_out");
  const fs::path out = outdir / "camera.yaml";
  const std::string o = out.string();

  // A folder where no board is found.
  fs::path empty_boards = freshDir("calib_no_board");
  for (int i = 0; i < 3; ++i) {
    cv::Mat m(480, 640, CV_8UC1);
    cv::randn(m, 120, 30);
    cv::imwrite((empty_boards / viewName(i)).string(), m);
  }
  expectError(calibrateCmd(empty_boards, o), {"calib_no_board", "no chessboard of 9x6", "3 frames"},
              out);

  // Real boards, but of another size than --board says.
  fs::path few = freshDir("calib_few");
  writeViews(few, 3, 77);
  expectError(
      bin() + " calibrate --source " + few.string() + " --board 10x7 --square 25 --out " + o,
      {"no chessboard of 10x7", "pass --board 9x6"}, out);
  expectError(bin() + " calibrate --source " + few.string() + " --board 5x4 --square 25 --out " + o,
              {"no chessboard of 5x4", "a board of 9x6 inner corners is there: pass --board 9x6"},
              out);
  expectError(bin() + " calibrate --source " + few.string() + " --board 4x7 --square 25 --out " + o,
              {"no chessboard of 4x7", "pass --board 6x9"}, out);
  expectError(
      bin() + " calibrate --source " + few.string() + " --board 12x9 --square 25 --out " + o,
      {"no chessboard of 12x9", "a board of 10x7 squares is --board 9x6"}, out);

  // Fewer views than needed.
  expectError(calibrateCmd(few, o), {"only 3 usable views", "need at least 6"}, out);

  // Options and paths.
  expectError(
      bin() + " calibrate --source " + few.string() + " --board 9by6 --square 25 --out " + o,
      {"--board", "COLSxROWS"}, out);
  expectError(bin() + " calibrate --source " + few.string() + " --board 9x6 --square -3 --out " + o,
              {"--square"}, out);
  expectError(calibrateCmd(few, (outdir / "camera.txt").string()), {"--out", ".yaml"},
              outdir / "camera.txt");
  expectError(calibrateCmd(few, (outdir / "nodir" / "camera.yaml").string()),
              {"--out", "does not exist"}, out);
  expectError(calibrateCmd(outdir / "missing", o), {"missing", "no such file or folder"}, out);
  expectError(calibrateCmd(freshDir("calib_empty_dir"), o), {"calib_empty_dir", "no image files"},
              out);
  std::ofstream(runDir() / "not_a_video.avi") << "garbage";
  expectError(calibrateCmd(runDir() / "not_a_video.avi", o), {"not_a_video.avi", "cannot open"},
              out);
  expectError(calibrateCmd("v4l2:/dev/video77", o), {"/dev/video77"}, out);

  // Images of two sizes.
  cv::Mat small(240, 320, CV_8UC1, cv::Scalar(100));
  cv::imwrite((few / "zz_small.png").string(), small);
  expectError(calibrateCmd(few, o), {"zz_small.png", "320x240", "640x480"}, out);
}
