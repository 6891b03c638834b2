// Drawing a detection over an image with OpenCV (overlays of `digiteyes
// detect`, docs pictures): the crop's rotated square, the 21 keypoints and
// the hand's bones, coloured per finger, and a status line.
#pragma once

#include <string>

#include <opencv2/core.hpp>

#include "core/detect/hand_detector.hpp"

namespace digiteyes::detect {

void drawDetection(cv::Mat& bgr, const HandDetection& d, const std::string& status);

}  // namespace digiteyes::detect
