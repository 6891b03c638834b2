// The PNG fast path; see png_decode.hpp. Format: the PNG specification
// (ISO/IEC 15948), chunks, IHDR, the five adaptive filter types of method 0.
#include "capture/png_decode.hpp"

#include <cstdlib>
#include <cstring>

#include <libdeflate.h>
#include <opencv2/imgproc.hpp>

namespace digiteyes {
namespace {

uint32_t be32(const uint8_t* p) {
  return (uint32_t{p[0]} << 24) | (uint32_t{p[1]} << 16) | (uint32_t{p[2]} << 8) | uint32_t{p[3]};
}

bool isType(const uint8_t* t, const char* name) { return std::memcmp(t, name, 4) == 0; }

// Ancillary chunks that do not change what cv::imdecode(IMREAD_COLOR) returns
// for 8-bit grey/RGB/RGBA (OpenCV applies no gamma, colour profile or
// background); any other chunk sends the file to the fallback.
bool harmlessAncillary(const uint8_t* t) {
  static const char* kNames[] = {"tEXt", "zTXt", "iTXt", "tIME", "pHYs", "gAMA", "cHRM", "sRGB", "iCCP"};
  for (const char* n : kNames)
    if (isType(t, n)) return true;
  return false;
}

// Undoes one scanline's filter in place; `up` is the previous (already
// unfiltered) row, all zeros for the first. BPP bytes per pixel.
template <int BPP>
bool unfilterRow(int filter, uint8_t* x, const uint8_t* up, size_t n) {
  switch (filter) {
    case 0:  // None
      return true;
    case 1:  // Sub
      for (size_t i = BPP; i < n; ++i) x[i] = static_cast<uint8_t>(x[i] + x[i - BPP]);
      return true;
    case 2:  // Up
      for (size_t i = 0; i < n; ++i) x[i] = static_cast<uint8_t>(x[i] + up[i]);
      return true;
    case 3:  // Average
      for (size_t i = 0; i < BPP; ++i) x[i] = static_cast<uint8_t>(x[i] + (up[i] >> 1));
      for (size_t i = BPP; i < n; ++i) x[i] = static_cast<uint8_t>(x[i] + ((x[i - BPP] + up[i]) >> 1));
      return true;
    case 4:  // Paeth: the neighbour (left a, up b, up-left c) nearest a + b - c, ties a, b, c
      for (size_t i = 0; i < BPP; ++i) x[i] = static_cast<uint8_t>(x[i] + up[i]);
      for (size_t i = BPP; i < n; ++i) {
        const int a = x[i - BPP], b = up[i], c = up[i - BPP];
        const int pa = std::abs(b - c), pb = std::abs(a - c), pc = std::abs(a + b - 2 * c);
        const int pred = (pa <= pb && pa <= pc) ? a : (pb <= pc ? b : c);
        x[i] = static_cast<uint8_t>(x[i] + pred);
      }
      return true;
    default:  // not a filter type of method 0: corrupt data
      return false;
  }
}

template <int BPP>
bool unfilterImage(uint8_t* raw, const uint8_t* zero_row, size_t row_bytes, size_t rows) {
  const size_t stride = row_bytes + 1;
  const uint8_t* up = zero_row;
  for (size_t y = 0; y < rows; ++y) {
    uint8_t* r = raw + y * stride;
    if (!unfilterRow<BPP>(r[0], r + 1, up, row_bytes)) return false;
    up = r + 1;
  }
  return true;
}

}  // namespace

PngFastDecoder::PngFastDecoder() : inflater_(libdeflate_alloc_decompressor()) {}

PngFastDecoder::~PngFastDecoder() {
  if (inflater_) libdeflate_free_decompressor(inflater_);
}

bool PngFastDecoder::decode(const uint8_t* data, size_t size, cv::Mat& out, bool gray) {
  static const uint8_t kSignature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  corrupt_ = false;
  if (!inflater_ || size < 8 || std::memcmp(data, kSignature, 8) != 0) return false;
  // What libpng rejects too: the caller skips cv::imdecode (and its noise).
  auto broken = [this] {
    corrupt_ = true;
    return false;
  };
  if (size < 8 + 25) return broken();  // not even a whole IHDR
  uint32_t width = 0, height = 0;
  int channels = 0;
  bool have_header = false, have_end = false, idat_done = false;
  idat_.clear();
  size_t p = 8;
  while (p + 12 <= size) {
    const uint32_t len = be32(data + p);
    if (len > 0x7fffffffu || len > size - p - 12) return broken();  // short file
    const uint8_t* type = data + p + 4;
    const uint8_t* body = type + 4;
    if (libdeflate_crc32(0, type, len + 4) != be32(body + len))  // bad CRC: libpng's error for a critical chunk
      return (type[0] & 0x20) ? false : broken();
    if (!have_header) {
      // IHDR first: 8-bit, compression 0, filter method 0, no interlace; grey, RGB or RGBA.
      if (!isType(type, "IHDR") || len != 13) return false;
      width = be32(body);
      height = be32(body + 4);
      if (body[8] != 8 || body[10] != 0 || body[11] != 0 || body[12] != 0) return false;
      channels = body[9] == 0 ? 1 : body[9] == 2 ? 3 : body[9] == 6 ? 4 : 0;
      if (channels == 0) return false;
      // Large images go to OpenCV, which has its own size limits.
      if (width == 0 || height == 0 || width > (1u << 16) || height > (1u << 16) ||
          uint64_t{width} * height > (uint64_t{1} << 26))
        return false;
      have_header = true;
    } else if (isType(type, "IDAT")) {
      if (idat_done) return false;  // IDAT chunks must be consecutive
      idat_.insert(idat_.end(), body, body + len);
    } else if (isType(type, "IEND")) {
      have_end = true;
      break;
    } else if (harmlessAncillary(type)) {
      if (!idat_.empty()) idat_done = true;
    } else {
      return false;  // PLTE, tRNS, eXIf, unknown...: libpng's business
    }
    p += 12 + size_t{len};
  }
  if (have_header && !have_end) return broken();  // cut short before IEND
  if (!have_header || !have_end || idat_.empty()) return false;

  const size_t row_bytes = size_t{width} * static_cast<size_t>(channels);
  const size_t stride = row_bytes + 1;  // each scanline starts with its filter type
  raw_.resize(stride * height);
  // Exactly the image's bytes, no more and no fewer; Adler-32 checked.
  if (libdeflate_zlib_decompress(inflater_, idat_.data(), idat_.size(), raw_.data(), raw_.size(), nullptr) !=
      LIBDEFLATE_SUCCESS)
    return broken();  // corrupt or short image data (a format this decoder handles in full)
  zero_row_.assign(row_bytes, 0);
  const bool ok = channels == 1   ? unfilterImage<1>(raw_.data(), zero_row_.data(), row_bytes, height)
                  : channels == 3 ? unfilterImage<3>(raw_.data(), zero_row_.data(), row_bytes, height)
                                  : unfilterImage<4>(raw_.data(), zero_row_.data(), row_bytes, height);
  if (!ok) return broken();  // a filter type that does not exist
  const cv::Mat rows(static_cast<int>(height), static_cast<int>(width), CV_8UC(channels), raw_.data() + 1, stride);
  if (gray) {
    // The same fixed-point luma as BGR2GRAY of the swapped image (the weights
    // follow the channels); a grey PNG is its own luma.
    if (channels == 1)
      rows.copyTo(out);
    else
      cv::cvtColor(rows, out, channels == 3 ? cv::COLOR_RGB2GRAY : cv::COLOR_RGBA2GRAY);
  } else {
    cv::cvtColor(rows, out, channels == 1 ? cv::COLOR_GRAY2BGR : channels == 3 ? cv::COLOR_RGB2BGR : cv::COLOR_RGBA2BGR);
  }
  return true;
}

}  // namespace digiteyes
