// A fast decoder for the common PNG frames of image folders (what `digiteyes
// synth`, OpenCV and most tools write): 8-bit grey, RGB or RGBA, not
// interlaced. It gives exactly what cv::imdecode(bytes, cv::IMREAD_COLOR) gives
// (8-bit BGR, bit for bit; tests/test_sources.cpp checks every filter type
// against libpng), in about 40 % of the time: libdeflate's inflate instead of
// zlib's (the zlib stream's Adler-32 and every chunk's CRC-32 still checked),
// the scanline filters undone in place, one cvtColor into the frame's own
// buffer. Anything else -- another format, bit depth or colour type, a palette,
// interlacing, a chunk it does not know, a bad CRC, corrupt or short data --
// makes decode() return false without touching `out`, and the caller falls
// back to cv::imdecode, which decodes or rejects the file as before.
// Threads: one decoder per thread (it keeps its scratch buffers).
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

struct libdeflate_decompressor;

namespace digiteyes {

class PngFastDecoder {
 public:
  PngFastDecoder();
  ~PngFastDecoder();
  PngFastDecoder(const PngFastDecoder&) = delete;
  PngFastDecoder& operator=(const PngFastDecoder&) = delete;

  // True: `out` holds the image as CV_8UC3 BGR (its buffer reused when the
  // size matches); with `gray`, as CV_8UC1, exactly cv::cvtColor(that BGR
  // image, COLOR_BGR2GRAY). False: not handled here (see above); `out` unchanged.
  bool decode(const uint8_t* data, size_t size, cv::Mat& out, bool gray = false);
  bool decode(const std::vector<uint8_t>& bytes, cv::Mat& out, bool gray = false) {
    return decode(bytes.data(), bytes.size(), out, gray);
  }
  // After a false decode(): true when the bytes are a PNG that libpng rejects
  // as well (cut short, no IEND, a critical chunk's CRC wrong, corrupt image
  // data), so the caller need not hand it to cv::imdecode, whose libpng
  // prints "libpng error: ..." on the terminal (issue 18: library noise).
  bool corrupt() const { return corrupt_; }

 private:
  libdeflate_decompressor* inflater_ = nullptr;
  std::vector<uint8_t> idat_, raw_, zero_row_;
  bool corrupt_ = false;
};

}  // namespace digiteyes
