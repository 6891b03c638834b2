// The lock-free single-producer single-consumer ring that joins the capture
// thread (producer) to the tracker thread (consumer). Threads: exactly one
// producer thread calls beginWrite/commit/tryPush/push; exactly one consumer
// thread calls front/waitFront/pop; cancel/drops/size/policy are thread-safe.
//
// Slots are preallocated once (capacity + 2 of them) and recycled: a slot is
// never constructed or destroyed in steady state, only overwritten, so a Frame's
// cv::Mat buffer is reused when the size matches. The producer fills its slot in
// place (beginWrite) and publishes it (commit); the consumer reads the oldest
// published slot in place (front) and hands it back (pop).
//
// Policy (one flag, same code):
// - kBlocking (files): commit waits while `capacity` frames are waiting, so
//   every frame is processed (back-pressure).
// - kLatestWins (live): commit never waits; when `capacity` frames are waiting
//   the oldest waiting one is dropped (counted in drops()) and the new one is
//   published, so the consumer always finds the newest frames.
//
// Why dropping the oldest does not race with the consumer (the design):
// published slots travel as slot ids through `cells_`, indexed by the 64-bit
// counters write_ (producer only) and read_. read_ is the one index both sides
// move, and both move it only with a compare-and-swap from r to r+1: whoever
// wins that CAS owns slot id cells_[r % capacity] exclusively. The consumer
// claims a slot (front) by winning the CAS before it looks at the slot's
// contents; the producer drops the oldest by winning the same CAS. If the
// producer won, the consumer's CAS fails and it retries at r+1; if the consumer
// won, the producer sees the ring is no longer full and just publishes. A
// claimed slot is outside [read_, write_) and so out of the producer's reach
// until the consumer returns it through the free list (a plain SPSC ring from
// consumer back to producer). Counters never wrap (64 bits), so there is no ABA.
// Counting shows the producer always finds a free slot without waiting: with
// capacity + 2 slots, at most `capacity` are published, at most one is held by
// the consumer, so at least one is free or in the producer's hand.
//
// Memory order: slot contents are written before the release store of write_
// (or of the free list's tail) and read after the matching acquire; cells_ are
// atomics because a losing CAS may read a cell the producer is rewriting. The
// sleeping side uses an event count (a waiter counter) so the fast path takes
// no lock and no system call.
//
// Layout follows rigtorp/SPSCQueue: each side's index and its cached copy of the
// other side's index sit on their own cache line.
#pragma once

