// The numbers around the two MediaPipe Hands networks, without the networks:
// the palm detector's SSD anchors, decoding of its raw outputs (sigmoid scores,
// anchor offsets), weighted non-maximum suppression, the letterbox that maps a
// frame to the detector's square input, and the rotated hand rectangle that
// the landmark network is run on (from a palm, or from the last landmarks),
// as MediaPipe's hand graphs compute them. Pure functions; any thread.
#pragma once

#include <array>
#include <cmath>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

namespace digiteyes::detect {

// An anchor of the palm detector: centre in the unit square (unit size).
struct Anchor {
  float cx = 0, cy = 0;
};
// MediaPipe's SSD anchors for the 128x128 palm model: strides 8, 16, 16, 16,
// one aspect ratio with the interpolated scale (2 anchors a cell), layers of
// one stride merged: 16x16x2 then 8x8x6 = 896 anchors.
const std::vector<Anchor>& palmAnchors();

// A square frame of side `size` holding the image, scaled to fit and centred
// (MediaPipe's keep-aspect-ratio letterbox). Pixels are continuous
// coordinates: pixel i covers [i, i+1).
struct Letterbox {
  double scale = 1;        // input pixels per image pixel
  double pad_x = 0, pad_y = 0;  // input pixels left of / above the image
  int size = 128;
  static Letterbox fit(int width, int height, int size);
  Eigen::Vector2d toImage(const Eigen::Vector2d& input_px) const {
    return {(input_px.x() - pad_x) / scale, (input_px.y() - pad_y) / scale};
  }
  // 2x3 map from image pixel indices to input pixel indices (for cv::warpAffine).
  cv::Mat imageToInput() const;
};

// One palm, in image pixels.
struct Palm {
  Eigen::Vector2d center{0, 0};  // box centre
  double width = 0, height = 0;  // box size
  std::array<Eigen::Vector2d, 7> keypoints{};  // 0 wrist, 2 middle-finger MCP (MediaPipe's order)
  float score = 0;               // sigmoid of the logit
  Palm() {
    for (auto& k : keypoints) k.setZero();
  }
};

// Raw outputs: `logits` n values, `boxes` n x 18 (cx, cy, w, h, 7 x (x, y) in
// input pixels, offsets from the anchor centre). Palms scoring at least
// min_score, in image pixels. Logits are clipped to [-100, 100] before the
// sigmoid (MediaPipe's score clipping: a naive exp of -145 underflows).
std::vector<Palm> decodePalms(const float* logits, const float* boxes, int n, const Letterbox& lb,
                              float min_score);

// Weighted non-maximum suppression (MediaPipe's WEIGHTED overlap type): the
// best-scoring palm absorbs every remaining palm whose box overlaps it by
// IoU > iou; the kept box and keypoints are the score-weighted means of the
// absorbed ones, the score the best's. Highest score first.
std::vector<Palm> weightedNms(std::vector<Palm> palms, float iou);
double boxIou(const Palm& a, const Palm& b);

// A rotated rectangle in image pixels: the crop the landmark network sees. A
// crop point p (from the crop's centre, in units of the crop's size) lands at
// center + R(rotation) diag(width, height) p, R the 2D rotation in image
// coordinates (y down): the crop's up is the hand's wrist-to-fingers axis.
struct HandRect {
  Eigen::Vector2d center{0, 0};
  double width = 0, height = 0;
  double rotation = 0;  // radians
  bool valid() const { return width > 1 && height > 1 && center.allFinite() && std::isfinite(rotation); }
};

// MediaPipe's rotation of a hand axis from `from` (wrist) to `to`: the angle
// that turns the axis to point up in the crop, normalised to [-pi, pi].
double handRotation(const Eigen::Vector2d& from, const Eigen::Vector2d& to);

// Box of a palm -> the hand crop: rotated by wrist -> middle MCP, shifted
// half a box toward the fingers, squared on the long side and scaled 2.6x
// (MediaPipe's palm_detection -> hand rect transformation).
HandRect rectFromPalm(const Palm& palm);

// Landmarks (21, image pixels) -> the next frame's crop: rotated by the wrist
// and the MCPs of index, middle and ring, bounding box of the palm and finger
// base landmarks in the rotated frame, shifted 0.1 toward the fingers,
// squared, scaled 2x (MediaPipe's hand_landmark_landmarks_to_roi).
HandRect rectFromLandmarks(const std::array<Eigen::Vector2d, 21>& lm);

// The 2x3 map from crop pixel indices (size x size) to image pixel indices,
// for cv::warpAffine with WARP_INVERSE_MAP; and the point map for landmarks
// (continuous crop coordinates -> continuous image coordinates).
cv::Mat cropToImage(const HandRect& r, int size);
Eigen::Vector2d cropPointToImage(const HandRect& r, int size, const Eigen::Vector2d& crop_px);

}  // namespace digiteyes::detect
