#include "core/calib/calibration.hpp"

#include <algorithm>
#include <cctype>
#include <cfloat>
#include <chrono>
#include <cmath>
#include <ctime>
#include <filesystem>

#include <unistd.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"
#include "core/std_regex.hpp"
#include "core/output_file.hpp"

namespace digiteyes::calib {

namespace fs = std::filesystem;

std::vector<cv::Point3f> BoardGeometry::objectPoints() const {
  std::vector<cv::Point3f> p;
  p.reserve(static_cast<size_t>(cornerCount()));
  for (int r = 0; r < rows; ++r)
    for (int c = 0; c < cols; ++c)
      p.emplace_back(static_cast<float>(c * square_mm), static_cast<float>(r * square_mm), 0.f);
  return p;
}

void parseBoardSize(const std::string& text, const std::string& option, BoardGeometry& board) {
  static const std::regex re(R"(\s*(\d+)\s*[xX]\s*(\d+)\s*)");
  std::smatch m;
  if (!std::regex_match(text, m, re))
    throw InputError(option + ": expected COLSxROWS inner corners (e.g. 9x6), got '" + text + "'");
  const int c = std::stoi(m[1]), r = std::stoi(m[2]);
  // OpenCV's detector needs at least 3 x 3 inner corners; one of the two sides
  // even and the other odd makes the board's orientation unambiguous, but is not required.
  if (c < 3 || r < 3 || c > 50 || r > 50)
    throw InputError(option + ": " + text + ": each side must count 3 to 50 inner corners");
  board.cols = c;
  board.rows = r;
}

// ---------------------------------------------------------------------------
// Detection

namespace {

cv::Mat toGray(const cv::Mat& image) {
  if (image.channels() == 1) return image;
  cv::Mat g;
  cv::cvtColor(image, g, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return g;
}

double minNeighbourSpacing(const std::vector<cv::Point2f>& c, cv::Size pattern) {
  double best = 1e9;
  for (int r = 0; r < pattern.height; ++r) {
    for (int k = 0; k < pattern.width; ++k) {
      const cv::Point2f& p = c[static_cast<size_t>(r * pattern.width + k)];
      if (k + 1 < pattern.width)
        best = std::min(best, cv::norm(p - c[static_cast<size_t>(r * pattern.width + k + 1)]));
      if (r + 1 < pattern.height)
        best = std::min(best, cv::norm(p - c[static_cast<size_t>((r + 1) * pattern.width + k)]));
    }
  }
  return best;
}

double bilinear(const cv::Mat& g, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  if (x0 < 0 || y0 < 0 || x0 + 1 >= g.cols || y0 + 1 >= g.rows) return std::nan("");
  const double fx = x - x0, fy = y - y0;
  const uint8_t* r0 = g.ptr<uint8_t>(y0);
  const uint8_t* r1 = g.ptr<uint8_t>(y0 + 1);
  return (1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x0 + 1]) +
         fy * ((1 - fx) * r1[x0] + fx * r1[x0 + 1]);
}

// 10%-90% rise width (px) of the intensity profile from the centre `a` of one square
// to the centre `b` of its neighbour across their shared edge; NaN if unusable.
double riseWidth(const cv::Mat& g, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const double len = (b - a).norm();
  if (len < 4) return std::nan("");
  const double step = 0.25;
  const int n = static_cast<int>(len / step) + 1;
  std::vector<double> prof(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    Eigen::Vector2d p = a + (b - a) * (double(i) / (n - 1));
    prof[static_cast<size_t>(i)] = bilinear(g, p.x(), p.y());
    if (!std::isfinite(prof[static_cast<size_t>(i)])) return std::nan("");
  }
  // The levels of the two squares: means over the outer fifths of the profile.
  const int k = std::max(1, n / 5);
  double lo = 0, hi = 0;
  for (int i = 0; i < k; ++i) {
    lo += prof[static_cast<size_t>(i)] / k;
    hi += prof[static_cast<size_t>(n - 1 - i)] / k;
  }
  if (std::abs(hi - lo) < 20) return std::nan("");  // no edge worth measuring
  int i10 = -1, i90 = -1;
  for (int i = 0; i < n; ++i) {
    const double t = (prof[static_cast<size_t>(i)] - lo) / (hi - lo);
    if (i10 < 0 && t >= 0.1) i10 = i;
    if (i90 < 0 && t >= 0.9) i90 = i;
  }
  if (i10 < 0 || i90 < i10) return std::nan("");
  return (i90 - i10) * len / (n - 1);
}

// Median rise width over the edges between inner corners, profiles running between
// the centres of the two squares on either side (as cv::estimateChessboardSharpness
// does, which is not used because it prints to stdout on small boards).
double edgeWidthPx(const cv::Mat& g, const std::vector<cv::Point2f>& c, cv::Size pattern) {
  auto at = [&](int r, int k) {
    const cv::Point2f& p = c[static_cast<size_t>(r * pattern.width + k)];
    return Eigen::Vector2d(p.x, p.y);
  };
  std::vector<double> w;
  for (int r = 0; r + 1 < pattern.height; ++r) {
    for (int k = 0; k + 1 < pattern.width; ++k) {
      const Eigen::Vector2d down = at(r + 1, k) - at(r, k), right = at(r, k + 1) - at(r, k);
      // Edge along the row (r, k)-(r, k+1): squares above and below it.
      const Eigen::Vector2d m_row = 0.5 * (at(r, k) + at(r, k + 1));
      const double a = riseWidth(g, m_row - 0.5 * down, m_row + 0.5 * down);
      // Edge along the column (r, k)-(r+1, k): squares left and right of it.
      const Eigen::Vector2d m_col = 0.5 * (at(r, k) + at(r + 1, k));
      const double b = riseWidth(g, m_col - 0.5 * right, m_col + 0.5 * right);
      if (std::isfinite(a)) w.push_back(a);
      if (std::isfinite(b)) w.push_back(b);
    }
  }
  if (w.empty()) return std::nan("");
  std::nth_element(w.begin(), w.begin() + static_cast<long>(w.size() / 2), w.end());
  return w[w.size() / 2];
}

}  // namespace

BoardDetection detectChessboard(const cv::Mat& image, cv::Size pattern,
                                const DetectionConfig& cfg) {
  BoardDetection d;
  if (image.empty()) return d;
  cv::Mat gray = toGray(image);
  const int side = std::max(gray.cols, gray.rows);
  const double scale = side > cfg.max_detect_side_px ? double(cfg.max_detect_side_px) / side : 1.0;
  cv::Mat small = gray;
  if (scale < 1) cv::resize(gray, small, cv::Size(), scale, scale, cv::INTER_AREA);
  std::vector<cv::Point2f> corners;
  // The classic detector with its fast check is quick on frames without a board and
  // never takes part of a larger board for the board, but it misses boards near the
  // image border or strongly tilted. The sector-based detector finds those (about
  // 100 ms at 640x480); asked to report larger boards, it also tells us when the
  // printed board has more corners than --board says.
  const int flags =
      cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE | cv::CALIB_CB_FAST_CHECK;
  if (!cv::findChessboardCorners(small, pattern, corners, flags)) {
    cv::Mat meta;
    if (!cv::findChessboardCornersSB(small, pattern, corners, cv::CALIB_CB_LARGER, meta)) return d;
    const cv::Size found(meta.cols, meta.rows);
    if (found == cv::Size(pattern.height, pattern.width) &&
        corners.size() == static_cast<size_t>(pattern.area())) {
      // The same board numbered along the other side: transpose into rows of
      // pattern.width (a mirrored numbering of a plane is still a rigid pose).
      std::vector<cv::Point2f> t(corners.size());
      for (int r = 0; r < pattern.height; ++r)
        for (int k = 0; k < pattern.width; ++k)
          t[static_cast<size_t>(r * pattern.width + k)] =
              corners[static_cast<size_t>(k * pattern.height + r)];
      corners = std::move(t);
    } else if (found != pattern || corners.size() != static_cast<size_t>(pattern.area())) {
      d.larger_board = found;
      return d;
    }
  }
  if (scale < 1) {
    // Pixel centres: x_full = (x_small + 0.5) / s - 0.5.
    for (auto& p : corners)
      p = cv::Point2f(float((p.x + 0.5) / scale - 0.5), float((p.y + 0.5) / scale - 0.5));
  }
  // The refinement window must not reach the neighbouring corners, or their edges
  // pull the estimate; OpenCV's usual 11 x 11 half-window is the upper bound.
  const int half = std::clamp(static_cast<int>(0.4 * minNeighbourSpacing(corners, pattern)), 2, 11);
  cv::cornerSubPix(gray, corners, cv::Size(half, half), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::EPS + cv::TermCriteria::COUNT, 50, 0.001));
  for (const auto& p : corners)
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || p.x < 0 || p.y < 0 || p.x > gray.cols - 1 ||
        p.y > gray.rows - 1)
      return d;
  d.found = true;
  d.corners = std::move(corners);
  d.edge_width_px = edgeWidthPx(gray, d.corners, pattern);
  return d;
}