#include <atomic>
#include <cassert>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <vector>

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace digiteyes {

enum class RingPolicy { kBlocking, kLatestWins };

inline const char* ringPolicyName(RingPolicy p) {
  return p == RingPolicy::kBlocking ? "blocking" : "latest-wins";
}

namespace detail {

// Fixed, not std::hardware_destructive_interference_size: GCC warns that the
// latter is not ABI-stable, and 64 bytes is right for every x86-64 and most ARM.
inline constexpr std::size_t kCacheLine = 64;

inline void cpuRelax() {
#if defined(__x86_64__) || defined(__i386__)
  _mm_pause();
#endif
}

// Lets one side sleep until the other side changes something. notify() costs
// one uncontended read-modify-write when nobody sleeps. Correctness: the waiter
// increments waiters_ (RMW) before re-checking its predicate; the notifier
// publishes its change and then does an RMW on waiters_. RMWs on one atomic are
// totally ordered: if the notifier's comes first, the waiter's RMW reads from it
// (acq_rel), so the waiter's check sees the change; if the waiter's comes first,
// the notifier reads a non-zero count and takes the mutex, which the waiter holds
// from its check until it sleeps, so the wake-up cannot be lost. (RMWs rather
// than fences: the thread sanitizer understands them.)
class EventCount {
 public:
  template <class Pred>
  bool waitUntil(Pred ready, std::chrono::steady_clock::time_point deadline) {
    // Spin briefly, then yield (the other side may share our core), then sleep.
    for (int i = 0; i < 64; ++i) {
      if (ready()) return true;
      cpuRelax();
    }
    for (int i = 0; i < 32; ++i) {
      if (ready()) return true;
      std::this_thread::yield();
    }
    std::unique_lock<std::mutex> lock(mutex_);
    waiters_.fetch_add(1, std::memory_order_acq_rel);
    bool ok = cv_.wait_until(lock, deadline, ready);
    waiters_.fetch_sub(1, std::memory_order_relaxed);
    return ok;
  }
  void notify() {
    if (waiters_.fetch_add(0, std::memory_order_acq_rel) == 0) return;
    { std::lock_guard<std::mutex> lock(mutex_); }
    cv_.notify_all();
  }

 private:
  std::mutex mutex_;
  std::condition_variable cv_;
  std::atomic<int> waiters_{0};
};

inline std::chrono::steady_clock::time_point deadlineAfter(std::chrono::nanoseconds timeout) {
  auto now = std::chrono::steady_clock::now();
  if (timeout >= std::chrono::hours(24 * 365)) return std::chrono::steady_clock::time_point::max();
  return now + timeout;
}

}  // namespace detail

template <class T>
class SpscRing {
 public:
  static constexpr uint32_t kNoSlot = std::numeric_limits<uint32_t>::max();

  // capacity: how many published frames may wait for the consumer (>= 1).
  // Every slot is default-constructed, then passed to `init` (e.g. to allocate
  // image buffers up front).
  template <class Init>
  SpscRing(std::size_t capacity, RingPolicy policy, Init&& init)
      : capacity_(capacity),
        slot_count_(capacity + 2),
        policy_(policy),
        slots_(slot_count_),
        cells_(capacity),
        free_cells_(slot_count_) {
    if (capacity < 1 || capacity > (1u << 20)) throw std::invalid_argument("SpscRing: capacity must be 1..2^20");
    for (auto& s : slots_) init(s.value);
    for (auto& c : cells_) c.store(kNoSlot, std::memory_order_relaxed);
    // All slots start in the free list.
    for (uint32_t i = 0; i < slot_count_; ++i) free_cells_[i] = i;
    free_tail_.store(slot_count_, std::memory_order_relaxed);
    consumer_.free_tail = slot_count_;
  }
  SpscRing(std::size_t capacity, RingPolicy policy) : SpscRing(capacity, policy, [](T&) {}) {}
  SpscRing(const SpscRing&) = delete;
  SpscRing& operator=(const SpscRing&) = delete;

  // ---- producer thread ----

  // The producer's slot, to be filled in place. Never waits. It holds whatever
  // it held last (buffers to reuse); calling it again before commit returns the
  // same slot.
  T& beginWrite() {
    if (producer_.hand == kNoSlot) {
      uint64_t h = producer_.free_head;
      if (h == producer_.cached_free_tail) {
        // Counting (see the file comment) guarantees a free slot; the loop only
        // waits for the consumer's release store to become visible.
        do {
          producer_.cached_free_tail = free_tail_.load(std::memory_order_acquire);
        } while (h == producer_.cached_free_tail);
      }
      producer_.hand = free_cells_[h % slot_count_];
      free_head_.store(h + 1, std::memory_order_release);
      producer_.free_head = h + 1;
    }
    return slots_[producer_.hand].value;
  }

  // Publishes the slot from beginWrite (call beginWrite first). kLatestWins:
  // never waits, always true (may drop the oldest waiting frame). kBlocking:
  // waits while the ring is full, up to `timeout`; false on timeout or cancel,
  // and the slot stays with the producer (beginWrite returns it again).
  bool commit(std::chrono::nanoseconds timeout = std::chrono::nanoseconds::max()) {
    assert(producer_.hand != kNoSlot && "commit without beginWrite");
    const uint64_t w = producer_.write;
    if (w - producer_.cached_read >= capacity_) {
      producer_.cached_read = read_.load(std::memory_order_acquire);
      if (w - producer_.cached_read >= capacity_) {
        if (policy_ == RingPolicy::kLatestWins) {
          if (!dropOldest(w)) {
            // The consumer claimed the oldest meanwhile: there is room now.
          }
        } else if (!waitForRoom(w, timeout)) {
          return false;
        }
      }
    }
    publish(w);
    return true;
  }

  // rigtorp-style convenience: kBlocking returns false without calling `fill`
  // when the ring is full; kLatestWins always fills and publishes.
  template <class Fill>
  bool tryPush(Fill&& fill) {
    if (policy_ == RingPolicy::kBlocking && full()) return false;
    fill(beginWrite());
    return commit(std::chrono::nanoseconds(0));
  }
  // Like tryPush but waits up to `timeout` for room (kBlocking).
  template <class Fill>
  bool push(Fill&& fill, std::chrono::nanoseconds timeout = std::chrono::nanoseconds::max()) {
    fill(beginWrite());
    return commit(timeout);
  }

  // ---- consumer thread ----

  // The oldest published slot, or nullptr when none waits. The slot is the
  // consumer's until pop(); calling front() again returns the same slot.
  T* front() {
    if (consumer_.held != kNoSlot) return &slots_[consumer_.held].value;
    uint64_t r = read_.load(std::memory_order_acquire);
    for (;;) {
      if (r >= consumer_.cached_write) {
        consumer_.cached_write = write_.load(std::memory_order_acquire);
        if (r >= consumer_.cached_write) return nullptr;
      }
      uint32_t id = cells_[r % capacity_].load(std::memory_order_acquire);
      // Winning this CAS makes `id` ours; losing means the producer dropped
      // slot r (or, never, another consumer): r now holds the new read index.
      if (read_.compare_exchange_weak(r, r + 1, std::memory_order_acq_rel, std::memory_order_acquire)) {
        consumer_.held = id;
        if (policy_ == RingPolicy::kBlocking) producer_event_.notify();
        return &slots_[id].value;
      }
    }
  }

  // front(), waiting up to `timeout` for a frame; nullptr on timeout or when
  // cancelled with nothing waiting.
  T* waitFront(std::chrono::nanoseconds timeout) {
    if (T* f = front()) return f;
    T* got = nullptr;
    consumer_event_.waitUntil(
        [&] {
          got = front();
          return got != nullptr || cancelled_.load(std::memory_order_acquire);
        },
        detail::deadlineAfter(timeout));
    return got;
  }

  // A published slot `ahead` places after the one front() holds (0 = the
  // next), read in place, or nullptr when it is not published yet, when no
  // slot is held, or under kLatestWins (whose producer may drop published
  // slots at any time). Under kBlocking the producer never touches a
  // published slot, so it stays valid and unchanged until the consumer
  // claims it: the pointer is good until the held slot is popped.
  const T* peek(std::size_t ahead) {
    if (policy_ != RingPolicy::kBlocking || consumer_.held == kNoSlot) return nullptr;
    const uint64_t r = read_.load(std::memory_order_acquire) + ahead;
    if (r >= consumer_.cached_write) {
      consumer_.cached_write = write_.load(std::memory_order_acquire);
      if (r >= consumer_.cached_write) return nullptr;
    }
    return &slots_[cells_[r % capacity_].load(std::memory_order_acquire)].value;
  }

  // Hands the slot from front() back to the producer.
  void pop() {
    assert(consumer_.held != kNoSlot && "pop without front");
    const uint64_t t = consumer_.free_tail;
    // The free list can hold every slot, so it is never really full; this loop
    // only waits for the producer's read of cell t - slot_count_ to be visible.
    while (t - consumer_.cached_free_head >= slot_count_)
      consumer_.cached_free_head = free_head_.load(std::memory_order_acquire);
    free_cells_[t % slot_count_] = consumer_.held;
    free_tail_.store(t + 1, std::memory_order_release);
    consumer_.free_tail = t + 1;
    consumer_.held = kNoSlot;
  }

  // ---- any thread ----

  // Makes waiting commits and waitFront return at once (shutdown when the other
  // side is gone). Not undone.
  void cancel() {
    cancelled_.store(true, std::memory_order_release);
    producer_event_.notify();
    consumer_event_.notify();
  }
  bool cancelled() const { return cancelled_.load(std::memory_order_acquire); }
  // Frames dropped by kLatestWins so far.
  uint64_t drops() const { return drops_.load(std::memory_order_relaxed); }
  // Published frames not yet claimed by the consumer (a snapshot).
  std::size_t sizeApprox() const {
    uint64_t r = read_.load(std::memory_order_acquire);
    uint64_t w = write_.load(std::memory_order_acquire);
    return w > r ? static_cast<std::size_t>(w - r) : 0;
  }
  bool full() const { return sizeApprox() >= capacity_; }
  std::size_t capacity() const { return capacity_; }
  std::size_t slotCount() const { return slot_count_; }
  RingPolicy policy() const { return policy_; }

 private:
  struct alignas(detail::kCacheLine) Slot {
    T value{};
  };

  void publish(uint64_t w) {
    cells_[w % capacity_].store(producer_.hand, std::memory_order_release);
    write_.store(w + 1, std::memory_order_release);
    producer_.write = w + 1;
    producer_.hand = producer_.spare;
    producer_.spare = kNoSlot;
    consumer_event_.notify();
  }

  // kLatestWins with the ring full: take the oldest published slot as the next
  // spare. Returns false when the consumer claimed it first.
  bool dropOldest(uint64_t w) {
    uint64_t r = producer_.cached_read;
    while (w - r >= capacity_) {
      uint32_t id = cells_[r % capacity_].load(std::memory_order_relaxed);  // written by us
      if (read_.compare_exchange_weak(r, r + 1, std::memory_order_acq_rel, std::memory_order_acquire)) {
        producer_.cached_read = r + 1;
        producer_.spare = id;  // becomes the hand after publish
        drops_.fetch_add(1, std::memory_order_relaxed);
        return true;
      }
    }
    producer_.cached_read = r;
    return false;
  }

  bool waitForRoom(uint64_t w, std::chrono::nanoseconds timeout) {
    if (timeout <= std::chrono::nanoseconds(0)) return false;
    bool ok = producer_event_.waitUntil(
        [&] {
          producer_.cached_read = read_.load(std::memory_order_acquire);
          return w - producer_.cached_read < capacity_ || cancelled_.load(std::memory_order_acquire);
        },
        detail::deadlineAfter(timeout));
    return ok && w - producer_.cached_read < capacity_;
  }

  const std::size_t capacity_;
  const uint32_t slot_count_;
  const RingPolicy policy_;
  std::vector<Slot> slots_;
  std::vector<std::atomic<uint32_t>> cells_;  // published slot ids, by read_/write_
  std::vector<uint32_t> free_cells_;          // free slot ids, consumer -> producer

  alignas(detail::kCacheLine) std::atomic<uint64_t> write_{0};
  alignas(detail::kCacheLine) std::atomic<uint64_t> read_{0};
  alignas(detail::kCacheLine) std::atomic<uint64_t> free_head_{0};
  alignas(detail::kCacheLine) std::atomic<uint64_t> free_tail_{0};

  struct alignas(detail::kCacheLine) ProducerState {
    uint64_t write = 0;        // == write_, owned here
    uint64_t cached_read = 0;  // last seen read_
    uint64_t free_head = 0;    // == free_head_, owned here
    uint64_t cached_free_tail = 0;
    uint32_t hand = kNoSlot;   // slot being filled
    uint32_t spare = kNoSlot;  // slot taken by dropOldest, next hand
  } producer_;
  struct alignas(detail::kCacheLine) ConsumerState {
    uint64_t cached_write = 0;
    uint64_t free_tail = 0;  // == free_tail_, owned here
    uint64_t cached_free_head = 0;
    uint32_t held = kNoSlot;  // slot claimed by front()
  } consumer_;

  alignas(detail::kCacheLine) std::atomic<uint64_t> drops_{0};
  std::atomic<bool> cancelled_{false};
  detail::EventCount producer_event_;  // producer waits for room
  detail::EventCount consumer_event_;  // consumer waits for frames
};

}  // namespace digiteyes
