// digiteyes calibrate: camera calibration from chessboard views in an image
// folder or a video file (headless). Reports what it took and rejected, the
// image coverage and the per-view error, and writes OpenCV's calibration YAML.
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "app/calibration.hpp"
#include "app/commands.hpp"
#include "core/error.hpp"

namespace digiteyes::app {

namespace {

namespace fs = std::filesystem;

// Frames for calibration, in order. Until capture/ provides its sources this reads
// the two headless kinds directly with OpenCV; the --source spelling is capture's.
class CalibrationFrames {
 public:
  virtual ~CalibrationFrames() = default;
  // False at the end. An empty image means this frame could not be read.
  virtual bool next(cv::Mat& image, std::string& label) = 0;
  // Consecutive frames of one motion (steadiness can be judged), not separate stills.
  virtual bool sequence() const = 0;
  virtual std::string describe() const = 0;
};

class FolderFrames : public CalibrationFrames {
 public:
  explicit FolderFrames(const fs::path& dir) : dir_(dir) {
    for (const auto& e : fs::directory_iterator(dir)) {
      std::string ext = e.path().extension().string();
      std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
      static const char* kImage[] = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm", ".pnm", ".webp"};
      if (e.is_regular_file() && std::find(std::begin(kImage), std::end(kImage), ext) != std::end(kImage))
        files_.push_back(e.path());
    }
    std::sort(files_.begin(), files_.end());
    if (files_.empty()) throw InputError("--source " + dir.string() + ": folder holds no images (png, jpg, bmp, tif, pgm, ppm, webp)");
  }
  bool next(cv::Mat& image, std::string& label) override {
    if (i_ >= files_.size()) return false;
    label = files_[i_].filename().string();
    image = cv::imread(files_[i_].string(), cv::IMREAD_GRAYSCALE);
    ++i_;
    return true;
  }
  bool sequence() const override { return false; }
  std::string describe() const override {
    return "folder " + dir_.string() + " (" + std::to_string(files_.size()) + " images)";
  }

 private:
  fs::path dir_;
  std::vector<fs::path> files_;
  size_t i_ = 0;
};

class VideoFrames : public CalibrationFrames {
 public:
  explicit VideoFrames(const std::string& path) : path_(path) {
    if (!cap_.open(path) || !cap_.isOpened())
      throw InputError("--source " + path + ": cannot open as a video file (nor is it a folder of images)");
  }
  bool next(cv::Mat& image, std::string& label) override {
    cv::Mat frame;
    if (!cap_.read(frame) || frame.empty()) return false;
    label = "frame " + std::to_string(n_++);
    image = frame;
    return true;
  }
  bool sequence() const override { return true; }
  std::string describe() const override { return "video " + path_; }

