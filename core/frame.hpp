// The frame type shared by capture, tracker and view. A frame owns its pixels
// (8-bit BGR or gray); slots of the capture ring hold preallocated Frames that are
// recycled, so copying into `image` reuses its buffer when the size matches.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

#include <opencv2/core.hpp>

namespace digiteyes {

struct Frame {
  cv::Mat image;          // CV_8UC3 (BGR) or CV_8UC1
  int64_t t_ns = 0;       // capture timestamp (driver clock or file time), nanoseconds
  int64_t index = 0;      // 0-based frame number within the source
  uint64_t sequence = 0;  // driver sequence number (live sources), else == index
  bool end_of_stream = false;  // explicit end marker: no image
  bool skipped = false;   // the source could not decode this frame (message in `note`)
  std::string note;
};

// The steady clock (CLOCK_MONOTONIC on Linux) in nanoseconds: the clock of
// frame arrival times and latencies.
inline int64_t steadyNowNs() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

}  // namespace digiteyes
