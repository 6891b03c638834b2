// digiteyes calibrate: camera calibration from chessboard views in an image
// folder, a video file or a live camera, headless (progress in the terminal) or
// with a window (app/calibrate_window.hpp: the corners over the frames, the count
// and the coverage). Reports what it took and rejected, the image coverage and
// the per-view error, and writes OpenCV's calibration YAML.
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/calib/calibration.hpp"
#ifdef DIGITEYES_HAVE_UI
#include "app/calibrate_window.hpp"
#endif
#include "app/commands.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"

namespace digiteyes::app {

using namespace calib;  // the calibration itself: core/calib

namespace {

namespace fs = std::filesystem;

// Frames for calibration, in order, from capture's sources (the same --source URIs
// as track and live). Folder images are labelled by file name, other frames by number.
class CalibrationFrames {
 public:
  CalibrationFrames(const std::string& uri, double max_seconds, bool realtime)
      : uri_(uri), max_seconds_(max_seconds), realtime_(realtime) {
    SourceOptions so;
    so.realtime = realtime;
    source_ = openSource(uri, so);
    const std::string path = uri.rfind("file:", 0) == 0 ? uri.substr(5) : uri;
    std::error_code ec;
    if (!live() && fs::is_directory(path, ec)) files_ = listImageFolder(path);
    source_->start();
    start_ = std::chrono::steady_clock::now();
  }
  ~CalibrationFrames() { source_->stop(); }

  // False at the end of the source, or when a live source has run for max_seconds.
  // `unreadable` is set (image empty) for a frame the source could not decode.
  // `cancelled`, when given, is asked while waiting for a live source's next frame.
  bool next(cv::Mat& image, std::string& label, bool& unreadable,
            const std::function<bool()>& cancelled = {}) {
    for (;;) {
      if (cancelled && cancelled()) return false;
      if (live() && max_seconds_ > 0 &&
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count() >
              max_seconds_)
        return false;
      switch (source_->read(frame_, std::chrono::milliseconds(500))) {
        case ReadStatus::kTimeout:
          continue;
        case ReadStatus::kEnd:
          return false;
        case ReadStatus::kError:
          throw InputError(source_->error());
        case ReadStatus::kFrame:
          break;
      }
      const auto i = static_cast<size_t>(frame_.index);
      label = i < files_.size() ? fs::path(files_[i]).filename().string()
                                : "frame " + std::to_string(frame_.index);
      unreadable = frame_.skipped || frame_.image.empty();
      image = unreadable ? cv::Mat() : frame_.image;
      return true;
    }
  }
  // Consecutive frames of one motion (steadiness can be judged), not separate stills.
  bool sequence() const { return files_.empty(); }
  int64_t index() const { return frame_.index; }
  // A camera (a --realtime file is paced, and so live to the pipeline, but still a file here).
  bool live() const { return source_->isLive() && !realtime_; }
  std::string describe() const { return source_->description(); }