const char* verdictText(ViewVerdict v) {
  switch (v) {
    case ViewVerdict::Accepted:
      return "accepted";
    case ViewVerdict::NoBoard:
      return "no board";
    case ViewVerdict::Blurred:
      return "blurred";
    case ViewVerdict::Moving:
      return "moving";
    case ViewVerdict::TooSimilar:
      return "too similar";
    case ViewVerdict::Full:
      return "enough views";
  }
  return "?";
}

// ---------------------------------------------------------------------------
// View selection

namespace {

// Max corner displacement, allowing for the detector's 180-degree ordering ambiguity.
double maxDisplacement(const std::vector<cv::Point2f>& a, const std::vector<cv::Point2f>& b) {
  if (a.size() != b.size() || a.empty()) return 1e9;
  double same = 0, reversed = 0;
  const size_t n = a.size();
  for (size_t i = 0; i < n; ++i) {
    same = std::max(same, double(cv::norm(a[i] - b[i])));
    reversed = std::max(reversed, double(cv::norm(a[i] - b[n - 1 - i])));
  }
  return std::min(same, reversed);
}

}  // namespace

int Coverage::coveredCells() const {
  return static_cast<int>(
      std::count_if(corners_per_cell.begin(), corners_per_cell.end(), [](int n) { return n > 0; }));
}

