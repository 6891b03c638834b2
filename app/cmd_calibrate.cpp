// digiteyes calibrate: camera calibration from chessboard views in an image
// folder, a video file or a live camera (headless: progress in the terminal). Reports what it took
// and rejected, the image coverage and the per-view error, and writes OpenCV's calibration YAML.
#include <chrono>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/calibration.hpp"
#include "app/commands.hpp"
#include "capture/source.hpp"
#include "core/error.hpp"

namespace digiteyes::app {

namespace {

namespace fs = std::filesystem;

// Frames for calibration, in order, from capture's sources (the same --source URIs
// as track and live). Folder images are labelled by file name, other frames by number.
class CalibrationFrames {
 public:
  CalibrationFrames(const std::string& uri, double max_seconds)
      : uri_(uri), max_seconds_(max_seconds) {
    SourceOptions so;
    source_ = openSource(uri, so);
    const std::string path = uri.rfind("file:", 0) == 0 ? uri.substr(5) : uri;
    std::error_code ec;
    if (!source_->isLive() && fs::is_directory(path, ec)) files_ = listImageFolder(path);
    source_->start();
    start_ = std::chrono::steady_clock::now();
  }
  ~CalibrationFrames() { source_->stop(); }

  // False at the end of the source, or when a live source has run for max_seconds.
  // `unreadable` is set (image empty) for a frame the source could not decode.
  bool next(cv::Mat& image, std::string& label, bool& unreadable) {
    for (;;) {
      if (source_->isLive() && max_seconds_ > 0 &&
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
  bool live() const { return source_->isLive(); }
  std::string describe() const { return source_->description(); }

 private:
  std::string uri_;
  double max_seconds_;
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

}  // namespace

void addCalibrateCommand(CLI::App& app, Run& run) {
  struct Opts {
    std::string source, board, out;
    double square_mm = 0;
    ViewSelectionConfig select;
    CalibrationConfig calib;
    double min_coverage_cells = 7;
    double max_seconds = 120;
    bool verbose = false;
  };
  auto o = std::make_shared<Opts>();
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

      auto frames = std::make_unique<CalibrationFrames>(o->source, o->max_seconds);
      if (frames->live())
        std::cout << "live: hold the board still at different places, distances and tilts; "
                     "calibrating after "
                  << o->select.max_views << " views or " << o->max_seconds << " s\n";
      std::cout << "source: " << frames->describe() << "\n"
                << "board: " << board.cols << "x" << board.rows << " inner corners, "
                << board.square_mm << " mm squares\n";

      std::unique_ptr<ViewSelector> selector;
      cv::Size size;
      std::map<std::string, int> rejected_count;
      std::vector<std::pair<std::string, std::string>> rejected;  // label, reason
      std::vector<cv::Mat> samples;  // a few frames to diagnose a wrong --board
      int n_frames = 0, n_found = 0;
      std::string larger;  // size of a board with more corners than --board, if seen
      cv::Mat image;
      std::string label;
      bool unreadable = false;
      while (frames->next(image, label, unreadable)) {
        ++n_frames;
        if (unreadable) {
          ++rejected_count["unreadable"];
          rejected.emplace_back(label, "unreadable");
          continue;
        }
        if (!selector) {
          size = image.size();
          selector = std::make_unique<ViewSelector>(size, board.patternSize(), o->select,
                                                    frames->sequence());
        } else if (image.size() != size) {
          throw InputError("--source " + o->source + ": " + label + " is " +
                           std::to_string(image.cols) + "x" + std::to_string(image.rows) +
                           " but the frames before are " + std::to_string(size.width) + "x" +
                           std::to_string(size.height) + "; calibrate one camera mode at a time");
        }
        BoardDetection det = detectChessboard(image, board.patternSize());
        if (det.found) ++n_found;
        if (!det.found && samples.size() < 2 && n_frames % 10 == 1) {
          cv::Mat g;
          if (image.channels() == 3)
            cv::cvtColor(image, g, cv::COLOR_BGR2GRAY);
          else
            g = image.clone();
          samples.push_back(g);
        }
        ViewVerdict v = selector->offer(det, label);
        if (v == ViewVerdict::Accepted) {
          if (frames->sequence() || o->verbose)
            std::cout << "  view " << selector->views().size() << ": " << label << " (coverage "
                      << selector->coverage().coveredCells() << "/9)\n";
        } else if (v == ViewVerdict::Full) {
          break;
        } else {
          std::string why = verdictText(v);
          if (!det.larger_board.empty()) {
            // In the orientation the user wrote --board in.
            cv::Size l = det.larger_board;
            if ((l.width >= l.height) != (board.cols >= board.rows)) std::swap(l.width, l.height);
            larger = std::to_string(l.width) + "x" + std::to_string(l.height);
            why = "larger board (" + larger + ")";
          }
          ++rejected_count[why];
          rejected.emplace_back(label, why);
        }
        if (selector->full()) {
          std::cout << "  stopped reading at " << label << ": " << o->select.max_views
                    << " views (--max-views)\n";
          break;
        }
      }
      if (n_frames == 0) throw InputError("--source " + o->source + ": no frames");
      if (n_found == 0) {
        std::string msg = "--source " + o->source + ": no chessboard of " + o->board +
                          " inner corners found in any of " + std::to_string(n_frames) + " frames";
        std::string other =
            larger.empty() ? suggestBoardSize(samples, board.patternSize()) : larger;
        if (!other.empty())
          msg += "; a board of " + other + " inner corners is there: pass --board " + other;
        else
          msg += " (--board counts inner corners: a board of 10x7 squares is --board 9x6)";
        throw InputError(msg);
      }

      const auto& views = selector->views();
      std::cout << "views: " << views.size() << " taken from " << n_frames << " frames";
      if (!rejected.empty()) {
        std::cout << "; rejected " << rejected.size() << ":";
        bool first = true;
        for (const auto& [reason, n] : rejected_count) {
          std::cout << (first ? " " : ", ") << n << " " << reason;
          first = false;
        }
      }
      std::cout << "\n";
      // Stills are few and each one was chosen by the user: say which were not used.
      if (!frames->sequence() || o->verbose)
        for (const auto& [l, why] : rejected)
          std::cout << "  rejected " << l << ": " << why << "\n";

      if (static_cast<int>(views.size()) < o->calib.min_views) {
        std::string why;
        for (const auto& [reason, n] : rejected_count)
          why += (why.empty() ? "" : ", ") + std::to_string(n) + " " + reason;
        throw InputError("--source " + o->source + ": only " + std::to_string(views.size()) +
                         " usable views of the board (need at least " +
                         std::to_string(o->calib.min_views) + ")" +
                         (why.empty() ? "" : "; rejected " + why) +
                         ": add views with the board at other positions, distances and tilts");
      }

      Coverage cov = selector->coverage();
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
        res = calibrateViews(views, board, size, o->calib);
      } catch (const InputError& e) {
        throw InputError("--source " + o->source + ": " + e.what());
      }
      const Camera& cam = res.camera;
      std::cout << "calibration: " << res.views.size() << " views, "
                << res.views.size() * board.cornerCount() << " corners, RMS reprojection error "
                << fmt(res.rms_px, 3) << " px\n"
                << "  fx " << fmt(cam.fx, 2) << "  fy " << fmt(cam.fy, 2) << "  cx "
                << fmt(cam.cx, 2) << "  cy " << fmt(cam.cy, 2) << "  (" << cam.width << "x"
                << cam.height << ")\n"
                << "  k1 " << fmt(cam.k1, 5) << "  k2 " << fmt(cam.k2, 5) << "  p1 "
                << fmt(cam.p1, 5) << "  p2 " << fmt(cam.p2, 5) << "  k3 " << fmt(cam.k3, 5) << "\n"
                << "reprojection error per view (px):\n";
      for (size_t i = 0; i < res.views.size(); ++i)
        std::cout << "  " << res.views[i].label << "  " << fmt(res.view_rms_px[i], 3) << "\n";
      for (size_t i = 0; i < res.outliers.size(); ++i)
        std::cout << "  rejected " << res.outliers[i].label << ": outlier error "
                  << fmt(res.outlier_rms_px[i], 3) << " px\n";

      writeCalibrationYaml(o->out, res, board);
      std::cout << "wrote " << o->out << "\n";

      // Warnings last, so they are the last thing the user reads.
      if (cov.coveredCells() < o->min_coverage_cells)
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
      return 0;
    };
  });
}

}  // namespace digiteyes::app