 private:
  std::string uri_;
  double max_seconds_;
  bool realtime_;
  std::unique_ptr<FrameSource> source_;
  std::vector<std::string> files_;
  Frame frame_;
  std::chrono::steady_clock::time_point start_;
};

// When no board of the given size was seen anywhere: is one of a neighbouring size
// there? Counting squares instead of inner corners is the usual slip.
std::string suggestBoardSize(const std::vector<cv::Mat>& samples, cv::Size asked) {
  for (const cv::Mat& img : samples) {
    cv::Mat small = img;
    const int side = std::max(img.cols, img.rows);
    if (side > 800) cv::resize(img, small, cv::Size(), 800.0 / side, 800.0 / side, cv::INTER_AREA);
    for (int dc = -2; dc <= 1; ++dc) {
      for (int dr = -2; dr <= 1; ++dr) {
        cv::Size s(asked.width + dc, asked.height + dr);
        if ((dc == 0 && dr == 0) || s.width < 3 || s.height < 3) continue;
        std::vector<cv::Point2f> c;
        if (cv::findChessboardCorners(small, s, c,
                                      cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE |
                                          cv::CALIB_CB_FAST_CHECK))
          return std::to_string(s.width) + "x" + std::to_string(s.height);
      }
    }
  }
  return "";
}

std::string fmt(double v, int prec) {
  std::ostringstream s;
  s << std::fixed << std::setprecision(prec) << v;
  return s.str();
}

struct CalibrateOptions {
  std::string source, board, out;
  double square_mm = 0;
  ViewSelectionConfig select;
  CalibrationConfig calib;
  double min_coverage_cells = 7;
  double max_seconds = 120;
  bool verbose = false;
  bool window = false, no_window = false, realtime = false, test_mode = false;
  std::string test_shots;
  std::vector<int> window_pos;
};

// One run's frames in order: the view selector, and what was rejected and why.
// Used by one thread at a time (the command's loop, or the window's worker).
class Collector {
 public:
  Collector(const CalibrateOptions& o, const BoardGeometry& board, bool sequence)
      : o_(o), board_(board), sequence_(sequence) {}

  // One frame. `log` receives the lines to print (a view taken, reading stopped).
  // False when no more frames are wanted (--max-views reached).
  bool add(const cv::Mat& image, const std::string& label, bool unreadable, FrameVerdict& out,
           std::string& log) {
    ++n_frames_;
    out = FrameVerdict{};
    out.unreadable = unreadable;
    if (unreadable) {
      ++rejected_count_["unreadable"];
      rejected_.emplace_back(label, "unreadable");
      out.why = "unreadable";
      return true;
    }
    if (!selector_) {
      size_ = image.size();
      selector_ = std::make_unique<ViewSelector>(size_, board_.patternSize(), o_.select, sequence_);
    } else if (image.size() != size_) {
      throw InputError("--source " + o_.source + ": " + label + " is " +
                       std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                       " but the frames before are " + std::to_string(size_.width) + "x" +
                       std::to_string(size_.height) + "; calibrate one camera mode at a time");
    }
    const auto t0 = std::chrono::steady_clock::now();
    out.detection = detectChessboard(image, board_.patternSize());
    out.detect_ms =
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    const BoardDetection& det = out.detection;
    if (det.found) ++n_found_;
    if (!det.found && samples_.size() < 2 && n_frames_ % 10 == 1) {
      cv::Mat g;
      if (image.channels() == 3)
        cv::cvtColor(image, g, cv::COLOR_BGR2GRAY);
      else
        g = image.clone();
      samples_.push_back(g);
    }
    const ViewVerdict v = selector_->offer(det, label);
    out.verdict = v;
    out.why = verdictText(v);
    if (v == ViewVerdict::Accepted) {
      if (sequence_ || o_.verbose)
        log += "  view " + std::to_string(selector_->views().size()) + ": " + label +
               " (coverage " + std::to_string(selector_->coverage().coveredCells()) + "/9)\n";
    } else if (v == ViewVerdict::Full) {
      return false;
    } else {
      if (!det.larger_board.empty()) {
        // In the orientation the user wrote --board in.
        cv::Size l = det.larger_board;
        if ((l.width >= l.height) != (board_.cols >= board_.rows)) std::swap(l.width, l.height);
        larger_ = std::to_string(l.width) + "x" + std::to_string(l.height);
        out.why = "larger board (" + larger_ + ")";
      }
      ++rejected_count_[out.why];
      rejected_.emplace_back(label, out.why);
    }
    if (selector_->full()) {
      log += "  stopped reading at " + label + ": " + std::to_string(o_.select.max_views) +
             " views (--max-views)\n";
      return false;
    }
    return true;
  }

  const ViewSelector* selector() const { return selector_.get(); }

