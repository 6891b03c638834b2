// The one-pass scan-line kernel (method.md §5, the design card's tracker):
// each template's window boundary, deformed into the image, becomes a convex
// polygon of half-planes; each image row is walked once, link spans (fully
// inside / on the soft edge) are intersected and ordered by the visibility
// order, and for each pixel, once, the residual, the region term and (on
// window edges over another template) the boundary term are accumulated
// straight into the normal equations, without J or a label map.
//
// Structure exploited: every contribution of link i at a pixel is psi^T Phi_i,
// with psi a 6-vector (affine: image gradient times (u, v, 1)) or 9-vector
// (perspective) and Phi_i fixed per link and pass, restricted to the DOFs of
// the link's own chain. Pixels add psi psi^T into a small per-link moment
// matrix (cross-link blocks only where windows overlap on edges), and H, b are
// assembled once at the end. The per-pixel psi are buffered per link in small
// float blocks (structure of arrays) and summed block-wise with 4-wide SIMD
// into double moments, so float rounding stays bounded by the block size.
// Row bands run on a persistent pool of threads with per-band accumulators
// merged in band order, so results do not depend on the thread count. It must
// equal referencePass (pass.hpp); tests/test_onepass.cpp holds the two equal.
#pragma once

#include <memory>

#include "core/pass.hpp"

namespace digiteyes {

class OnePassKernel {
 public:
  explicit OnePassKernel(int threads = 1);
  ~OnePassKernel();
  OnePassKernel(const OnePassKernel&) = delete;
  OnePassKernel& operator=(const OnePassKernel&) = delete;

  // Same contract as referencePass. Falls back to it for a link polygon that
  // is not convex.
  PassOutput run(const PassInput& in, const PassConfig& cfg, bool want_jacobian);

  // Residual-only mode: E and the pixel count over the same composited pixels
  // as run(), nothing else (no Jacobian, no segmentation): the floor of a
  // pass, and all a line search needs.
  struct Residual {
    double E = 0;
    long pixels = 0;
  };
  Residual residual(const PassInput& in, const PassConfig& cfg);

  int threads() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace digiteyes
