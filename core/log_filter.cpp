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

void logFilter(const cv::Mat& gray, const cv::Rect& roi_in, const FilterConfig& cfg, cv::Mat& out,
               const cv::Rect* stale) {
  CV_Assert(gray.type() == CV_32F && cfg.ksize % 2 == 1);
  const cv::Rect all(0, 0, gray.cols, gray.rows);
  if (out.size() != gray.size() || out.type() != CV_32F) {
    out.create(gray.size(), CV_32F);
    out.setTo(0);
  } else if (stale) {
    const cv::Rect s = *stale & all;
    if (!s.empty()) out(s).setTo(0);
  } else {
    out.setTo(0);
  }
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

void grayPyramidFor(const cv::Mat& image, const std::vector<cv::Rect>& rois, const FilterConfig& cfg,
                    std::vector<cv::Mat>& pyr) {
  CV_Assert(image.depth() == CV_8U && !rois.empty());
  const int levels = static_cast<int>(rois.size());
  std::vector<cv::Size> size(levels);
  size[0] = image.size();
  for (int l = 1; l < levels; ++l) size[l] = cv::Size((size[l - 1].width + 1) / 2, (size[l - 1].height + 1) / 2);
  // What each level must hold, top down: its roi plus the LoG's reach, and
  // the 5x5 pyrDown support of what the level above must hold (2 px more on
  // each side, so a crop's own border handling stays out of reach); origins
  // even, so that a crop's pyrDown lands on whole pixels of the next level.
  const int r = cfg.ksize / 2;
  auto grow = [](const cv::Rect& a, int m) { return cv::Rect(a.x - m, a.y - m, a.width + 2 * m, a.height + 2 * m); };
  std::vector<cv::Rect> need(levels);
  for (int l = levels - 1; l >= 0; --l) {
    cv::Rect n = rois[l].empty() ? cv::Rect() : grow(rois[l], r);
    if (l + 1 < levels && !need[l + 1].empty()) {
      const cv::Rect& u = need[l + 1];
      const cv::Rect d(2 * u.x - 4, 2 * u.y - 4, 2 * u.width + 8, 2 * u.height + 8);
      n |= d;
    }
    n &= cv::Rect(cv::Point(0, 0), size[l]);
    if (!n.empty()) {
      const int x0 = n.x & ~1, y0 = n.y & ~1;
      n = cv::Rect(x0, y0, n.x + n.width - x0, n.y + n.height - y0);
    }
    need[l] = n;
  }
  pyr.resize(levels);
  for (int l = 0; l < levels; ++l)
    if (pyr[l].size() != size[l] || pyr[l].type() != CV_32F) pyr[l] = cv::Mat::zeros(size[l], CV_32F);
  if (!need[0].empty()) {
    cv::Mat dst = pyr[0](need[0]);
    toGrayFloat(image(need[0]), dst);
    CV_Assert(dst.ptr<float>() == pyr[0].ptr<float>(need[0].y, need[0].x));  // written in place
  }
  for (int l = 1; l < levels; ++l) {
    const cv::Rect& s = need[l - 1];
    if (s.empty()) continue;
    cv::Rect d(s.x / 2, s.y / 2, (s.width + 1) / 2, (s.height + 1) / 2);
    d &= cv::Rect(cv::Point(0, 0), size[l]);
    cv::Mat dst = pyr[l](d);
    cv::pyrDown(pyr[l - 1](s), dst, d.size());
    CV_Assert(dst.ptr<float>() == pyr[l].ptr<float>(d.y, d.x));  // written in place
  }
}

}  // namespace digiteyes
