#include "core/log_filter.hpp"

#include <cmath>

#include <opencv2/imgproc.hpp>

namespace digiteyes {

void toGrayFloat(const cv::Mat& image, cv::Mat& gray32f) {
  if (image.channels() == 3) {
    cv::Mat g;
    cv::cvtColor(image, g, cv::COLOR_BGR2GRAY);
    g.convertTo(gray32f, CV_32F);
  } else if (image.channels() == 4) {
    cv::Mat g;
    cv::cvtColor(image, g, cv::COLOR_BGRA2GRAY);
    g.convertTo(gray32f, CV_32F);
  } else {
    image.convertTo(gray32f, CV_32F);
  }
}

namespace {

struct Kernels {
  cv::Mat g, d2;  // 1D Gaussian and its second derivative
};

Kernels makeKernels(int ksize, double sigma) {
  Kernels k;
  k.g.create(ksize, 1, CV_32F);
  k.d2.create(ksize, 1, CV_32F);
  const int r = ksize / 2;
  double sum = 0;
  for (int i = -r; i <= r; ++i) sum += std::exp(-0.5 * i * i / (sigma * sigma));
  double mean_d2 = 0;
  for (int i = -r; i <= r; ++i) {
    double g = std::exp(-0.5 * i * i / (sigma * sigma)) / sum;
    k.g.at<float>(i + r) = float(g);
    double d2 = g * (i * i - sigma * sigma) / (sigma * sigma * sigma * sigma);
    k.d2.at<float>(i + r) = float(d2);
    mean_d2 += d2;
  }
  // A truncated kernel must still give zero on a flat image.
  for (int i = 0; i < ksize; ++i) k.d2.at<float>(i) -= float(mean_d2 / ksize);
  return k;
}

}  // namespace

void logFilter(const cv::Mat& gray, const cv::Rect& roi_in, const FilterConfig& cfg, cv::Mat& out) {
  CV_Assert(gray.type() == CV_32F && cfg.ksize % 2 == 1);
  if (out.size() != gray.size() || out.type() != CV_32F) out.create(gray.size(), CV_32F);
  out.setTo(0);
  cv::Rect roi = roi_in & cv::Rect(0, 0, gray.cols, gray.rows);
  if (roi.empty()) return;
  static thread_local int cached_k = 0;
  static thread_local double cached_s = 0;
  static thread_local Kernels K;
  if (cached_k != cfg.ksize || cached_s != cfg.sigma) {
    K = makeKernels(cfg.ksize, cfg.sigma);
    cached_k = cfg.ksize;
    cached_s = cfg.sigma;
  }
  // Filter a padded window so the roi's border pixels see real image content.
  const int r = cfg.ksize / 2;
  cv::Rect pad = cv::Rect(roi.x - r, roi.y - r, roi.width + 2 * r, roi.height + 2 * r) &
                 cv::Rect(0, 0, gray.cols, gray.rows);
  cv::Mat src = gray(pad), a, b;
  cv::sepFilter2D(src, a, CV_32F, K.d2, K.g, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
  cv::sepFilter2D(src, b, CV_32F, K.g, K.d2, cv::Point(-1, -1), 0, cv::BORDER_REPLICATE);
  cv::Rect inner(roi.x - pad.x, roi.y - pad.y, roi.width, roi.height);
  const float scale = float(-cfg.sigma * cfg.sigma);
  cv::Mat dst = out(roi);
  cv::addWeighted(a(inner), scale, b(inner), scale, 0.0, dst);
}

void buildPyramid(const cv::Mat& gray32f, int levels, std::vector<cv::Mat>& pyr) {
  pyr.resize(std::max(levels, 1));
  pyr[0] = gray32f;
  for (int l = 1; l < levels; ++l) cv::pyrDown(pyr[l - 1], pyr[l]);
}

}  // namespace digiteyes