std::string Coverage::emptyCellNames() const {
  static const char* names[9] = {"top-left", "top",         "top-right", "left",        "centre",
                                 "right",    "bottom-left", "bottom",    "bottom-right"};
  std::string s;
  for (int i = 0; i < 9; ++i)
    if (corners_per_cell[static_cast<size_t>(i)] == 0)
      s += (s.empty() ? "" : ", ") + std::string(names[i]);
  return s;
}

ViewSelector::ViewSelector(cv::Size image_size, cv::Size pattern, ViewSelectionConfig cfg,
                           bool sequence)
    : image_size_(image_size), pattern_(pattern), cfg_(cfg), sequence_(sequence) {}

ViewDescriptor ViewSelector::describe(const std::vector<cv::Point2f>& c) const {
  ViewDescriptor v;
  cv::Point2f mean(0, 0);
  for (const auto& p : c) mean += p;
  mean *= 1.0f / static_cast<float>(c.size());
  v.centre_px = Eigen::Vector2d(mean.x, mean.y);
  const int W = pattern_.width, H = pattern_.height;
  const cv::Point2f q[4] = {c[0], c[static_cast<size_t>(W - 1)], c[static_cast<size_t>(W * H - 1)],
                            c[static_cast<size_t>(W * (H - 1))]};
  double area2 = 0;
  for (int i = 0; i < 4; ++i) area2 += q[i].x * q[(i + 1) % 4].y - q[(i + 1) % 4].x * q[i].y;
  v.size_px = std::sqrt(std::abs(area2) / 2);
  // Tilt from perspective foreshortening: the nearer of two opposite sides of the
  // outer quadrilateral is the longer. With d the distance between the two sides'
  // midpoints and f a focal length, ln(near / far) ~ d sin(tilt) / f, so each pair
  // gives sin(tilt) along the direction between the midpoints. Continuous, unlike a
  // pose from PnP, whose near-frontal solutions flip between two mirror tilts. f is
  // nominal (the larger image side, about 53 degrees across): it only scales the
  // angle, and the true one is what we are estimating.
  const double f = std::max(image_size_.width, image_size_.height);
  v.tilt = Eigen::Vector2d::Zero();
  auto toE = [](const cv::Point2f& p) { return Eigen::Vector2d(p.x, p.y); };
  for (int pair = 0; pair < 2; ++pair) {
    const Eigen::Vector2d a0 = toE(q[pair]), a1 = toE(q[pair + 1]);
    const Eigen::Vector2d b0 = toE(q[(pair + 2) % 4]), b1 = toE(q[(pair + 3) % 4]);
    const Eigen::Vector2d between = 0.5 * (a0 + a1) - 0.5 * (b0 + b1);
    const double la = (a1 - a0).norm(), lb = (b1 - b0).norm(), dist = between.norm();
    if (la > 0 && lb > 0 && dist > 0) v.tilt += f * std::log(la / lb) / dist * between / dist;
  }
  return v;
}

