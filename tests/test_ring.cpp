// The SPSC frame ring: single-thread semantics of both policies, and two-thread
// stresses of 10^6 elements with a lifetime-tracking element type (no loss or
// reorder when blocking; exact drop accounting and newest-wins when latest-wins).
// Run under the tsan preset too (build-tsan, target test_ring).
#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <set>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "capture/ring.hpp"
#include "core/frame.hpp"

namespace digiteyes {
namespace {

// Counts constructions and destructions and marks destroyed objects, so a use
// after destruction (or of never-constructed memory) is caught on access. The
// payload is a sequence number plus words derived from it: a torn or stale read
// (the producer writing a slot the consumer holds) breaks the relation.
struct Tracked {
  static constexpr uint64_t kAlive = 0xA11CE5EEDULL;
  static constexpr uint64_t kDead = 0xDEADDEADULL;
  static std::atomic<int64_t> constructed;
  static std::atomic<int64_t> destroyed;

  uint64_t magic = kAlive;
  uint64_t seq = 0;
  uint64_t words[6] = {};

  Tracked() { constructed.fetch_add(1, std::memory_order_relaxed); }
  Tracked(const Tracked& o) : seq(o.seq) {
    o.check();
    std::copy(std::begin(o.words), std::end(o.words), words);
    constructed.fetch_add(1, std::memory_order_relaxed);
  }
  Tracked& operator=(const Tracked&) = delete;
  ~Tracked() {
    check();
    magic = kDead;
    destroyed.fetch_add(1, std::memory_order_relaxed);
  }
  void check() const {
    if (magic != kAlive) {
      ADD_FAILURE() << "use of a destroyed or unconstructed element (magic " << std::hex << magic << ")";
      std::abort();
    }
  }
  void set(uint64_t s) {
    check();
    seq = s;
    for (int i = 0; i < 6; ++i) words[i] = s * 0x9E3779B97F4A7C15ULL + static_cast<uint64_t>(i);
  }
  bool consistent() const {
    check();
    for (int i = 0; i < 6; ++i)
      if (words[i] != seq * 0x9E3779B97F4A7C15ULL + static_cast<uint64_t>(i)) return false;
    return true;
  }
};
std::atomic<int64_t> Tracked::constructed{0};
std::atomic<int64_t> Tracked::destroyed{0};

// Plenty of iterations, fewer under the thread sanitizer (10x slower) but still 10^6.
constexpr uint64_t kStressCount = 1000000;

class RingTest : public ::testing::Test {
 protected:
  void SetUp() override {
    Tracked::constructed = 0;
    Tracked::destroyed = 0;
  }
  void TearDown() override { EXPECT_EQ(Tracked::constructed.load(), Tracked::destroyed.load()); }
};

TEST_F(RingTest, BlockingSingleThreadFifoAndFull) {
  SpscRing<Tracked> ring(3, RingPolicy::kBlocking);
  EXPECT_EQ(ring.slotCount(), 5u);
  EXPECT_EQ(Tracked::constructed.load(), 5);
  EXPECT_EQ(ring.front(), nullptr);
  for (uint64_t i = 0; i < 3; ++i) EXPECT_TRUE(ring.tryPush([&](Tracked& t) { t.set(i); }));
  EXPECT_TRUE(ring.full());
  bool called = false;
  EXPECT_FALSE(ring.tryPush([&](Tracked&) { called = true; }));
  EXPECT_FALSE(called) << "a full blocking ring must not hand out the producer slot";
  auto t0 = std::chrono::steady_clock::now();
  ring.beginWrite().set(99);
  EXPECT_FALSE(ring.commit(std::chrono::milliseconds(30)));
  EXPECT_GE(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(25));
  for (uint64_t i = 0; i < 3; ++i) {
    Tracked* f = ring.front();
    ASSERT_NE(f, nullptr);
    EXPECT_EQ(f->seq, i);
    EXPECT_EQ(ring.front(), f) << "front() again returns the same held slot";
    ring.pop();
  }
  EXPECT_EQ(ring.front(), nullptr);
  // The slot that failed to commit is still the producer's, contents intact.
  EXPECT_EQ(ring.beginWrite().seq, 99u);
  EXPECT_TRUE(ring.commit(std::chrono::nanoseconds(0)));
  ASSERT_NE(ring.front(), nullptr);
  EXPECT_EQ(ring.front()->seq, 99u);
  ring.pop();
  EXPECT_EQ(ring.drops(), 0u);
  EXPECT_EQ(Tracked::constructed.load(), 5) << "no construction in steady state";
}

// peek(k): the published slots after the held one, in order, read in place;
// nothing without a held slot, past the published ones, or when latest wins.
TEST_F(RingTest, BlockingPeekSeesTheComingSlotsInOrder) {
  SpscRing<Tracked> ring(3, RingPolicy::kBlocking);
  for (uint64_t i = 0; i < 3; ++i) EXPECT_TRUE(ring.tryPush([&](Tracked& t) { t.set(i); }));
  EXPECT_EQ(ring.peek(0), nullptr) << "no slot held yet";
  Tracked* f = ring.front();
  ASSERT_NE(f, nullptr);
  ASSERT_NE(ring.peek(0), nullptr);
  ASSERT_NE(ring.peek(1), nullptr);
  EXPECT_EQ(ring.peek(0)->seq, 1u);
  EXPECT_EQ(ring.peek(1)->seq, 2u);
  EXPECT_EQ(ring.peek(2), nullptr) << "only two published after the held one";
  const Tracked* next = ring.peek(0);
  EXPECT_TRUE(ring.tryPush([&](Tracked& t) { t.set(3); })) << "room for one more while one is held";
  ASSERT_NE(ring.peek(2), nullptr);
  EXPECT_EQ(ring.peek(2)->seq, 3u);
  ring.pop();
  EXPECT_EQ(ring.front(), next) << "the peeked slot is the one front() claims next, in place";
  EXPECT_EQ(ring.front()->seq, 1u);
  ring.pop();

  SpscRing<Tracked> live(3, RingPolicy::kLatestWins);
  for (uint64_t i = 0; i < 3; ++i) EXPECT_TRUE(live.tryPush([&](Tracked& t) { t.set(i); }));
  ASSERT_NE(live.front(), nullptr);
  EXPECT_EQ(live.peek(0), nullptr) << "latest wins: a published slot may be dropped at any time";
  live.pop();
}

TEST_F(RingTest, LatestWinsDropsOldestAndCounts) {
  SpscRing<Tracked> ring(3, RingPolicy::kLatestWins);
  for (uint64_t i = 0; i < 10; ++i) EXPECT_TRUE(ring.tryPush([&](Tracked& t) { t.set(i); }));
  EXPECT_EQ(ring.drops(), 7u);
  for (uint64_t want : {7u, 8u, 9u}) {
    Tracked* f = ring.front();
    ASSERT_NE(f, nullptr);
    EXPECT_EQ(f->seq, want);
    ring.pop();
  }
  EXPECT_EQ(ring.front(), nullptr);
  EXPECT_EQ(Tracked::constructed.load(), 5);
}

TEST_F(RingTest, CapacityOneLatestWinsKeepsNewest) {
  SpscRing<Tracked> ring(1, RingPolicy::kLatestWins);
  for (uint64_t i = 0; i < 5; ++i) ring.tryPush([&](Tracked& t) { t.set(i); });
  EXPECT_EQ(ring.drops(), 4u);
  ASSERT_NE(ring.front(), nullptr);
  EXPECT_EQ(ring.front()->seq, 4u);
  ring.pop();
}

// The race the design is about: the consumer holds the oldest slot while the
// producer laps the ring many times; the held slot must never be written.
TEST_F(RingTest, LatestWinsNeverTouchesTheHeldSlot) {
  SpscRing<Tracked> ring(2, RingPolicy::kLatestWins);
  ring.tryPush([](Tracked& t) { t.set(1000); });
  Tracked* held = ring.front();
  ASSERT_NE(held, nullptr);
  for (uint64_t i = 0; i < 100; ++i) ring.tryPush([&](Tracked& t) { t.set(i); });
  EXPECT_EQ(held->seq, 1000u);
  EXPECT_TRUE(held->consistent());
  EXPECT_EQ(ring.drops(), 98u);
  ring.pop();
  std::vector<uint64_t> got;
  while (Tracked* f = ring.front()) {
    got.push_back(f->seq);
    ring.pop();
  }
  EXPECT_EQ(got, (std::vector<uint64_t>{98, 99}));
}

TEST_F(RingTest, WaitFrontTimesOutAndCancelWakes) {
  SpscRing<Tracked> ring(2, RingPolicy::kBlocking);
  auto t0 = std::chrono::steady_clock::now();
  EXPECT_EQ(ring.waitFront(std::chrono::milliseconds(20)), nullptr);
  EXPECT_GE(std::chrono::steady_clock::now() - t0, std::chrono::milliseconds(15));
  // A producer stuck on a full blocking ring is released by cancel().
  ring.tryPush([](Tracked& t) { t.set(0); });
  ring.tryPush([](Tracked& t) { t.set(1); });
  std::atomic<bool> returned{false};
  bool result = true;
  std::thread producer([&] {
    ring.beginWrite().set(2);
    result = ring.commit();  // no timeout: only cancel can end it
    returned = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(30));
  EXPECT_FALSE(returned.load());
  ring.cancel();
  producer.join();
  EXPECT_FALSE(result);
}

TEST_F(RingTest, BlockingWakesWaitingConsumer) {
  SpscRing<Tracked> ring(2, RingPolicy::kBlocking);
  std::thread producer([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    ring.push([](Tracked& t) { t.set(7); });
  });
  Tracked* f = ring.waitFront(std::chrono::seconds(5));
  ASSERT_NE(f, nullptr);
  EXPECT_EQ(f->seq, 7u);
  ring.pop();
  producer.join();
}

TEST_F(RingTest, BlockingStressNoLossNoReorder) {
  // Capacity 1 is a pure ping-pong (every element a hand-off through the event
  // count), slow on a loaded 2-core machine, so it gets fewer elements.
  for (auto [capacity, count] : {std::pair<size_t, uint64_t>{1, kStressCount / 5}, {4, kStressCount}}) {
    SpscRing<Tracked> ring(capacity, RingPolicy::kBlocking);
    const int64_t slots = static_cast<int64_t>(ring.slotCount());
    const auto t0 = std::chrono::steady_clock::now();
    std::thread producer([&] {
      for (uint64_t i = 0; i < count; ++i) {
        Tracked& t = ring.beginWrite();
        t.set(i);
        while (!ring.commit(std::chrono::milliseconds(100))) {
        }
      }
    });
    uint64_t expected = 0;
    uint64_t bad = 0, peeked = 0;
    while (expected < count) {
      Tracked* f = ring.waitFront(std::chrono::seconds(10));
      ASSERT_NE(f, nullptr) << "consumer starved at " << expected;
      if (f->seq != expected || !f->consistent()) ++bad;
      expected = f->seq + 1;
      // What comes next, while the producer writes: published, in order, whole.
      for (size_t k = 0; k < capacity; ++k) {
        const Tracked* n = ring.peek(k);
        if (!n) break;
        ++peeked;
        if (n->seq != expected + k || !n->consistent()) ++bad;
      }
      ring.pop();
    }
    producer.join();
    // (How many were peeked depends on the scheduling: reported, not asserted;
    // BlockingPeekSeesTheComingSlotsInOrder holds the semantics.)
    std::printf("blocking, capacity %zu: %llu elements in %.0f ms, %llu peeked ahead\n", capacity,
                static_cast<unsigned long long>(count),
                std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count(),
                static_cast<unsigned long long>(peeked));
    EXPECT_EQ(bad, 0u) << "lost, reordered, torn or wrongly peeked elements, capacity " << capacity;
    EXPECT_EQ(ring.front(), nullptr);
    EXPECT_EQ(ring.drops(), 0u);
    EXPECT_EQ(Tracked::constructed.load(), slots) << "constructions happen only when the ring is built";
    EXPECT_EQ(Tracked::destroyed.load(), 0);
    Tracked::constructed = 0;  // the ring is destroyed at the end of this scope
    Tracked::destroyed = -slots;
  }
}

TEST_F(RingTest, LatestWinsStressExactDropsNewestWins) {
  for (size_t capacity : {1u, 3u}) {
    SpscRing<Tracked> ring(capacity, RingPolicy::kLatestWins);
    const int64_t slots = static_cast<int64_t>(ring.slotCount());
    std::atomic<uint64_t> published{0};
    std::atomic<bool> done{false};
    std::thread producer([&] {
      for (uint64_t i = 0; i < kStressCount; ++i) {
        ring.beginWrite().set(i);
        EXPECT_TRUE(ring.commit());
        published.store(i + 1, std::memory_order_release);
      }
      done = true;
    });
    uint64_t received = 0, last = 0, bad_order = 0, torn = 0, stale = 0;
    bool first = true;
    uint64_t spin = 0;
    for (;;) {
      const uint64_t p0 = published.load(std::memory_order_acquire);
      const bool finished = done.load();
      Tracked* f = ring.front();
      if (!f) {
        if (finished) break;
        continue;
      }
      if (!f->consistent()) ++torn;
      if (!first && f->seq <= last) ++bad_order;
      // The ring holds only the newest `capacity` published frames (plus the
      // one being published), so anything older than that was not dropped as it should have been.
      if (p0 > capacity + 1 && f->seq + capacity + 1 < p0) ++stale;
      last = f->seq;
      first = false;
      ++received;
      // A consumer that is sometimes slow, so that drops happen.
      if (++spin % 64 == 0) std::this_thread::sleep_for(std::chrono::microseconds(20));
      ring.pop();
    }
    producer.join();
    while (Tracked* f = ring.front()) {  // what arrived after `done` was read
      if (f->seq <= last) ++bad_order;
      last = f->seq;
      ++received;
      ring.pop();
    }
    EXPECT_EQ(torn, 0u);
    EXPECT_EQ(bad_order, 0u);
    EXPECT_EQ(stale, 0u) << "the consumer got a frame older than the newest " << capacity;
    EXPECT_EQ(received + ring.drops(), kStressCount) << "every frame is either received or counted as dropped";
    EXPECT_GT(ring.drops(), 0u) << "a slow consumer must cause drops";
    EXPECT_GT(received, 0u);
    EXPECT_EQ(last, kStressCount - 1) << "the newest frame always wins";
    EXPECT_EQ(Tracked::constructed.load(), slots);
    EXPECT_EQ(Tracked::destroyed.load(), 0);
    Tracked::constructed = 0;
    Tracked::destroyed = -slots;
  }
}

// Frames in slots keep their pixel buffers: filling with create() of the same
// size never allocates, so the set of data pointers stays the initial one.
TEST_F(RingTest, FrameSlotsReuseBuffers) {
  SpscRing<Frame> ring(2, RingPolicy::kLatestWins,
                       [](Frame& f) { f.image.create(48, 64, CV_8UC3); });
  // Cycle once through every slot (the free list is FIFO) to learn the buffers.
  std::set<const uchar*> buffers;
  for (size_t i = 0; i < ring.slotCount(); ++i) {
    buffers.insert(ring.beginWrite().image.data);
    ring.commit();
    ASSERT_NE(ring.front(), nullptr);
    ring.pop();
  }
  EXPECT_EQ(buffers.size(), ring.slotCount());
  for (int i = 0; i < 1000; ++i) {
    Frame& f = ring.beginWrite();
    f.image.create(48, 64, CV_8UC3);
    f.image.setTo(cv::Scalar::all(i % 256));
    f.index = i;
    EXPECT_TRUE(buffers.count(f.image.data)) << "a slot reallocated its image";
    ring.commit();
    if (i % 3 == 0) {
      Frame* g = ring.front();
      ASSERT_NE(g, nullptr);
      EXPECT_TRUE(buffers.count(g->image.data));
      ring.pop();
    }
  }
}

}  // namespace
}  // namespace digiteyes
