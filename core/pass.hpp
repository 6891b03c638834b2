// The segmentation + residual + Jacobian pass over one image level
// (method.md §3-§5). referencePass is the report's list-priority algorithm,
// written plainly: paint templates least to most visible into a label map,
// then add the region term (Eq. 16) at each visible pixel, then scan each
// template's boundary and add the occlusion-boundary term (Eq. 18) where it
// covers another template. It stores J explicitly; it is the reference the
// one-pass scan-line kernel is tested against.
//
// Windows: the unit window m_j is anti-aliased at pixel scale, a linear ramp
// of width `ramp_px` across the boundary (M = clamp(0.5 + d / ramp)), so the
// composite and E are continuous in q and the boundary term is the exact
// derivative of the composite where the window is fractional. With at most
// two templates per pixel (opaque bodies, Sec. 5.4): the top one and the one
// it covers.
#pragma once

#include <map>
#include <vector>

#include <opencv2/core.hpp>

#include "core/normal_equations.hpp"
#include "core/templates.hpp"
#include "core/warp.hpp"

namespace digiteyes {

struct PassConfig {
  double ramp_px = 1.0;        // soft edge of the unit windows
  bool boundary_term = true;   // Eq. 18; off for the ablation
  bool windows = true;         // off: every template fully visible, no occlusion reasoning
  double huber_k = 0;          // > 0: Huber weights on residuals (LoG units)
};

struct PassInput {
  const cv::Mat* image = nullptr;      // LoG-filtered level image, CV_32F
  cv::Rect roi;                        // pixels of the error sum (fixed within a frame)
  const std::vector<LinkWarp>* warps = nullptr;
  std::vector<int> order;              // visibility order, most visible first
  std::vector<const LinkTemplate*> tpl;  // per link: the view in use (nullptr: none)
  const cv::Mat* background = nullptr;   // LoG background I_b (nullptr: 0)
  int num_dofs = 0;
};

struct Segmentation {
  std::vector<double> area;      // per link: window area (px), occluded or not
  std::vector<double> visible;   // per link: visible window area (px)
  std::vector<std::map<int, double>> occluders;  // per link: occluding link -> hidden area
  double sum_ii = 0, sum_cc = 0, sum_ic = 0;     // over modelled pixels, for confidence
  long modelled_pixels = 0;
  // Per link, over its visible pixels weighted by its visibility there
  // (transmittance times window): sums of I^2, T^2 and I T with the link's own
  // template value T, for the match score of one link.
  std::vector<double> link_ii, link_tt, link_it;
  double confidence() const;     // normalised correlation of image and composite
  // Normalised correlation of image and link j's template over its visible
  // pixels; 0 where too little of it is visible (under min_visible_px) or flat.
  double linkConfidence(int j, double min_visible_px = 20) const;
};

// Normalised correlation it / sqrt(ii tt) of sums over `n` pixels; 0 where
// either energy is at rounding-noise level (the LoG of a flat frame: ~1e-10
// per pixel, real texture 0.1..100), whose correlation is anything in [-1, 1]
// (tests/test_guards.cpp).
double normalisedCorrelation(double ii, double tt, double it, double n);

// Where the composites of two pass inputs over the same image can differ: the
// bounding box of every link whose window or template differs between them
// (both positions), and of the overlap of every pair of links whose order is
// flipped. Outside it the two passes see the same pixels, so E(a) - E(b)
// equals the difference of their energies over the returned rectangle alone
// (the ambiguity trials and the finger re-search compare inputs this way).
// Empty when the composites are the same.
cv::Rect changedRegion(const PassInput& a, const PassInput& b);

struct PassOutput {
  NormalEquations ne;
  Segmentation seg;
};

// want_jacobian = false: E and the segmentation only (line searches).
// composite/labels (optional, roi-sized): Ic and the top label per pixel.
PassOutput referencePass(const PassInput& in, const PassConfig& cfg, bool want_jacobian,
                         cv::Mat* composite = nullptr, cv::Mat* labels = nullptr);

}  // namespace digiteyes
