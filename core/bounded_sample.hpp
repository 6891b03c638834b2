// A series summarised in bounded memory (count, mean, max, quantiles), for
// the rates and latencies of runs of any length; used by the pipeline
// (capture/pipeline) and the sessions (core/session). One thread at a time.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace digiteyes {

// A series summarised in bounded memory, for runs of any length (the soak's
// 10^6 frames): count, mean and max over every value; quantiles from a uniform
// random sample of at most kSize values (reservoir sampling; exact while there
// are at most kSize values).
class BoundedSample {
 public:
  static constexpr std::size_t kSize = std::size_t{1} << 16;
  BoundedSample() { v_.reserve(kSize); }
  void add(double v);
  int64_t count() const { return n_; }
  double mean() const { return n_ ? sum_ / static_cast<double>(n_) : 0; }
  double max() const { return max_; }
  // The q-quantile (0..1) of the sample; 0 when empty.
  double quantile(double q) const;
  std::size_t stored() const { return v_.size(); }
  std::size_t capacity() const { return v_.capacity(); }

 private:
  std::vector<float> v_;
  double sum_ = 0, max_ = 0;
  int64_t n_ = 0;
  uint64_t rng_ = 0x9e3779b97f4a7c15ULL;  // xorshift64* state (fixed seed: reproducible summaries)
};

}  // namespace digiteyes
