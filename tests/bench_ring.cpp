// Ring throughput (Google Benchmark): two threads, one producer one consumer,
// small elements (the ring's own cost) and 640x480 BGR frames (memcpy-bound,
// what the capture thread really moves), both policies.
// Run: build-release/tests/bench_ring (figures in docs/capture.md).
#include <atomic>
#include <cstring>
#include <thread>

#include <benchmark/benchmark.h>

#include "capture/ring.hpp"
#include "core/frame.hpp"

namespace digiteyes {
namespace {

struct Small {
  uint64_t seq = 0;
  uint64_t pad[7] = {};
};

// Items per second through the ring with a consumer that drains as fast as it
// can. kLatestWins also reports the fraction dropped.
template <RingPolicy kPolicy>
void BM_RingSmall(benchmark::State& state) {
  const size_t capacity = static_cast<size_t>(state.range(0));
  constexpr uint64_t kBatch = 200000;
  uint64_t total = 0, drops = 0;
  for (auto _ : state) {
    SpscRing<Small> ring(capacity, kPolicy);
    std::atomic<bool> done{false};
    std::thread consumer([&] {
      uint64_t got = 0;
      for (;;) {
        Small* s = ring.waitFront(std::chrono::milliseconds(50));
        if (!s) {
          if (done.load(std::memory_order_acquire) && !ring.front()) break;
          continue;
        }
        benchmark::DoNotOptimize(s->seq);
        ++got;
        ring.pop();
      }
      benchmark::DoNotOptimize(got);
    });
    for (uint64_t i = 0; i < kBatch; ++i) {
      ring.beginWrite().seq = i;
      ring.commit();
    }
    done.store(true, std::memory_order_release);
    consumer.join();
    total += kBatch;
    drops += ring.drops();
  }
  state.SetItemsProcessed(static_cast<int64_t>(total));
  state.counters["dropped_fraction"] = total ? static_cast<double>(drops) / static_cast<double>(total) : 0.0;
}

// 640x480x3 frames: the producer fills its slot (memset, as a conversion would
// write every byte), the consumer reads every byte (checksum).
template <RingPolicy kPolicy>
void BM_RingFrames(benchmark::State& state) {
  constexpr uint64_t kBatch = 2000;
  uint64_t total = 0, drops = 0;
  for (auto _ : state) {
    SpscRing<Frame> ring(2, kPolicy, [](Frame& f) { f.image.create(480, 640, CV_8UC3); });
    std::atomic<bool> done{false};
    std::thread consumer([&] {
      for (;;) {
        Frame* f = ring.waitFront(std::chrono::milliseconds(50));
        if (!f) {
          if (done.load(std::memory_order_acquire) && !ring.front()) break;
          continue;
        }
        uint64_t sum = 0;
        const uint64_t* p = reinterpret_cast<const uint64_t*>(f->image.data);
        for (size_t i = 0; i < f->image.total() * 3 / 8; i += 8) sum += p[i];
        benchmark::DoNotOptimize(sum);
        ring.pop();
      }
    });
    for (uint64_t i = 0; i < kBatch; ++i) {
      Frame& f = ring.beginWrite();
      std::memset(f.image.data, static_cast<int>(i & 0xff), f.image.total() * 3);
      f.index = static_cast<int64_t>(i);
      ring.commit();
    }
    done.store(true, std::memory_order_release);
    consumer.join();
    total += kBatch;
    drops += ring.drops();
  }
  state.SetItemsProcessed(static_cast<int64_t>(total));
  state.counters["dropped_fraction"] = total ? static_cast<double>(drops) / static_cast<double>(total) : 0.0;
}

BENCHMARK(BM_RingSmall<RingPolicy::kBlocking>)->Arg(1)->Arg(4)->Arg(64)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RingSmall<RingPolicy::kLatestWins>)->Arg(2)->Arg(64)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RingFrames<RingPolicy::kBlocking>)->UseRealTime()->Unit(benchmark::kMillisecond);
BENCHMARK(BM_RingFrames<RingPolicy::kLatestWins>)->UseRealTime()->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace digiteyes

BENCHMARK_MAIN();
