// Line plots drawn with OpenCV for evaluation reports: axes with "nice" ticks,
// tick labels, axis labels, a title, a legend, gaps where a value is NaN.
// Pure functions returning 8-bit BGR images; used by eval (any thread).
#pragma once

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/core.hpp>

namespace digiteyes {

struct PlotSeries {
  std::string label;
  std::vector<double> x, y;  // same length; NaN in y leaves a gap
  cv::Scalar color{0, 0, 0};
  int thickness = 1;
  bool dashed = false;
};

struct PlotSpec {
  std::string title, xlabel, ylabel;
  std::vector<PlotSeries> series;
  cv::Size size{640, 360};
  bool legend = true;
  std::optional<std::pair<double, double>> y_range;  // default: from the data
  // The least height of the y axis when it comes from the data: a still value
  // (a joint that does not move) then shows as a flat line, not its noise
  // magnified to fill the panel. Widened about the data's middle. 0: no minimum.
  double min_y_span = 0;
  // Values that cannot be negative (errors): the axis from the data does not go below 0.
  bool y_nonnegative = false;
};

// The y axis' [lo, hi] of a plot: y_range, or the data's range with a margin,
// at least min_y_span high.
std::pair<double, double> plotYRange(const PlotSpec& spec);

// About `target` round tick values (1, 2 or 5 times a power of ten) covering [lo, hi].
std::vector<double> niceTicks(double lo, double hi, int target = 5);
// A tick label with as many decimals as the tick step needs.
std::string tickLabel(double v, double step);

cv::Mat renderPlot(const PlotSpec& spec);
// Panels laid out in rows of `cols`, on white.
cv::Mat plotGrid(const std::vector<cv::Mat>& panels, int cols);
// Writes a PNG; throws InputError naming the path when it cannot.
void writePlotPng(const cv::Mat& image, const std::string& path);

}  // namespace digiteyes
