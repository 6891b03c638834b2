// Laplacian-of-Gaussian filtering of frames over the region the hand can
// reach (method.md §3: input and templates are both LoG-filtered; 13x13 in the
// report), and the image pyramid for coarse-to-fine tracking.
#pragma once

#include <opencv2/core.hpp>

namespace digiteyes {

struct FilterConfig {
  int ksize = 13;       // kernel side (odd)
  double sigma = 2.0;   // Gaussian sigma, px (at each pyramid level)
};

// Gray float image (0..255 scale) from an 8-bit BGR or gray frame.
void toGrayFloat(const cv::Mat& image, cv::Mat& gray32f);

// LoG of `gray32f` computed only inside `roi` (clipped to the image); the
// result is a full-size CV_32F image, zero outside roi. Scale-normalised
// (sigma^2) and sign-flipped so that bright blobs give positive responses.
// `stale` (optional): where `out`, already of this size and type, may hold
// non-zero values from an earlier call (its roi): only that is cleared, not
// the whole image.
void logFilter(const cv::Mat& gray32f, const cv::Rect& roi, const FilterConfig& cfg, cv::Mat& out,
               const cv::Rect* stale = nullptr);

// Level l is the image downsampled by 2^l (cv::pyrDown).
void buildPyramid(const cv::Mat& gray32f, int levels, std::vector<cv::Mat>& pyr);

// The gray float pyramid of an 8-bit BGR, BGRA or gray `image`, computed only
// where the LoG of each level's region reads it (rois[l] at level l, plus the
// kernel's reach, plus what cv::pyrDown reads for the level above): there it
// equals toGrayFloat + buildPyramid; elsewhere the levels keep what they held
// (zero when first allocated). Level l is the size cv::pyrDown gives.
void grayPyramidFor(const cv::Mat& image, const std::vector<cv::Rect>& rois, const FilterConfig& cfg,
                    std::vector<cv::Mat>& pyr);

}  // namespace digiteyes