  // After the last frame: reports the views, calibrates and writes --out (or
  // throws InputError, leaving no file). Returns a one-line summary.
  std::string finish() {
    if (n_frames_ == 0) throw InputError("--source " + o_.source + ": no frames");
    if (n_found_ == 0) {
      std::string msg = "--source " + o_.source + ": no chessboard of " + o_.board +
                        " inner corners found in any of " + std::to_string(n_frames_) + " frames";
      std::string other =
          larger_.empty() ? suggestBoardSize(samples_, board_.patternSize()) : larger_;
      if (!other.empty())
        msg += "; a board of " + other + " inner corners is there: pass --board " + other;
      else
        msg += " (--board counts inner corners: a board of 10x7 squares is --board 9x6)";
      throw InputError(msg);
    }

    const auto& views = selector_->views();
    std::cout << "views: " << views.size() << " taken from " << n_frames_ << " frames";
    if (!rejected_.empty()) {
      std::cout << "; rejected " << rejected_.size() << ":";
      bool first = true;
      for (const auto& [reason, n] : rejected_count_) {
        std::cout << (first ? " " : ", ") << n << " " << reason;
        first = false;
      }
    }
    std::cout << "\n";
    // Stills are few and each one was chosen by the user: say which were not used.
    if (!sequence_ || o_.verbose)
      for (const auto& [l, why] : rejected_) std::cout << "  rejected " << l << ": " << why << "\n";

    if (static_cast<int>(views.size()) < o_.calib.min_views) {
      std::string why;
      for (const auto& [reason, n] : rejected_count_)
        why += (why.empty() ? "" : ", ") + std::to_string(n) + " " + reason;
      throw InputError("--source " + o_.source + ": only " + std::to_string(views.size()) +
                       " usable views of the board (need at least " +
                       std::to_string(o_.calib.min_views) + ")" +
                       (why.empty() ? "" : "; rejected " + why) +
                       ": add views with the board at other positions, distances and tilts");
    }

    Coverage cov = selector_->coverage();
    std::cout << "coverage: corners in " << cov.coveredCells()
              << " of 9 cells of a 3x3 grid over the image (corners per cell):\n";
    for (int r = 0; r < 3; ++r) {
      std::cout << " ";
      for (int k = 0; k < 3; ++k)
        std::cout << std::setw(7) << cov.corners_per_cell[static_cast<size_t>(r * 3 + k)];
      std::cout << "\n";
    }

    CalibrationResult res;
    try {
      res = calibrateViews(views, board_, size_, o_.calib);
    } catch (const InputError& e) {
      throw InputError("--source " + o_.source + ": " + e.what());
    }
    const Camera& cam = res.camera;
    std::cout << "calibration: " << res.views.size() << " views, "
              << res.views.size() * board_.cornerCount() << " corners, RMS reprojection error "
              << fmt(res.rms_px, 3) << " px\n"
              << "  fx " << fmt(cam.fx, 2) << "  fy " << fmt(cam.fy, 2) << "  cx " << fmt(cam.cx, 2)
              << "  cy " << fmt(cam.cy, 2) << "  (" << cam.width << "x" << cam.height << ")\n"
              << "  k1 " << fmt(cam.k1, 5) << "  k2 " << fmt(cam.k2, 5) << "  p1 " << fmt(cam.p1, 5)
              << "  p2 " << fmt(cam.p2, 5) << "  k3 " << fmt(cam.k3, 5) << "\n"
              << "reprojection error per view (px):\n";
    for (size_t i = 0; i < res.views.size(); ++i)
      std::cout << "  " << res.views[i].label << "  " << fmt(res.view_rms_px[i], 3) << "\n";
    for (size_t i = 0; i < res.outliers.size(); ++i)
      std::cout << "  rejected " << res.outliers[i].label << ": outlier error "
                << fmt(res.outlier_rms_px[i], 3) << " px\n";

    writeCalibrationYaml(o_.out, res, board_);
    std::cout << "wrote " << o_.out << "\n";

    // Warnings last, so they are the last thing the user reads.
    if (cov.coveredCells() < o_.min_coverage_cells)
      std::cerr << "digiteyes: warning: poor coverage: board corners fall in only "
                << cov.coveredCells() << " of 9 image cells (empty: " << cov.emptyCellNames()
                << "); distortion there is extrapolated - add views with the board in those "
                   "parts of the image\n";
    if (res.rms_px > 1.0)
      std::cerr << "digiteyes: warning: RMS reprojection error " << fmt(res.rms_px, 2)
                << " px is high (a flat, sharp board gives well under 0.5 px): check the board "
                   "is flat and "
                   "--square and --board are right\n";
    if (static_cast<int>(res.views.size()) < 10)
      std::cerr << "digiteyes: warning: only " << res.views.size()
                << " views; 15 to 30 different ones give a more reliable distortion estimate\n";
    return "RMS " + fmt(res.rms_px, 3) + " px over " + std::to_string(res.views.size()) +
           " views | fx " + fmt(cam.fx, 1) + " fy " + fmt(cam.fy, 1) + " cx " + fmt(cam.cx, 1) +
           " cy " + fmt(cam.cy, 1) + " | wrote " + o_.out;
  }