bool ViewSelector::similar(const ViewDescriptor& a, const ViewDescriptor& b) const {
  const double diag = std::hypot(image_size_.width, image_size_.height);
  if ((a.centre_px - b.centre_px).norm() >= cfg_.min_centre_shift * diag) return false;
  if (std::abs(std::log(a.size_px / b.size_px)) >= std::log1p(cfg_.min_scale_change)) return false;
  if ((a.tilt - b.tilt).norm() >= std::sin(cfg_.min_tilt_change_deg * M_PI / 180)) return false;
  return true;
}

ViewVerdict ViewSelector::offer(const BoardDetection& d, const std::string& label) {
  std::vector<cv::Point2f> previous = std::move(previous_corners_);
  previous_corners_.clear();
  if (!d.found || d.corners.size() != static_cast<size_t>(pattern_.area()))
    return ViewVerdict::NoBoard;
  previous_corners_ = d.corners;
  if (full()) return ViewVerdict::Full;
  if (d.edge_width_px > cfg_.max_edge_width_px) return ViewVerdict::Blurred;
  // Without a board in the frame before, steadiness cannot be judged yet.
  if (sequence_ && cfg_.steady_px > 0 && maxDisplacement(d.corners, previous) > cfg_.steady_px)
    return ViewVerdict::Moving;
  ViewDescriptor desc = describe(d.corners);
  for (const auto& v : views_)
    if (similar(desc, v.descriptor)) return ViewVerdict::TooSimilar;
  views_.push_back({label, d.corners, desc});
  return ViewVerdict::Accepted;
}

Coverage ViewSelector::coverage() const {
  Coverage cov;
  for (const auto& v : views_) {
    for (const auto& p : v.corners) {
      const int cx = std::clamp(static_cast<int>(3 * (p.x + 0.5) / image_size_.width), 0, 2);
      const int cy = std::clamp(static_cast<int>(3 * (p.y + 0.5) / image_size_.height), 0, 2);
      ++cov.corners_per_cell[static_cast<size_t>(cy * 3 + cx)];
    }
  }
  return cov;
}

// ---------------------------------------------------------------------------
// Calibration

