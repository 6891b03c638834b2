#include "core/eval/plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.hpp"

namespace digiteyes {

namespace {

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kInk(40, 40, 40), kGrid(225, 225, 225), kFrame(120, 120, 120);

void text(cv::Mat& img, const std::string& s, cv::Point at, double scale, const cv::Scalar& c,
          int align_x = 0, int align_y = 0) {
  int base = 0;
  const cv::Size ts = cv::getTextSize(s, kFont, scale, 1, &base);
  // align: -1 left/top, 0 centre, 1 right/bottom (of the text box at `at`)
  at.x -= align_x == 0 ? ts.width / 2 : (align_x > 0 ? ts.width : 0);
  at.y += align_y == 0 ? ts.height / 2 : (align_y < 0 ? ts.height : 0);
  cv::putText(img, s, at, kFont, scale, c, 1, cv::LINE_AA);
}

void dashedLine(cv::Mat& img, cv::Point2d a, cv::Point2d b, const cv::Scalar& c, int th) {
  const double len = cv::norm(b - a);
  const double dash = 6, gap = 4;
  for (double s = 0; s < len; s += dash + gap) {
    const double e = std::min(len, s + dash);
    cv::line(img, a + (b - a) * (s / len), a + (b - a) * (e / len), c, th, cv::LINE_AA);
  }
}

}  // namespace

std::vector<double> niceTicks(double lo, double hi, int target) {
  if (!(hi > lo) || !std::isfinite(lo) || !std::isfinite(hi)) return {lo};
  const double raw = (hi - lo) / std::max(1, target);
  const double mag = std::pow(10.0, std::floor(std::log10(raw)));
  double step = mag;
  for (double m : {1.0, 2.0, 5.0, 10.0})
    if (m * mag >= raw) {
      step = m * mag;
      break;
    }
  // Multiples of the step, computed (not accumulated) so labels stay exact.
  std::vector<double> t;
  const long long k0 = static_cast<long long>(std::ceil(lo / step - 1e-9));
  const long long k1 = static_cast<long long>(std::floor(hi / step + 1e-9));
  for (long long k = k0; k <= k1 && t.size() < 1000; ++k)
    t.push_back(static_cast<double>(k) * step);
  return t;
}

std::string tickLabel(double v, double step) {
  int d = 0;
  while (d < 6 && std::abs(step * std::pow(10.0, d) - std::round(step * std::pow(10.0, d))) > 1e-6)
    ++d;
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", d, v);
  return buf;
}

std::pair<double, double> plotYRange(const PlotSpec& spec) {
  if (spec.y_range) {
    double y0 = spec.y_range->first, y1 = spec.y_range->second;
    if (y1 <= y0) {
      const double c = y0, h = std::max(1e-3, 0.5 * std::abs(c));
      y0 = c - h;
      y1 = c + h;
    }
    return {y0, y1};
  }
  double y0 = std::numeric_limits<double>::infinity(), y1 = -y0;
  for (const auto& s : spec.series)
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      y0 = std::min(y0, s.y[i]);
      y1 = std::max(y1, s.y[i]);
    }
  if (!std::isfinite(y0)) return {0, std::max(1.0, spec.min_y_span)};
  const bool nonnegative = spec.y_nonnegative && y0 >= 0;
  if (y1 - y0 < spec.min_y_span) {
    const double c = 0.5 * (y0 + y1);
    y0 = c - 0.5 * spec.min_y_span;
    y1 = c + 0.5 * spec.min_y_span;
    if (nonnegative && y0 < 0) {
      y1 -= y0;
      y0 = 0;
    }
    return {y0, y1};
  }
  if (y1 <= y0) {
    const double c = y0, h = std::max(1e-3, 0.5 * std::abs(c));
    return {c - h, c + h};
  }
  const double m = 0.06 * (y1 - y0);
  return {nonnegative ? std::max(0.0, y0 - m) : y0 - m, y1 + m};
}