 private:
  const CalibrateOptions& o_;
  BoardGeometry board_;
  bool sequence_;
  std::unique_ptr<ViewSelector> selector_;
  cv::Size size_;
  std::map<std::string, int> rejected_count_;
  std::vector<std::pair<std::string, std::string>> rejected_;  // label, reason
  std::vector<cv::Mat> samples_;  // a few frames to diagnose a wrong --board
  int n_frames_ = 0, n_found_ = 0;
  std::string larger_;  // size of a board with more corners than --board, if seen
};

bool haveDisplay() {
  const char* x = std::getenv("DISPLAY");  // the view is GLFW on X11 (Xwayland sets it too)
  return x && *x;
}

}  // namespace

void addCalibrateCommand(CLI::App& app, Run& run) {
  auto o = std::make_shared<CalibrateOptions>();
  auto* c = app.add_subcommand(
      "calibrate", "Calibrate the camera from chessboard views (image folder, video or camera)");
  c->add_option(
       "--source", o->source,
       "Image folder, video file or camera (v4l2:/dev/video0, libcamera:0) showing a chessboard")
      ->required();
  c->add_option("--board", o->board,
                "Inner corners COLSxROWS, e.g. 9x6 for a board of 10x7 squares")
      ->required();
  c->add_option("--square", o->square_mm, "Side of one square, mm")->required();
  c->add_option("--out", o->out, "Calibration YAML to write (OpenCV format)")->required();
  c->add_option("--max-views", o->select.max_views, "Stop after this many views")
      ->capture_default_str();
  c->add_option("--min-views", o->calib.min_views, "Fail with fewer usable views")
      ->capture_default_str();
  c->add_option("--steady-px", o->select.steady_px,
                "Video: a view needs the corners to have moved less than this since the previous "
                "frame (0: off)")
      ->capture_default_str();
  c->add_option("--max-edge-width", o->select.max_edge_width_px,
                "Reject views whose board edges are wider (blur), px")
      ->capture_default_str();
  c->add_option("--seconds", o->max_seconds,
                "Live sources: calibrate with the views taken after this long")
      ->capture_default_str();
  c->add_flag("--verbose", o->verbose, "List every rejected frame");
  auto* win = c->add_flag("--window", o->window,
                          "Show the frames, the detected corners, the view count and the coverage "
                          "in a window (default: for cameras when a display is set)");
  c->add_flag("--no-window", o->no_window, "Headless, also for a camera")->excludes(win);
  c->add_flag("--realtime", o->realtime,
              "Video files and folders: deliver the frames at the video's frame rate, as a "
              "camera would");
  c->add_flag("--test-mode", o->test_mode,
              "Window, for scripts: GL debug output, exit 4 on any GL error, JSON events on "
              "stdout");
  c->add_option(
      "--test-shots", o->test_shots,
      "Window, test mode: save the framebuffer to this folder when what is shown changes");
  c->add_option("--window-pos", o->window_pos, "Window position X Y")->expected(2);
  c->callback([o, &run] {
    run = [o]() {
      BoardGeometry board;
      parseBoardSize(o->board, "--board", board);
      if (!(o->square_mm > 0) || !std::isfinite(o->square_mm))
        throw InputError("--square: expected a positive size in mm");
      board.square_mm = o->square_mm;
      checkCalibrationOutPath(o->out, "--out");
      if (o->calib.min_views < 3) throw InputError("--min-views: at least 3");
      if (o->select.max_views < o->calib.min_views)
        throw InputError("--max-views " + std::to_string(o->select.max_views) +
                         " is below --min-views " + std::to_string(o->calib.min_views));
      if (!(o->select.max_edge_width_px > 0))
        throw InputError("--max-edge-width: expected a positive width in px");
#ifndef DIGITEYES_HAVE_UI
      if (o->window)
        throw InputError("--window: this digiteyes was built without the ui (DIGITEYES_BUILD_UI)");
#endif
      if (!o->test_shots.empty() && !o->test_mode)
        throw InputError("--test-shots: only with --test-mode");

      auto frames = std::make_unique<CalibrationFrames>(o->source, o->max_seconds, o->realtime);
      const bool window = o->window || (!o->no_window && frames->live() && haveDisplay());
#ifndef DIGITEYES_HAVE_UI
      (void)window;
#endif
      if ((o->test_mode || !o->window_pos.empty()) && !window)
        throw InputError(std::string(o->test_mode ? "--test-mode" : "--window-pos") +
                         ": only with a window (--window)");
      if (frames->live())
        std::cout << "live: hold the board still at different places, distances and tilts; "
                     "calibrating after "
                  << o->select.max_views << " views or " << o->max_seconds << " s"
                  << (window ? " (or on c or q in the window)" : "") << "\n";
      std::cout << "source: " << frames->describe() << "\n"
                << "board: " << board.cols << "x" << board.rows << " inner corners, "
                << board.square_mm << " mm squares\n";

      Collector collector(*o, board, frames->sequence());
#ifdef DIGITEYES_HAVE_UI
      if (window) {
        CalibrateWindowOptions wo;
        wo.title = "digiteyes calibrate - " + frames->describe();
        wo.pattern = board.patternSize();
        wo.min_views = o->calib.min_views;
        wo.max_views = o->select.max_views;
        wo.sequence = frames->sequence();
        wo.every_frame = !frames->live();
        wo.test_mode = o->test_mode;
        wo.test_shots = o->test_shots;
        wo.window_pos = o->window_pos;
        auto step = [&](CalibrationStep& st, const std::function<bool()>& cancelled) {
          cv::Mat image;
          if (!frames->next(image, st.label, st.unreadable, cancelled)) return false;
          st.index = frames->index();
          const bool more = collector.add(image, st.label, st.unreadable, st.verdict, st.log);
          if (!image.empty()) st.image = image.clone();  // the source reuses its buffer
          const ViewSelector* sel = collector.selector();
          if (sel) {
            st.views = static_cast<int>(sel->views().size());
            st.coverage = sel->coverage();
            for (const auto& v : sel->views()) st.view_corners.push_back(v.corners);
          }
          return more;
        };
        return runCalibrateWindow(wo, step, [&] { return collector.finish(); });
      }
#endif
      cv::Mat image;
      std::string label;
      bool unreadable = false;
      FrameVerdict verdict;
      while (frames->next(image, label, unreadable)) {
        std::string log;
        const bool more = collector.add(image, label, unreadable, verdict, log);
        std::cout << log;
        if (!more) break;
      }
      collector.finish();
      return 0;
    };
  });
}

}  // namespace digiteyes::app
