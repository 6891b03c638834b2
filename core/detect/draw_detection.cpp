#include "core/detect/draw_detection.hpp"

#include <opencv2/imgproc.hpp>

namespace digiteyes::detect {

void drawDetection(cv::Mat& bgr, const HandDetection& d, const std::string& status) {
  const int scale = std::max(1, std::min(bgr.cols, bgr.rows) / 480);
  if (d.rect.valid()) {
    for (int k = 0; k < 4; ++k) {
      static const double corner[5][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}, {0, 0}};
      const auto a = cropPointToImage(d.rect, 1, {corner[k][0], corner[k][1]});
      const auto b = cropPointToImage(d.rect, 1, {corner[k + 1][0], corner[k + 1][1]});
      cv::line(bgr, {int(a.x()), int(a.y())}, {int(b.x()), int(b.y())},
               d.from_palm ? cv::Scalar(0, 200, 255) : cv::Scalar(200, 200, 200), scale, cv::LINE_AA);
    }
  }
  if (d.found) {
    // Finger colours (BGR): thumb, index, middle, ring, pinky.
    static const cv::Scalar color[5] = {{0, 128, 255}, {0, 255, 0}, {255, 200, 0}, {255, 0, 255}, {0, 255, 255}};
    auto px = [&](int i) { return cv::Point(int(d.keypoints2d[i].x()), int(d.keypoints2d[i].y())); };
    for (int f = 0; f < 5; ++f) {
      int prev = 0;
      for (int j = 1; j <= 4; ++j) {
        const int k = 4 * f + j;
        cv::line(bgr, px(prev), px(k), color[f], 2 * scale, cv::LINE_AA);
        prev = k;
      }
    }
    cv::line(bgr, px(5), px(9), {255, 255, 255}, scale, cv::LINE_AA);
    cv::line(bgr, px(9), px(13), {255, 255, 255}, scale, cv::LINE_AA);
    cv::line(bgr, px(13), px(17), {255, 255, 255}, scale, cv::LINE_AA);
    cv::line(bgr, px(0), px(17), {255, 255, 255}, scale, cv::LINE_AA);
    for (int i = 0; i < 21; ++i) cv::circle(bgr, px(i), 3 * scale, {255, 255, 255}, cv::FILLED, cv::LINE_AA);
  }
  if (!status.empty()) {
    cv::putText(bgr, status, {8, 20 * scale}, cv::FONT_HERSHEY_SIMPLEX, 0.5 * scale, {0, 0, 0}, 3 * scale, cv::LINE_AA);
    cv::putText(bgr, status, {8, 20 * scale}, cv::FONT_HERSHEY_SIMPLEX, 0.5 * scale, {255, 255, 255}, scale,
                cv::LINE_AA);
  }
}

}  // namespace digiteyes::detect
