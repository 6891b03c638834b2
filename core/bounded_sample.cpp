// BoundedSample: reservoir sampling in fixed memory; see bounded_sample.hpp.
#include "core/bounded_sample.hpp"

#include <algorithm>

namespace digiteyes {

void BoundedSample::add(double v) {
  sum_ += v;
  max_ = n_ == 0 ? v : std::max(max_, v);
  ++n_;
  if (v_.size() < kSize) {
    v_.push_back(static_cast<float>(v));
    return;
  }
  // Reservoir sampling (Vitter's algorithm R): the n-th value replaces a
  // random stored one with probability kSize / n, so the kSize stored values
  // stay a uniform sample of all n, in fixed memory.
  rng_ ^= rng_ >> 12;
  rng_ ^= rng_ << 25;
  rng_ ^= rng_ >> 27;
  const uint64_t r = rng_ * 0x2545F4914F6CDD1DULL;
  const auto k =
      static_cast<int64_t>(r % static_cast<uint64_t>(n_));  // 0..n-1 (modulo bias < 2^-40)
  if (k < static_cast<int64_t>(kSize)) v_[static_cast<std::size_t>(k)] = static_cast<float>(v);
}

double BoundedSample::quantile(double q) const {
  if (v_.empty()) return 0;
  std::vector<float> v = v_;
  const std::size_t i = std::min(
      v.size() - 1, static_cast<std::size_t>(std::max(0.0, q) * static_cast<double>(v.size())));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(i), v.end());
  return v[i];
}

}  // namespace digiteyes