namespace {

struct Fit {
  cv::Mat K, D;
  double rms = 0;
  std::vector<double> view_rms;
};

Fit fitCamera(const std::vector<CalibrationView>& views, const BoardGeometry& board,
              cv::Size image_size) {
  std::vector<std::vector<cv::Point3f>> obj(views.size(), board.objectPoints());
  std::vector<std::vector<cv::Point2f>> img;
  for (const auto& v : views) img.push_back(v.corners);
  Fit f;
  std::vector<cv::Mat> rvecs, tvecs;
  try {
    f.rms = cv::calibrateCamera(
        obj, img, image_size, f.K, f.D, rvecs, tvecs, 0,
        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, DBL_EPSILON));
  } catch (const cv::Exception& e) {
    throw InputError("calibration failed in OpenCV (" + e.err +
                     "): the views are probably too few or too alike");
  }
  for (size_t i = 0; i < views.size(); ++i) {
    std::vector<cv::Point2f> proj;
    cv::projectPoints(obj[i], rvecs[i], tvecs[i], f.K, f.D, proj);
    double e2 = 0;
    for (size_t k = 0; k < proj.size(); ++k) {
      const cv::Point2f d = proj[k] - views[i].corners[k];
      e2 += d.dot(d);
    }
    f.view_rms.push_back(std::sqrt(e2 / proj.size()));
  }
  return f;
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

}  // namespace

CalibrationResult calibrateViews(const std::vector<CalibrationView>& views,
                                 const BoardGeometry& board, cv::Size image_size,
                                 const CalibrationConfig& cfg) {
  const auto need = [&](size_t have, const std::string& what) {
    if (have < static_cast<size_t>(cfg.min_views))
      throw InputError("only " + std::to_string(have) + " " + what + " (need at least " +
                       std::to_string(cfg.min_views) +
                       "): add views with the board at other positions, distances and tilts");
  };
  need(views.size(), "usable views of the board");
  CalibrationResult r;
  r.views = views;
  Fit fit;
  for (int round = 0;; ++round) {
    fit = fitCamera(r.views, board, image_size);
    if (round == cfg.outlier_rounds) break;
    const double limit = std::max(cfg.outlier_factor * median(fit.view_rms), cfg.outlier_min_px);
    std::vector<size_t> bad;
    for (size_t i = 0; i < r.views.size(); ++i)
      if (fit.view_rms[i] > limit) bad.push_back(i);
    // When a third or more disagree, the views are not the problem: keep them and
    // let the high RMS speak.
    if (bad.empty() || 3 * bad.size() >= r.views.size()) break;
    for (auto it = bad.rbegin(); it != bad.rend(); ++it) {
      r.outliers.push_back(r.views[*it]);
      r.outlier_rms_px.push_back(fit.view_rms[*it]);
      r.views.erase(r.views.begin() + static_cast<long>(*it));
    }
    need(r.views.size(),
         "views left after dropping " + std::to_string(r.outliers.size()) + " with outlier error");
  }
  r.rms_px = fit.rms;
  r.view_rms_px = fit.view_rms;
  cv::Mat K, D;
  fit.K.convertTo(K, CV_64F);
  fit.D.convertTo(D, CV_64F);
  D = D.reshape(1, 1);
  Camera& c = r.camera;
  c.width = image_size.width;
  c.height = image_size.height;
  c.fx = K.at<double>(0, 0);
  c.fy = K.at<double>(1, 1);
  c.cx = K.at<double>(0, 2);
  c.cy = K.at<double>(1, 2);
  double* dst[5] = {&c.k1, &c.k2, &c.p1, &c.p2, &c.k3};
  for (int i = 0; i < 5 && i < D.cols; ++i) *dst[i] = D.at<double>(0, i);
  bool finite = std::isfinite(r.rms_px);
  for (double v : {c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2, c.k3})
    finite = finite && std::isfinite(v);
  if (!finite || !(c.fx > 0) || !(c.fy > 0) || c.cx < 0 || c.cx > c.width || c.cy < 0 ||
      c.cy > c.height)
    throw InputError("calibration did not converge to a plausible camera (fx " +
                     std::to_string(c.fx) + ", cx " + std::to_string(c.cx) +
                     "): add views with the board tilted 20-45 degrees and near the image corners");
  return r;
}