cv::Mat renderPlot(const PlotSpec& spec) {
  cv::Mat img(spec.size, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 62, right = 12, top = spec.title.empty() ? 12 : 30, bottom = 44;
  const cv::Rect area(left, top, std::max(10, spec.size.width - left - right),
                      std::max(10, spec.size.height - top - bottom));
  // Data ranges.
  double x0 = std::numeric_limits<double>::infinity(), x1 = -x0;
  for (const auto& s : spec.series)
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) continue;
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
    }
  if (!std::isfinite(x0)) {
    x0 = 0;
    x1 = 1;
  }
  if (x1 <= x0) x1 = x0 + 1;
  const std::pair<double, double> yr = plotYRange(spec);
  const double y0 = yr.first, y1 = yr.second;
  auto px = [&](double x, double y) {
    return cv::Point2d(area.x + (x - x0) / (x1 - x0) * area.width,
                       area.y + area.height - (y - y0) / (y1 - y0) * area.height);
  };
  // Grid, ticks and labels.
  const auto xt = niceTicks(x0, x1, std::max(2, area.width / 90));
  const auto yt = niceTicks(y0, y1, std::max(2, area.height / 38));
  const double xs = xt.size() > 1 ? xt[1] - xt[0] : 1, ys = yt.size() > 1 ? yt[1] - yt[0] : 1;
  for (double x : xt) {
    const cv::Point2d p = px(x, y0);
    cv::line(img, {static_cast<int>(p.x), area.y}, {static_cast<int>(p.x), area.y + area.height},
             kGrid, 1);
    cv::line(img, {static_cast<int>(p.x), area.y + area.height},
             {static_cast<int>(p.x), area.y + area.height + 4}, kInk, 1);
    text(img, tickLabel(x, xs), {static_cast<int>(p.x), area.y + area.height + 8}, 0.38, kInk, 0,
         -1);
  }
  for (double y : yt) {
    const cv::Point2d p = px(x0, y);
    cv::line(img, {area.x, static_cast<int>(p.y)}, {area.x + area.width, static_cast<int>(p.y)},
             kGrid, 1);
    cv::line(img, {area.x - 4, static_cast<int>(p.y)}, {area.x, static_cast<int>(p.y)}, kInk, 1);
    text(img, tickLabel(y, ys), {area.x - 7, static_cast<int>(p.y)}, 0.38, kInk, 1, 0);
  }
  cv::rectangle(img, area, kFrame, 1);
  // Series, clipped to the plot area.
  cv::Mat roi = img(area);
  for (const auto& s : spec.series) {
    bool have = false;
    cv::Point2d prev;
    for (size_t i = 0; i < s.x.size() && i < s.y.size(); ++i) {
      if (!std::isfinite(s.x[i]) || !std::isfinite(s.y[i])) {
        have = false;
        continue;
      }
      const cv::Point2d p = px(s.x[i], s.y[i]) - cv::Point2d(area.x, area.y);
      if (have) {
        if (s.dashed)
          dashedLine(roi, prev, p, s.color, s.thickness);
        else
          cv::line(roi, prev, p, s.color, s.thickness, cv::LINE_AA);
      } else if (i + 1 >= s.x.size() || !std::isfinite(s.y[i + 1])) {
        cv::circle(roi, p, 1, s.color, cv::FILLED, cv::LINE_AA);  // an isolated point
      }
      prev = p;
      have = true;
    }
  }
  // Title and axis labels.
  if (!spec.title.empty()) text(img, spec.title, {spec.size.width / 2, 8}, 0.5, kInk, 0, -1);
  if (!spec.xlabel.empty())
    text(img, spec.xlabel, {area.x + area.width / 2, spec.size.height - 6}, 0.42, kInk, 0, 1);
  if (!spec.ylabel.empty()) {
    int base = 0;
    const cv::Size ts = cv::getTextSize(spec.ylabel, kFont, 0.42, 1, &base);
    cv::Mat lab(ts.height + base + 4, ts.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
    cv::putText(lab, spec.ylabel, {2, ts.height + 1}, kFont, 0.42, kInk, 1, cv::LINE_AA);
    cv::rotate(lab, lab, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int yy = std::max(0, area.y + area.height / 2 - lab.rows / 2);
    if (yy + lab.rows <= img.rows && lab.cols <= img.cols)
      lab.copyTo(img(cv::Rect(2, yy, lab.cols, lab.rows)));
  }
  // Legend, top right inside the plot.
  if (spec.legend) {
    int w = 0, n = 0;
    for (const auto& s : spec.series)
      if (!s.label.empty()) {
        int base = 0;
        w = std::max(w, cv::getTextSize(s.label, kFont, 0.38, 1, &base).width);
        ++n;
      }
    if (n > 0) {
      const int lh = 15, bw = w + 40, bh = n * lh + 8;
      // The corner of the plot with the fewest data points under the box.
      const cv::Rect corners[4] = {
          {area.x + area.width - bw - 6, area.y + 6, bw, bh},
          {area.x + 6, area.y + 6, bw, bh},
          {area.x + area.width - bw - 6, area.y + area.height - bh - 6, bw, bh},
          {area.x + 6, area.y + area.height - bh - 6, bw, bh}};
      int best = 0, best_count = -1;
      for (int k = 0; k < 4; ++k) {
        int cnt = 0;
        for (const auto& sr : spec.series)
          for (size_t i = 0; i < sr.x.size() && i < sr.y.size(); ++i)
            if (std::isfinite(sr.x[i]) && std::isfinite(sr.y[i]) &&
                corners[k].contains(px(sr.x[i], sr.y[i])))
              ++cnt;
        if (best_count < 0 || cnt < best_count) {
          best = k;
          best_count = cnt;
        }
      }
      const cv::Rect box = corners[best];
      cv::rectangle(img, box, cv::Scalar(255, 255, 255), cv::FILLED);
      cv::rectangle(img, box, kFrame, 1);
      int k = 0;
      for (const auto& s : spec.series) {
        if (s.label.empty()) continue;
        const int y = box.y + 4 + lh * k + lh / 2;
        if (s.dashed)
          dashedLine(img, cv::Point2d(box.x + 6, y), cv::Point2d(box.x + 28, y), s.color,
                     s.thickness);
        else
          cv::line(img, {box.x + 6, y}, {box.x + 28, y}, s.color, s.thickness, cv::LINE_AA);
        text(img, s.label, {box.x + 34, y}, 0.38, kInk, -1, 0);
        ++k;
      }
    }
  }
  return img;
}

cv::Mat plotGrid(const std::vector<cv::Mat>& panels, int cols) {
  if (panels.empty()) return cv::Mat(10, 10, CV_8UC3, cv::Scalar(255, 255, 255));
  cols = std::max(1, std::min(cols, static_cast<int>(panels.size())));
  int pw = 0, ph = 0;
  for (const auto& p : panels) {
    pw = std::max(pw, p.cols);
    ph = std::max(ph, p.rows);
  }
  const int rows = (static_cast<int>(panels.size()) + cols - 1) / cols;
  cv::Mat out(rows * ph, cols * pw, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t i = 0; i < panels.size(); ++i) {
    const int r = static_cast<int>(i) / cols, c = static_cast<int>(i) % cols;
    panels[i].copyTo(out(cv::Rect(c * pw, r * ph, panels[i].cols, panels[i].rows)));
  }
  return out;
}

void writePlotPng(const cv::Mat& image, const std::string& path) {
  bool ok = false;
  try {
    ok = cv::imwrite(path, image);
  } catch (const cv::Exception&) {
    ok = false;
  }
  if (!ok) throw InputError(path + ": cannot write plot image");
}

}  // namespace digiteyes
