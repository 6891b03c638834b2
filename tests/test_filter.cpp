// The frame filtering the tracker runs each frame (core/log_filter): the gray
// pyramid computed only where the LoG of each level's region reads it equals
// the full-frame conversion and pyramid there, and the LoG is the same as on
// the full pyramid; a LoG image reused across frames is zero outside its
// current region (only the last region is cleared).
#include <gtest/gtest.h>

#include <random>

#include <opencv2/imgproc.hpp>

#include "core/log_filter.hpp"

using namespace digiteyes;

namespace {

cv::Mat noiseFrame(cv::Size size, int channels, int seed) {
  cv::Mat f(size, CV_8UC(channels));
  cv::RNG rng(seed);
  rng.fill(f, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(f, f, cv::Size(0, 0), 1.5);
  return f;
}

double maxAbsDiff(const cv::Mat& a, const cv::Mat& b) {
  double m = 0;
  cv::minMaxLoc(cv::abs(a - b), nullptr, &m);
  return m;
}

}  // namespace

TEST(GrayPyramidFor, EqualsTheFullPyramidWhereTheFiltersRead) {
  std::mt19937 rng(3);
  const FilterConfig fc;
  int cases = 0;
  for (cv::Size size : {cv::Size(640, 480), cv::Size(641, 359), cv::Size(97, 75)})
    for (int channels : {1, 3, 4})
      for (int levels : {1, 2, 3})
        for (int trial = 0; trial < 4; ++trial) {
          const cv::Mat frame = noiseFrame(size, channels, trial + 10 * channels);
          // A box anywhere, touching the borders in some trials.
          std::uniform_int_distribution<int> ux(-40, size.width - 10), uy(-40, size.height - 10), ul(8, 400);
          cv::Rect box(ux(rng), uy(rng), ul(rng), ul(rng));
          if (trial == 3) box = cv::Rect(0, 0, size.width, size.height);
          box &= cv::Rect(cv::Point(0, 0), size);
          if (box.empty()) box = cv::Rect(0, 0, 5, 5);
          std::vector<cv::Rect> rois;
          for (int l = 0; l < levels; ++l) {
            const int s = 1 << l;
            cv::Rect r(box.x / s, box.y / s, box.width / s + 1, box.height / s + 1);
            const cv::Size ls((size.width + s - 1) / s, (size.height + s - 1) / s);
            rois.push_back(r & cv::Rect(cv::Point(0, 0), ls));
          }
          cv::Mat gray;
          toGrayFloat(frame, gray);
          std::vector<cv::Mat> ref, part;
          buildPyramid(gray, levels, ref);
          // Stale content from another frame first: only the needed pixels may be rewritten.
          grayPyramidFor(noiseFrame(size, channels, 999), rois, fc, part);
          grayPyramidFor(frame, rois, fc, part);
          ASSERT_EQ(part.size(), ref.size());
          for (int l = 0; l < levels; ++l) {
            ASSERT_EQ(part[l].size(), ref[l].size()) << "level " << l;
            cv::Mat a, b;
            logFilter(ref[l], rois[l], fc, a);
            logFilter(part[l], rois[l], fc, b);
            EXPECT_LE(maxAbsDiff(a, b), 1e-4) << size << " channels " << channels << " level " << l << " roi " << rois[l];
            const int r = fc.ksize / 2;
            const cv::Rect read = cv::Rect(rois[l].x - r, rois[l].y - r, rois[l].width + 2 * r, rois[l].height + 2 * r) &
                                  cv::Rect(0, 0, ref[l].cols, ref[l].rows);
            EXPECT_LE(maxAbsDiff(part[l](read), ref[l](read)), 1e-3) << "level " << l;
          }
          ++cases;
        }
  EXPECT_EQ(cases, 3 * 3 * 3 * 4);
}

TEST(LogFilter, ReusedOutputIsZeroOutsideItsRegion) {
  const cv::Mat frame = noiseFrame(cv::Size(320, 240), 1, 5);
  cv::Mat gray;
  toGrayFloat(frame, gray);
  const FilterConfig fc;
  cv::Mat out;
  cv::Rect last;
  const cv::Rect rois[] = {cv::Rect(0, 0, 320, 240), cv::Rect(10, 20, 100, 80), cv::Rect(200, 150, 200, 200),
                           cv::Rect(50, 50, 30, 30)};
  for (const cv::Rect& roi : rois) {
    logFilter(gray, roi, fc, out, last.empty() ? nullptr : &last);
    cv::Mat fresh;
    logFilter(gray, roi, fc, fresh);
    EXPECT_EQ(maxAbsDiff(out, fresh), 0) << roi;
    last = roi;
  }
}