double reprojectionRmsPx(const Camera& cam, const BoardGeometry& board,
                         const std::vector<cv::Point2f>& corners) {
  cv::Matx33d K(cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1);
  cv::Matx<double, 1, 5> D(cam.k1, cam.k2, cam.p1, cam.p2, cam.k3);
  std::vector<cv::Point3f> obj = board.objectPoints();
  cv::Vec3d rvec, tvec;
  cv::solvePnP(obj, corners, K, D, rvec, tvec, false, cv::SOLVEPNP_IPPE);
  cv::solvePnPRefineLM(obj, corners, K, D, rvec, tvec);
  std::vector<cv::Point2f> proj;
  cv::projectPoints(obj, rvec, tvec, K, D, proj);
  double e2 = 0;
  for (size_t k = 0; k < proj.size(); ++k) {
    const cv::Point2f d = proj[k] - corners[k];
    e2 += d.dot(d);
  }
  return std::sqrt(e2 / proj.size());
}

// ---------------------------------------------------------------------------
// Output

void checkCalibrationOutPath(const std::string& path, const std::string& option) {
  fs::path p(path);
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char ch) { return std::tolower(ch); });
  if (ext != ".yaml" && ext != ".yml")
    throw InputError(option + ": " + path +
                     ": expected a .yaml or .yml file name (OpenCV calibration YAML)");
  fs::path dir = p.parent_path().empty() ? fs::path(".") : p.parent_path();
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw InputError(option + ": " + path + ": folder " + dir.string() + " does not exist");
  if (fs::is_directory(p, ec)) throw InputError(option + ": " + path + ": is a folder");
}

void writeCalibrationYaml(const std::string& path, const CalibrationResult& r,
                          const BoardGeometry& board) {
  // A hidden temporary beside the target with its extension (FileStorage picks
  // the format from it), renamed over it when read back; a device is written
  // in place (core/output_file).
  OutputFile out(path);
  const fs::path tmp = out.path();
  try {
    saveCamera(r.camera, tmp.string());
    // The extra keys go into the same YAML document (FileStorage's APPEND mode would
    // start a second one, which readers of the first never see).
    cv::FileStorage extra("extra.yaml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY |
                                            cv::FileStorage::FORMAT_YAML);
    std::time_t now = std::time(nullptr);
    char when[64];
    std::strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
    extra << "calibration_time" << when;
    extra << "nr_of_frames" << static_cast<int>(r.views.size());
    extra << "board_width" << board.cols << "board_height" << board.rows;
    extra << "square_size" << board.square_mm;
    extra << "avg_reprojection_error" << r.rms_px;
    extra << "per_view_reprojection_errors" << cv::Mat(r.view_rms_px, true);
    std::string body = extra.releaseAndGetString();
    const std::string header = "%YAML:1.0\n---\n";
    if (body.rfind(header, 0) == 0) body = body.substr(header.size());
    {
      FILE* f = std::fopen(tmp.c_str(), "a");
      if (!f) throw InputError(path + ": cannot write calibration file");
      const bool ok = std::fwrite(body.data(), 1, body.size(), f) == body.size();
      if (std::fclose(f) != 0 || !ok) throw InputError(path + ": write failed (disk full?)");
    }
    // Read it back the way every other command will before it takes the real name.
    Camera back = loadCamera(tmp.string());
    cv::FileStorage check(tmp.string(), cv::FileStorage::READ);
    if (back.width != r.camera.width || std::abs(back.fx - r.camera.fx) > 1e-9 * r.camera.fx ||
        static_cast<int>(check["nr_of_frames"]) != static_cast<int>(r.views.size()))
      throw InputError(path + ": calibration file did not read back as written");
    check.release();
    out.commit();
  } catch (const std::exception& e) {
    if (dynamic_cast<const InputError*>(&e) && std::string(e.what()).rfind(path, 0) == 0) throw;
    throw InputError(path + ": cannot write the calibration file (" + e.what() + ")");
  }
}

}  // namespace digiteyes::calib
