// `digiteyes calibrate --window` under Xvfb: a video of a chessboard rendered
// with the ground-truth board renderer (core/synth/board_render.hpp, a known camera
// with distortion) held still at 12 poses and moved in between is calibrated
// with the window on. From the framebuffer the window saved (--test-shots) and
// its JSON events, the test checks that the corner markers sit where the true
// camera projects the board's corners and have the colour of the frame's
// verdict (green when taken, yellow while moving), that the cells covered by
// views are tinted and the others not, that the HUD's count grows one view at a
// time, that the camera file recovers the intrinsics, and that no GL error
// occurred. With real X key events (xdotool): c before enough views only says
// how many are missing, c after calibrates with the views so far, Esc before
// any view fails with the usual message and writes no file.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/synth/board_render.hpp"
#include "core/camera.hpp"
#include "tests/ui/xvfb.hpp"

namespace digiteyes {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

constexpr int kW = 640, kH = 480, kHolds = 12, kHoldFrames = 4, kMoveFrames = 4;

Camera truthCamera() {
  Camera c;
  c.width = kW;
  c.height = kH;
  c.fx = 555;
  c.fy = 560;
  c.cx = 322;
  c.cy = 243;
  c.k1 = -0.25;
  c.k2 = 0.07;
  c.p1 = 0.0005;
  c.p2 = -0.0008;
  return c;
}

ChessboardSpec spec() {
  ChessboardSpec b;  // 9 x 6 inner corners, 25 mm squares
  b.margin_mm = 20;
  return b;
}

// The board's outer paper corners, projected, inside the image with a margin?
bool wholeBoardVisible(const Camera& cam, const ChessboardSpec& b, const Eigen::Isometry3d& T) {
  const double s = b.square_mm, m = 6;
  for (double X : {-s - m, b.inner_cols * s + m})
    for (double Y : {-s - m, b.inner_rows * s + m}) {
      const Eigen::Vector3d p = T * Eigen::Vector3d(X, Y, 0);
      if (p.z() < 100) return false;
      const Eigen::Vector2d q = cam.project(p);
      if (!(q.x() > 4 && q.y() > 4 && q.x() < cam.width - 5 && q.y() < cam.height - 5))
        return false;
    }
  return true;
}

// Hold h: the board's centre toward one of the image's cells (pulled in until the
// whole board fits), at a distance and tilt of its own.
Eigen::Isometry3d holdPose(const Camera& cam, const ChessboardSpec& b, int h) {
  static const double targets[kHolds][2] = {{0.5, 0.5}, {0.2, 0.2}, {0.8, 0.2},  {0.8, 0.8},
                                            {0.2, 0.8}, {0.5, 0.2}, {0.8, 0.5},  {0.5, 0.8},
                                            {0.2, 0.5}, {0.5, 0.5}, {0.35, 0.4}, {0.65, 0.6}};
  const double tilt_deg = 12 + 3 * (h % 6), az = h * 2.4, z = 480 + 25 * (h % 4);
  const Eigen::Vector3d centre((b.inner_cols - 1) * b.square_mm / 2,
                               (b.inner_rows - 1) * b.square_mm / 2, 0);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() =
      (Eigen::AngleAxisd(tilt_deg * M_PI / 180, Eigen::Vector3d(std::cos(az), std::sin(az), 0)) *
       Eigen::AngleAxisd(0.15 * (h % 3 - 1), Eigen::Vector3d::UnitZ()))
          .toRotationMatrix();
  Eigen::Vector2d px(targets[h][0] * cam.width, targets[h][1] * cam.height);
  const Eigen::Vector2d mid(cam.width / 2.0, cam.height / 2.0);
  for (int i = 0; i < 40; ++i) {
    T.translation() = cam.unproject(px) * z - T.linear() * centre;
    if (wholeBoardVisible(cam, b, T)) break;
    px = mid + 0.93 * (px - mid);
  }
  return T;
}

const fs::path& runDir();

struct Video {
  std::string path;
  std::vector<Eigen::Isometry3d> pose;  // per frame
  std::vector<cv::Mat> frame;           // as written (grey)
};

// 12 holds of 4 frames, 4 moving frames between them; a little blur and noise.
const Video* video() {
  static Video v;
  static bool made = false, ok = false;
  if (made) return ok ? &v : nullptr;
  made = true;
  const fs::path dir = runDir();
  fs::create_directories(dir);
  v.path = (dir / "board.mkv").string();
  cv::VideoWriter w(v.path, cv::VideoWriter::fourcc('F', 'F', 'V', '1'), 15, cv::Size(kW, kH),
                    false);
  if (!w.isOpened()) return nullptr;
  const Camera cam = truthCamera();
  const ChessboardSpec b = spec();
  BoardRenderOptions opt;
  opt.supersample = 2;
  cv::RNG rng(7);
  auto emit = [&](const Eigen::Isometry3d& T) {
    cv::Mat img = renderChessboard(cam, b, T, opt), f, noise(kH, kW, CV_32F);
    img.convertTo(f, CV_32F);
    cv::GaussianBlur(f, f, cv::Size(0, 0), 0.5);
    rng.fill(noise, cv::RNG::NORMAL, 0, 1.5);
    cv::Mat out;
    cv::Mat(f + noise).convertTo(out, CV_8U);
    w.write(out);
    v.pose.push_back(T);
    v.frame.push_back(out);
  };
  Eigen::Isometry3d prev = holdPose(cam, b, 0);
  for (int h = 0; h < kHolds; ++h) {
    const Eigen::Isometry3d next = holdPose(cam, b, h);
    if (h > 0)
      for (int m = 1; m <= kMoveFrames; ++m) {
        const double a = double(m) / (kMoveFrames + 1);
        Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
        T.linear() = Eigen::Quaterniond(prev.linear())
                         .slerp(a, Eigen::Quaterniond(next.linear()))
                         .toRotationMatrix();
        T.translation() = (1 - a) * prev.translation() + a * next.translation();
        emit(T);
      }
    for (int k = 0; k < kHoldFrames; ++k) emit(next);
    prev = next;
  }
  w.release();
  ok = true;
  return &v;
}

struct CalRun {
  std::vector<json> events;
  std::string output;  // stdout lines that are not events
  int status = -1;
  std::string err;
};

// Runs calibrate with the window; `on_event` may act on each event as it arrives.
CalRun runCalibrate(const std::string& args, const fs::path& dir,
                    const std::function<void(const json&)>& on_event = {}) {
  CalRun r;
  const std::string err = (dir / "stderr.txt").string();
  const std::string cmd = std::string(DIGITEYES_BIN) + " calibrate " + args +
                          " --window --test-mode --window-pos 0 0 2> " + err;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[1 << 16];
  while (std::fgets(buf, sizeof buf, p)) {
    std::string line(buf);
    if (!line.empty() && line.back() == '\n') line.pop_back();
    if (line.rfind("{\"event\"", 0) == 0) {
      json e = json::parse(line, nullptr, false);
      if (e.is_discarded()) {
        ADD_FAILURE() << "bad event line: " << line;
        continue;
      }
      r.events.push_back(e);
      if (on_event) on_event(e);
    } else {
      r.output += line + "\n";
    }
  }
  const int st = pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : 128;
  std::ifstream f(err);
  r.err.assign(std::istreambuf_iterator<char>(f), {});
  return r;
}

const json* find(const CalRun& r, const std::string& name) {
  for (const auto& e : r.events)
    if (e["event"] == name) return &e;
  return nullptr;
}

// Everything of a run under one per-process folder, removed when the process ends.
const fs::path& runDir() {
  static struct Dir {
    fs::path path = fs::path(testing::TempDir()) / ("digiteyes_calwin_" + std::to_string(getpid()));
    ~Dir() {
      std::error_code ec;
      if (!std::getenv("DIGITEYES_KEEP_TEST_FILES")) fs::remove_all(path, ec);
    }
  } dir;
  return dir.path;
}

fs::path freshDir(const std::string& name) {
  const fs::path d = runDir() / name;
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

class CalibrateWindow : public ::testing::Test {
 protected:
  void SetUp() override {
    xvfb_ = std::make_unique<test::Xvfb>();
    if (!xvfb_->ok()) GTEST_SKIP() << "no X server: " << xvfb_->reason();
    video_ = video();
    if (!video_) GTEST_SKIP() << "OpenCV cannot write FFV1 video here (no FFmpeg backend)";
  }
  std::unique_ptr<test::Xvfb> xvfb_;
  const Video* video_ = nullptr;
};

cv::Vec3b at(const cv::Mat& shot, const Eigen::Vector2d& fb) {
  return shot.at<cv::Vec3b>(int(std::floor(fb.y())), int(std::floor(fb.x())));  // BGR
}

TEST_F(CalibrateWindow, ShowsCornersCountAndCoverageAndCalibrates) {
  const fs::path dir = freshDir("main");
  const std::string out = (dir / "camera.yaml").string(), shots = (dir / "shots").string();
  CalRun r = runCalibrate("--source " + video_->path + " --board 9x6 --square 25 --out " + out +
                              " --test-shots " + shots,
                          dir);
  ASSERT_EQ(r.status, 0) << r.output << r.err;
  const json* ready = find(r, "ready");
  ASSERT_TRUE(ready);
  const double scale = (*ready)["scale"];
  const Eigen::Vector2d offset((*ready)["offset"][0].get<double>(),
                               (*ready)["offset"][1].get<double>());
  auto toFb = [&](const Eigen::Vector2d& img) -> Eigen::Vector2d {
    return offset + scale * (img.array() + 0.5).matrix();
  };
  EXPECT_EQ((*ready)["image_size"][0], kW);

  const Camera truth = truthCamera();
  const ChessboardSpec b = spec();
  const std::vector<Eigen::Vector3d> board = chessboardCorners(b);
  int shots_checked = 0, taken_shots = 0, moving_shots = 0, tinted_checked = 0, plain_checked = 0;
  int last_views = 0;
  std::set<int> counts_shown;
  for (const auto& e : r.events) {
    if (e["event"] != "drawn") continue;
    const int views = e["views"];
    EXPECT_GE(views, last_views) << "the count went down at frame " << e["frame"];
    EXPECT_LE(views, last_views + 1) << "two views at once at frame " << e["frame"];
    last_views = views;
    const std::string hud0 = e["hud"][0];
    const std::string count = "views " + std::to_string(views) + "/40";
    EXPECT_NE(hud0.find(count), std::string::npos) << hud0;
    counts_shown.insert(views);
    const std::string shot_path = e["shot"];
    if (shot_path.empty()) continue;
    const cv::Mat shot = cv::imread(shot_path, cv::IMREAD_COLOR);
    ASSERT_FALSE(shot.empty()) << shot_path;
    const int f = e["frame"];
    ASSERT_GE(f, 0);
    ASSERT_LT(f, int(video_->pose.size()));
    const std::string state = e["state"];

    // Markers: at every corner where the true camera puts it, the verdict's colour.
    if (state != "none") {
      ASSERT_EQ(e["corners"].size(), board.size()) << "frame " << f;
      const cv::Vec3b want(uint8_t(e["rgb"][2].get<int>()), uint8_t(e["rgb"][1].get<int>()),
                           uint8_t(e["rgb"][0].get<int>()));
      if (state == "taken") {
        ++taken_shots;
        EXPECT_GT(want[1], 200);
        EXPECT_LT(want[2], 100);  // green
      } else if (state == "moving") {
        ++moving_shots;
        EXPECT_GT(want[2], 200);
        EXPECT_GT(want[1], 180);
        EXPECT_LT(want[0], 60);  // yellow
      }
      int bad = 0;
      for (size_t k = 0; k < board.size(); ++k) {
        const Eigen::Vector2d p = truth.project(video_->pose[size_t(f)] * board[k]);
        const cv::Vec3b got = at(shot, toFb(p));
        if (cv::norm(cv::Vec3i(got) - cv::Vec3i(want), cv::NORM_INF) > 8) ++bad;
      }
      EXPECT_EQ(bad, 0) << "frame " << f << " (" << state << "): " << bad
                        << " corners without their marker, " << shot_path;
      // Between the markers (a square's centre) the frame shows through.
      const Eigen::Vector3d sq = 0.5 * (board[0] + board[size_t(b.inner_cols) + 1]);
      const Eigen::Vector2d p = truth.project(video_->pose[size_t(f)] * sq);
      const cv::Vec3b got = at(shot, toFb(p));
      EXPECT_GT(cv::norm(cv::Vec3i(got) - cv::Vec3i(want), cv::NORM_INF), 40)
          << "frame " << f << ": marker colour inside a square";
      ++shots_checked;
    }

    // Coverage: a covered cell is tinted green, an empty one shows the frame's grey.
    const cv::Mat& frame = video_->frame[size_t(f)];
    for (int cell = 0; cell < 9; ++cell) {
      const int n = e["coverage"][size_t(cell)];
      const int x0 = cell % 3 * kW / 3 + 6, x1 = (cell % 3 + 1) * kW / 3 - 6;
      const int y0 = cell / 3 * kH / 3 + 6, y1 = (cell / 3 + 1) * kH / 3 - 6;
      std::vector<int> green_minus_red, shot_minus_frame;
      for (int y = y0; y < y1; y += 3)
        for (int x = x0; x < x1; x += 3) {
          const cv::Vec3b s = at(shot, toFb({double(x), double(y)}));
          green_minus_red.push_back(int(s[1]) - int(s[2]));
          shot_minus_frame.push_back(std::abs(int(s[0]) - int(frame.at<uint8_t>(y, x))));
        }
      std::nth_element(green_minus_red.begin(),
                       green_minus_red.begin() + green_minus_red.size() / 2, green_minus_red.end());
      std::nth_element(shot_minus_frame.begin(),
                       shot_minus_frame.begin() + shot_minus_frame.size() / 2,
                       shot_minus_frame.end());
      const int gmr = green_minus_red[green_minus_red.size() / 2];
      const int diff = shot_minus_frame[shot_minus_frame.size() / 2];
      if (n > 0) {
        EXPECT_GT(gmr, 12) << "frame " << f << " cell " << cell << ": covered but not tinted";
        ++tinted_checked;
      } else {
        EXPECT_LE(std::abs(gmr), 2) << "frame " << f << " cell " << cell << ": empty but tinted";
        EXPECT_LE(diff, 3) << "frame " << f << " cell " << cell << ": not the frame's pixels";
        ++plain_checked;
      }
    }
  }
  std::printf("checked %d shots (%d taken, %d moving), %d tinted and %d empty cells\n",
              shots_checked, taken_shots, moving_shots, tinted_checked, plain_checked);
  EXPECT_GE(taken_shots, 6);
  EXPECT_GE(moving_shots, 3);
  EXPECT_GT(tinted_checked, 20);
  EXPECT_GT(plain_checked, 5);
  // Every count from 0 to the last was on screen.
  EXPECT_EQ(last_views, kHolds) << r.output;
  for (int k = 0; k <= last_views; ++k) EXPECT_TRUE(counts_shown.count(k)) << "count " << k;

  const json* done = find(r, "done");
  ASSERT_TRUE(done);
  EXPECT_TRUE((*done)["ok"].get<bool>());
  const json* ex = find(r, "exit");
  ASSERT_TRUE(ex);
  EXPECT_EQ((*ex)["gl_errors"], 0) << r.err;
  EXPECT_NE(r.output.find("views: 12 taken"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("wrote " + out), std::string::npos) << r.output;

  const Camera est = loadCamera(out);
  EXPECT_NEAR(est.fx, truth.fx, 0.02 * truth.fx);
  EXPECT_NEAR(est.fy, truth.fy, 0.02 * truth.fy);
  EXPECT_NEAR(est.cx, truth.cx, 0.02 * truth.cx);
  EXPECT_NEAR(est.cy, truth.cy, 0.02 * truth.cy);
  std::printf("recovered fx %.1f fy %.1f cx %.1f cy %.1f k1 %.3f (true %.1f %.1f %.1f %.1f %.3f)\n",
              est.fx, est.fy, est.cx, est.cy, est.k1, truth.fx, truth.fy, truth.cx, truth.cy,
              truth.k1);
}

bool haveXdotool() { return std::system("command -v xdotool > /dev/null 2>&1") == 0; }

void key(const json& ready, const std::string& k) {
  // No window manager: keys go to the window under the pointer.
  const int x = ready["window_pos"][0].get<int>() + ready["framebuffer_size"][0].get<int>() / 2;
  const int y = ready["window_pos"][1].get<int>() + ready["framebuffer_size"][1].get<int>() / 2;
  std::system(
      ("xdotool mousemove " + std::to_string(x) + " " + std::to_string(y) + " && xdotool key " + k)
          .c_str());
}

TEST_F(CalibrateWindow, KeyCCalibratesWithTheViewsSoFar) {
  if (!haveXdotool()) GTEST_SKIP() << "xdotool is not installed";
  const fs::path dir = freshDir("key_c");
  const std::string out = (dir / "camera.yaml").string();
  json ready;
  int sent = 0, views_at_c = -1;
  bool told_missing = false;
  CalRun r =
      runCalibrate("--source " + video_->path + " --realtime --board 9x6 --square 25 --out " + out,
                   dir, [&](const json& e) {
                     if (e["event"] == "ready") ready = e;
                     if (e["event"] != "drawn") return;
                     const int views = e["views"];
                     for (const auto& h : e["hud"])
                       if (h.get<std::string>().find("more view(s)") != std::string::npos)
                         told_missing = true;
                     if (sent == 0 && views >= 2) {
                       key(ready, "c");  // too few: the window says so and goes on
                       sent = 1;
                     } else if (sent == 1 && told_missing && views >= 7) {
                       key(ready, "c");
                       views_at_c = views;
                       sent = 2;
                     }
                   });
  ASSERT_EQ(r.status, 0) << r.output << r.err;
  EXPECT_TRUE(told_missing) << "no 'more view(s)' notice after c with too few views";
  ASSERT_EQ(sent, 2) << r.output;
  const cv::FileStorage fsr(out, cv::FileStorage::READ);
  const int used = fsr["nr_of_frames"];
  std::printf("c at %d views: calibrated with %d of the %d holds\n", views_at_c, used, kHolds);
  // Calibrated with the views taken by the time c arrived, not all 12.
  EXPECT_GE(used, views_at_c - 1);
  EXPECT_LT(used, kHolds);
  const json* ex = find(r, "exit");
  ASSERT_TRUE(ex);
  EXPECT_EQ((*ex)["gl_errors"], 0);
}

TEST_F(CalibrateWindow, EscBeforeEnoughViewsFailsAndWritesNothing) {
  if (!haveXdotool()) GTEST_SKIP() << "xdotool is not installed";
  const fs::path dir = freshDir("key_esc");
  const std::string out = (dir / "camera.yaml").string();
  json ready;
  bool sent = false;
  CalRun r =
      runCalibrate("--source " + video_->path + " --realtime --board 9x6 --square 25 --out " + out,
                   dir, [&](const json& e) {
                     if (e["event"] == "ready") ready = e;
                     if (e["event"] == "drawn" && !sent) {
                       key(ready, "Escape");
                       sent = true;
                     }
                   });
  EXPECT_EQ(r.status, 2) << r.output << r.err;
  EXPECT_NE(r.err.find("digiteyes: error: --source"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("usable views of the board (need at least 6)"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(out));
  for (const auto& f : fs::directory_iterator(dir))
    EXPECT_EQ(f.path().filename().string().find("partial"), std::string::npos) << f.path();
}

}  // namespace
}  // namespace digiteyes