 private:
  std::string path_;
  cv::VideoCapture cap_;
  int n_ = 0;
};

std::unique_ptr<CalibrationFrames> openFrames(const std::string& source) {
  for (const char* live : {"v4l2:", "libcamera:", "synth:"})
    if (source.rfind(live, 0) == 0)
      throw InputError("--source " + source +
                       ": live calibration needs the live view, which is not built yet; record a video "
                       "or a folder of images of the board and calibrate from that");
  std::error_code ec;
  if (fs::is_directory(source, ec)) return std::make_unique<FolderFrames>(source);
  if (fs::exists(source, ec)) return std::make_unique<VideoFrames>(source);
  throw InputError("--source " + source + ": no such file or folder");
}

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
        if (cv::findChessboardCorners(small, s, c, cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK))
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
    bool verbose = false;
  };
  auto o = std::make_shared<Opts>();
  auto* c = app.add_subcommand("calibrate", "Calibrate the camera from chessboard views (folder of images or video)");
  c->add_option("--source", o->source, "Image folder or video file showing a chessboard")->required();
  c->add_option("--board", o->board, "Inner corners COLSxROWS, e.g. 9x6 for a board of 10x7 squares")->required();
  c->add_option("--square", o->square_mm, "Side of one square, mm")->required();
  c->add_option("--out", o->out, "Calibration YAML to write (OpenCV format)")->required();
  c->add_option("--max-views", o->select.max_views, "Stop after this many views")->capture_default_str();
  c->add_option("--min-views", o->calib.min_views, "Fail with fewer usable views")->capture_default_str();
  c->add_option("--steady-px", o->select.steady_px,
                "Video: a view needs the corners to have moved less than this since the previous frame (0: off)")
      ->capture_default_str();
  c->add_option("--max-edge-width", o->select.max_edge_width_px,
                "Reject views whose board edges are wider (blur), px")
      ->capture_default_str();
  c->add_flag("--verbose", o->verbose, "List every rejected frame");
  c->callback([o, &run] {
    run = [o]() {
      BoardGeometry board;
      parseBoardSize(o->board, "--board", board);
      if (!(o->square_mm > 0) || !std::isfinite(o->square_mm)) throw InputError("--square: expected a positive size in mm");
      board.square_mm = o->square_mm;
      checkCalibrationOutPath(o->out, "--out");
      if (o->calib.min_views < 3) throw InputError("--min-views: at least 3");
      if (o->select.max_views < o->calib.min_views)
        throw InputError("--max-views " + std::to_string(o->select.max_views) + " is below --min-views " +
                         std::to_string(o->calib.min_views));
      if (!(o->select.max_edge_width_px > 0)) throw InputError("--max-edge-width: expected a positive width in px");

      auto frames = openFrames(o->source);
      std::cout << "source: " << frames->describe() << "\n"
                << "board: " << board.cols << "x" << board.rows << " inner corners, " << board.square_mm
                << " mm squares\n";

      std::unique_ptr<ViewSelector> selector;
      cv::Size size;
      std::map<std::string, int> rejected_count;
      std::vector<std::pair<std::string, std::string>> rejected;  // label, reason
      std::vector<cv::Mat> samples;  // a few frames to diagnose a wrong --board
      int n_frames = 0, n_found = 0;
      cv::Mat image;
      std::string label;
      while (frames->next(image, label)) {
        ++n_frames;
        if (image.empty()) {
          ++rejected_count["unreadable"];
          rejected.emplace_back(label, "unreadable");
          continue;
        }
        if (!selector) {
          size = image.size();
          selector = std::make_unique<ViewSelector>(size, board.patternSize(), o->select, frames->sequence());
        } else if (image.size() != size) {
          throw InputError("--source " + o->source + ": " + label + " is " + std::to_string(image.cols) + "x" +
                           std::to_string(image.rows) + " but the frames before are " + std::to_string(size.width) +
                           "x" + std::to_string(size.height) + "; calibrate one camera mode at a time");
        }
        BoardDetection det = detectChessboard(image, board.patternSize());
        if (det.found) ++n_found;
        if (!det.found && samples.size() < 2 && n_frames % 10 == 1) {
          cv::Mat g;
          if (image.channels() == 3) cv::cvtColor(image, g, cv::COLOR_BGR2GRAY); else g = image.clone();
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
          ++rejected_count[verdictText(v)];
          rejected.emplace_back(label, verdictText(v));
        }
        if (selector->full()) break;
      }
      if (n_frames == 0) throw InputError("--source " + o->source + ": no frames");
      if (n_found == 0) {
        std::string msg = "--source " + o->source + ": no chessboard of " + o->board + " inner corners found in any of " +
                          std::to_string(n_frames) + " frames";
        std::string other = suggestBoardSize(samples, board.patternSize());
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
        for (const auto& [l, why] : rejected) std::cout << "  rejected " << l << ": " << why << "\n";

      if (static_cast<int>(views.size()) < o->calib.min_views) {
        std::string why;
        for (const auto& [reason, n] : rejected_count) why += (why.empty() ? "" : ", ") + std::to_string(n) + " " + reason;
        throw InputError("--source " + o->source + ": only " + std::to_string(views.size()) +
                         " usable views of the board (need at least " + std::to_string(o->calib.min_views) + ")" +
                         (why.empty() ? "" : "; rejected " + why) +
                         ": add views with the board at other positions, distances and tilts");
      }

      Coverage cov = selector->coverage();
      std::cout << "coverage: corners in " << cov.coveredCells() << " of 9 cells of a 3x3 grid over the image (corners per cell):\n";
      for (int r = 0; r < 3; ++r) {
        std::cout << " ";
        for (int k = 0; k < 3; ++k) std::cout << std::setw(7) << cov.corners_per_cell[static_cast<size_t>(r * 3 + k)];
        std::cout << "\n";
      }

      CalibrationResult res = calibrateViews(views, board, size, o->calib);
      const Camera& cam = res.camera;
      std::cout << "calibration: " << res.views.size() << " views, " << res.views.size() * board.cornerCount()
                << " corners, RMS reprojection error " << fmt(res.rms_px, 3) << " px\n"
                << "  fx " << fmt(cam.fx, 2) << "  fy " << fmt(cam.fy, 2) << "  cx " << fmt(cam.cx, 2) << "  cy "
                << fmt(cam.cy, 2) << "  (" << cam.width << "x" << cam.height << ")\n"
                << "  k1 " << fmt(cam.k1, 5) << "  k2 " << fmt(cam.k2, 5) << "  p1 " << fmt(cam.p1, 5) << "  p2 "
                << fmt(cam.p2, 5) << "  k3 " << fmt(cam.k3, 5) << "\n"
                << "reprojection error per view (px):\n";
      for (size_t i = 0; i < res.views.size(); ++i)
        std::cout << "  " << res.views[i].label << "  " << fmt(res.view_rms_px[i], 3) << "\n";
      for (size_t i = 0; i < res.outliers.size(); ++i)
        std::cout << "  rejected " << res.outliers[i].label << ": outlier error " << fmt(res.outlier_rms_px[i], 3)
                  << " px\n";

      writeCalibrationYaml(o->out, res, board);
      std::cout << "wrote " << o->out << "\n";

      // Warnings last, so they are the last thing the user reads.
      if (cov.coveredCells() < o->min_coverage_cells)
        std::cerr << "digiteyes: warning: poor coverage: board corners fall in only " << cov.coveredCells()
                  << " of 9 image cells (empty: " << cov.emptyCellNames()
                  << "); distortion there is extrapolated - add views with the board in those parts of the image\n";
      if (res.rms_px > 1.0)
        std::cerr << "digiteyes: warning: RMS reprojection error " << fmt(res.rms_px, 2)
                  << " px is high (a flat, sharp board gives well under 0.5 px): check the board is flat and "
                     "--square and --board are right\n";
      if (static_cast<int>(res.views.size()) < 10)
        std::cerr << "digiteyes: warning: only " << res.views.size()
                  << " views; 15 to 30 different ones give a more reliable distortion estimate\n";
      return 0;
    };
  });
}

}  // namespace digiteyes::app
