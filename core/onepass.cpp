#include "core/onepass.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstring>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>

namespace digiteyes {

namespace {

constexpr int kBandRows = 16;
// Pixels per float block of a link's moment sums: the float error of a block
// sum stays at ~kBlock ulps before it is added to the double moments.
constexpr int kBlock = 64;

// What a pass computes. Jacobian: E, segmentation, H and b; Energy: E and the
// segmentation (run() without the Jacobian); Residual: E alone.
enum class Mode { Jacobian, Energy, Residual };

// 4 floats in one SSE register (GCC/clang vector extension; baseline x86-64
// and other targets alike), loaded and stored with memcpy (no aliasing).
typedef float v4f __attribute__((vector_size(16)));
inline v4f load4(const float* p) {
  v4f v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
inline void store4(float* p, v4f v) { std::memcpy(p, &v, sizeof v); }
typedef double v2d __attribute__((vector_size(16)));
// The 4 lanes in double: (v0 + v2) + (v1 + v3).
inline double hsum(v4f v) {
  const v2d lo = __builtin_convertvector(__builtin_shufflevector(v, v, 0, 1), v2d);
  const v2d hi = __builtin_convertvector(__builtin_shufflevector(v, v, 2, 3), v2d);
  const v2d s = lo + hi;
  return s[0] + s[1];
}

struct LinkSetup {
  bool usable = false;
  int rank = 0;
  const LinkWarp* W = nullptr;
  const LinkTemplate* T = nullptr;
  std::vector<Eigen::Vector2d> hn;  // half-planes n.x <= c, n outward, unit
  std::vector<double> hc;
  std::vector<int> hedge;           // polygon edge of each half-plane
  // The half-planes as bounds on x along a row y (rowSpans), per pass (its
  // ramp): right bounds x <= c + k y, left bounds x >= c + k y, outer (window
  // > 0) and inner (window = 1) offsets; rows (nearly) parallel to an edge: 
  // the row is out when c + k y < 0.
  struct RowBounds {
    std::vector<double> k, co, ci;
    void clear() { k.clear(), co.clear(), ci.clear(); }
  } right, left, flat;
  std::vector<int> dofs;            // columns of the link's chain
  Eigen::MatrixXd Phi;              // P x dofs.size()
  std::vector<Eigen::Matrix<double, 2, 3>> vert_jpi;  // perspective: Jpi at vertices
  // Back to a fresh setup, keeping the vectors' storage (no allocation per pass).
  void reset() {
    LinkSetup fresh;
    fresh.hn.swap(hn), fresh.hc.swap(hc), fresh.hedge.swap(hedge), fresh.dofs.swap(dofs), fresh.vert_jpi.swap(vert_jpi);
    fresh.hn.clear(), fresh.hc.clear(), fresh.hedge.clear(), fresh.dofs.clear(), fresh.vert_jpi.clear();
    std::swap(fresh.right, right), std::swap(fresh.left, left), std::swap(fresh.flat, flat);
    fresh.right.clear(), fresh.left.clear(), fresh.flat.clear();
    fresh.Phi.swap(Phi);
    *this = std::move(fresh);
  }
  cv::Rect box;                     // bbox & roi
  double orientation = 1;           // sign of the polygon's area
  // Template sampling.
  const float* val = nullptr;
  size_t stride = 0;
  double ox = 0, oy = 0, inv_texel = 1;
  int tcols = 0, trows = 0;
  // Warp, flattened: Hinv (row-major), A_inv, A's translation.
  double hi[9] = {};
  double ai[4] = {}, at[2] = {};
  double fx = 0, fy = 0, cx = 0, cy = 0;
};

struct Span {
  int link;
  int o0, o1;  // outer: M may be > 0 (inclusive)
  int i0, i1;  // inner: M == 1 (inclusive; empty if i0 > i1)
};

// A covering window at one pixel: its link, M, and where its edge is.
struct Lay {
  int link;
  double M;
  bool edge;
  BoundaryDistance bd;
};

// A link's pending per-pixel terms (structure of arrays), summed block-wise
// into its double moments. General path: psi with the weights w and w r.
// Fast path (M = 1, one link): what psi is made of, so that psi is formed
// 4 pixels at a time at the flush: template coordinates (su, sv), the
// gradient terms g (perspective: m = (ds/dw / z)^T grad T; affine: the image
// gradient) and the pixel relative to the principal point.
template <int P>
struct Block {
  alignas(16) float psi[P][kBlock];
  alignas(16) float w[kBlock];
  alignas(16) float wr[kBlock];
  int n = 0;
  alignas(16) float su[kBlock], sv[kBlock], g0[kBlock], g1[kBlock], xc[kBlock], yc[kBlock];
  alignas(16) float rw[kBlock], rwr[kBlock];
  int nr = 0;
};

// Row A of the upper triangle: C(A, b) += sum_k w_k psi_A,k psi_b,k for
// b >= A and beta(A) += sum_k wr_k psi_A,k, 4 pixels at a time with the row's
// accumulators in registers (constant trip counts, fully unrolled).
template <int P, int A, typename Mat, typename Vec>
inline void accumulateRow(const float (*psi)[kBlock], const float* w, const float* wr, int n4, Mat& C, Vec& beta) {
  constexpr int kN = P - A;
  v4f acc[kN];
  for (int b = 0; b < kN; ++b) acc[b] = v4f{0, 0, 0, 0};
  v4f g = {0, 0, 0, 0};
  for (int k = 0; k < n4; k += 4) {
    const v4f pa = load4(&psi[A][k]);
    const v4f wa = load4(&w[k]) * pa;
    g += load4(&wr[k]) * pa;
    for (int b = 0; b < kN; ++b) acc[b] += wa * load4(&psi[A + b][k]);
  }
  beta[A] += hsum(g);
  for (int b = 0; b < kN; ++b) C(A, A + b) += hsum(acc[b]);
}
template <int P, typename Mat, typename Vec, int... A>
inline void accumulateRows(std::integer_sequence<int, A...>, const float (*psi)[kBlock], const float* w,
                           const float* wr, int n4, Mat& C, Vec& beta) {
  (accumulateRow<P, A>(psi, w, wr, n4, C, beta), ...);
}
// C += sum_k w_k psi_k psi_k^T (upper triangle), beta += sum_k wr_k psi_k
// over n4 (a multiple of 4) pixels in float, each block sum added to the
// double moments.
template <int P, typename Mat, typename Vec>
void accumulateBlock(const float (*psi)[kBlock], const float* w, const float* wr, int n4, Mat& C, Vec& beta) {
  accumulateRows<P>(std::make_integer_sequence<int, P>{}, psi, w, wr, n4, C, beta);
}

template <int P>
struct alignas(64) BandAcc {  // own cache lines: bands on different threads
  using Mat = Eigen::Matrix<double, P, P>;
  using Vec = Eigen::Matrix<double, P, 1>;
  std::vector<Mat> C;  // per link, P x P (upper triangle accumulated)
  std::vector<Vec> beta;
  std::vector<char> used;  // per link: C, beta touched (only those are cleared and merged)
  // Per link: the pending blocks, scratch of the thread running the band
  // (flushed at the band's end), so they stay in that core's cache.
  std::vector<Block<P>>* blocks = nullptr;
  std::vector<int> cross_index;     // L x L (a < b) -> index into cross, -1 none
  std::vector<Mat> cross;
  std::vector<std::pair<int, int>> cross_pairs;
  double E = 0;
  long pixels = 0;
  // Segmentation, dense: occ[hidden * L + occluder].
  std::vector<double> area, visible, occ;
  std::vector<double> lii, ltt, lit;  // per link match sums (Segmentation::link_*)
  double sum_ii = 0, sum_cc = 0, sum_ic = 0;
  long modelled = 0;
  void init(int L, Mode mode) {
    E = 0;
    pixels = 0;
    sum_ii = sum_cc = sum_ic = 0;
    modelled = 0;
    if (mode != Mode::Residual) {
      area.assign(L, 0);
      visible.assign(L, 0);
      lii.assign(L, 0);
      ltt.assign(L, 0);
      lit.assign(L, 0);
      occ.assign(size_t(L) * L, 0);
    }
    if (mode == Mode::Jacobian) {
      if (static_cast<int>(C.size()) != L) {
        C.assign(L, Mat::Zero());
        beta.assign(L, Vec::Zero());
        used.assign(L, 0);
      }
      for (int j = 0; j < L; ++j)
        if (used[j]) C[j].setZero(), beta[j].setZero(), used[j] = 0;
      blocks->resize(L);
      for (auto& b : *blocks) b.n = b.nr = 0;
      cross_index.assign(size_t(L) * L, -1);
      cross.clear();
      cross_pairs.clear();
    }
  }
  Mat& crossBlock(int a, int b, int L) {
    int& idx = cross_index[a * L + b];
    if (idx < 0) {
      idx = static_cast<int>(cross.size());
      cross.push_back(Mat::Zero());
      cross_pairs.emplace_back(a, b);
    }
    return cross[idx];
  }
  std::vector<std::array<float, 2>> focal;  // per link (fx, fy), for the fast-path blocks
  // Sums link j's pending general-path block into its moments.
  void flush(int j) {
    Block<P>& bk = (*blocks)[j];
    const int n = bk.n;
    if (n == 0) return;
    const int n4 = (n + 3) & ~3;
    for (int k = n; k < n4; ++k) {
      bk.w[k] = bk.wr[k] = 0;
      for (int a = 0; a < P; ++a) bk.psi[a][k] = 0;
    }
    accumulateBlock<P>(bk.psi, bk.w, bk.wr, n4, C[j], beta[j]);
    used[j] = 1;
    bk.n = 0;
  }
  template <typename V>
  void push(int j, const V& psi, double w, double wr) {
    Block<P>& bk = (*blocks)[j];
    const int k = bk.n;
    for (int a = 0; a < P; ++a) bk.psi[a][k] = float(psi[a]);
    bk.w[k] = float(w);
    bk.wr[k] = float(wr);
    if (++bk.n == kBlock) flush(j);
  }
  // The fast-path block: psi formed 4 pixels at a time, then summed.
  void flushRaw(int j) {
    Block<P>& bk = (*blocks)[j];
    const int n = bk.nr;
    if (n == 0) return;
    const int n4 = (n + 3) & ~3;
    for (int k = n; k < n4; ++k) bk.su[k] = bk.sv[k] = bk.g0[k] = bk.g1[k] = bk.xc[k] = bk.yc[k] = bk.rw[k] = bk.rwr[k] = 0;
    alignas(16) float psi[P][kBlock];
    const v4f fx = {focal[j][0], focal[j][0], focal[j][0], focal[j][0]};
    const v4f fy = {focal[j][1], focal[j][1], focal[j][1], focal[j][1]};
    for (int k = 0; k < n4; k += 4) {
      const v4f su = load4(&bk.su[k]), sv = load4(&bk.sv[k]), g0 = load4(&bk.g0[k]), g1 = load4(&bk.g1[k]);
      if constexpr (P == 9) {
        const v4f h0 = fx * g0, h1 = fy * g1, h2 = -(load4(&bk.xc[k]) * g0 + load4(&bk.yc[k]) * g1);
        store4(&psi[0][k], h0);
        store4(&psi[1][k], h1);
        store4(&psi[2][k], h2);
        store4(&psi[3][k], su * h0);
        store4(&psi[4][k], su * h1);
        store4(&psi[5][k], su * h2);
        store4(&psi[6][k], sv * h0);
        store4(&psi[7][k], sv * h1);
        store4(&psi[8][k], sv * h2);
      } else {
        store4(&psi[0][k], g0 * su);
        store4(&psi[1][k], g1 * su);
        store4(&psi[2][k], g0 * sv);
        store4(&psi[3][k], g1 * sv);
        store4(&psi[4][k], g0);
        store4(&psi[5][k], g1);
      }
    }
    accumulateBlock<P>(psi, bk.rw, bk.rwr, n4, C[j], beta[j]);
    used[j] = 1;
    bk.nr = 0;
  }
  void pushRaw(int j, double su, double sv, double g0, double g1, double xc, double yc, double w, double wr) {
    Block<P>& bk = (*blocks)[j];
    const int k = bk.nr;
    bk.su[k] = float(su);
    bk.sv[k] = float(sv);
    bk.g0[k] = float(g0);
    bk.g1[k] = float(g1);
    bk.xc[k] = float(xc);
    bk.yc[k] = float(yc);
    bk.rw[k] = float(w);
    bk.rwr[k] = float(wr);
    if (++bk.nr == kBlock) flushRaw(j);
  }
  void flushAll() {
    for (size_t j = 0; j < blocks->size(); ++j) {
      flush(static_cast<int>(j));
      flushRaw(static_cast<int>(j));
    }
  }
};

double huberWeight(double r, double k) {
  if (k <= 0) return 1.0;
  double a = std::abs(r);
  return a <= k ? 1.0 : k / a;
}

bool convex(const std::vector<Eigen::Vector2d>& p) {
  const size_t n = p.size();
  int sign = 0;
  for (size_t i = 0; i < n; ++i) {
    Eigen::Vector2d a = p[(i + 1) % n] - p[i], b = p[(i + 2) % n] - p[(i + 1) % n];
    double z = a.x() * b.y() - a.y() * b.x();
    if (std::abs(z) < 1e-12) continue;
    int s = z > 0 ? 1 : -1;
    if (sign == 0) sign = s;
    else if (s != sign) return false;
  }
  return true;
}

// The spans of x on row y where all half-planes offset by +delta (outer) and
// by -delta (inner) hold; as rowSpan twice, in one loop.
void rowSpans(const LinkSetup& L, double y, double& lo, double& hi, double& ilo, double& ihi) {
  lo = ilo = -1e18;
  hi = ihi = 1e18;
  const auto& R = L.right;
  for (size_t i = 0; i < R.k.size(); ++i) {
    hi = std::min(hi, R.co[i] + R.k[i] * y);
    ihi = std::min(ihi, R.ci[i] + R.k[i] * y);
  }
  const auto& Lf = L.left;
  for (size_t i = 0; i < Lf.k.size(); ++i) {
    lo = std::max(lo, Lf.co[i] + Lf.k[i] * y);
    ilo = std::max(ilo, Lf.ci[i] + Lf.k[i] * y);
  }
  bool outer_empty = false, inner_empty = false;
  const auto& F = L.flat;
  for (size_t i = 0; i < F.k.size(); ++i) {
    outer_empty = outer_empty || F.co[i] + F.k[i] * y < 0;
    inner_empty = inner_empty || F.ci[i] + F.k[i] * y < 0;
  }
  if (outer_empty) lo = 1e18, hi = -1e18;
  if (inner_empty) ilo = 1e18, ihi = -1e18;
}

// signedDistance(poly, (x, y)) for the convex polygon of S, from its
// half-planes: inside, the distance to the boundary is the smallest distance
// to an edge's line (its foot lies on the edge); outside, the largest
// violation is the distance when its foot lies inside that edge. Near a
// vertex outside, the general routine.
BoundaryDistance windowDistance(const LinkSetup& S, double x, double y) {
  const int nh = static_cast<int>(S.hn.size());
  // signedDistance's edge order (the last edge first) and its strict '<'
  // tie-break: the first largest violation.
  int best = nh - 1;
  double vmax = S.hn[best].x() * x + S.hn[best].y() * y - S.hc[best];
  for (int i = 0; i + 1 < nh; ++i) {
    const double v = S.hn[i].x() * x + S.hn[i].y() * y - S.hc[i];
    if (v > vmax) vmax = v, best = i;
  }
  const std::vector<Eigen::Vector2d>& poly = S.W->poly;
  const int e = S.hedge[best];
  const Eigen::Vector2d& a = poly[e];
  const Eigen::Vector2d d = poly[(e + 1) % poly.size()] - a;
  const double t = ((x - a.x()) * d.x() + (y - a.y()) * d.y()) / d.squaredNorm();
  if (vmax > 0 && !(t > 0 && t < 1)) return signedDistance(poly, Eigen::Vector2d(x, y), S.orientation);
  BoundaryDistance bd;
  bd.d = -vmax;
  bd.edge = e;
  bd.t = std::clamp(t, 0.0, 1.0);
  bd.normal = S.hn[best];
  return bd;
}

// Bilinear template sample at texel coordinates (fx, fy) known to be on the
// grid, as LinkTemplate::sample computes it; gradient per mm.
struct TexSample {
  float T;
  double gu, gv;
};
template <bool Deriv>
__attribute__((always_inline)) inline TexSample texAt(const LinkSetup& S, double fx, double fy) {
  const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
  const float* r0 = S.val + size_t(iy) * S.stride + ix;
  const float* r1 = r0 + S.stride;
  const double ax = fx - ix, ay = fy - iy;
  const double top = r0[0] + ax * (r0[1] - r0[0]);
  const double bot = r1[0] + ax * (r1[1] - r1[0]);
  TexSample t;
  t.T = static_cast<float>(top + ay * (bot - top));
  if constexpr (Deriv) {
    t.gu = ((r0[1] - r0[0]) * (1 - ay) + (r1[1] - r1[0]) * ay) * S.inv_texel;
    t.gv = (bot - top) * S.inv_texel;
  } else {
    t.gu = t.gv = 0;
  }
  return t;
}

// psi of the region term at pixel (x, y) with template coordinates (su, sv)
// and template gradient (gu, gv) per mm. Affine: the gradient in the image is
// A_inv^T g. Perspective: with g = Hinv (x, y, 1) = (s, 1) / z, ds/dw =
// (Hinv[0:2, 0:2] - s Hinv[2, 0:2]) z, and Jpi = [fx 0 -(x - cx); 0 fy
// -(y - cy)] / z, so h = Jpi^T (ds/dw)^T g needs neither z nor an inverse.
template <int P>
inline void psiAt(const LinkSetup& S, double x, double y, double su, double sv, double gu, double gv,
                  double* psi) {
  if constexpr (P == 6) {
    const double gx = S.ai[0] * gu + S.ai[2] * gv, gy = S.ai[1] * gu + S.ai[3] * gv;
    psi[0] = gx * su;
    psi[1] = gy * su;
    psi[2] = gx * sv;
    psi[3] = gy * sv;
    psi[4] = gx;
    psi[5] = gy;
  } else {
    const double* h = S.hi;
    const double m0 = gu * (h[0] - su * h[6]) + gv * (h[3] - sv * h[6]);
    const double m1 = gu * (h[1] - su * h[7]) + gv * (h[4] - sv * h[7]);
    const double h0 = S.fx * m0, h1 = S.fy * m1, h2 = -(x - S.cx) * m0 - (y - S.cy) * m1;
    psi[0] = h0;
    psi[1] = h1;
    psi[2] = h2;
    psi[3] = su * h0;
    psi[4] = su * h1;
    psi[5] = su * h2;
    psi[6] = sv * h0;
    psi[7] = sv * h1;
    psi[8] = sv * h2;
  }
}

// Template coordinates of pixel (x, y).
template <int P>
inline void toTemplate(const LinkSetup& S, double x, double y, double& su, double& sv) {
  if constexpr (P == 6) {
    const double dx = x - S.at[0], dy = y - S.at[1];
    su = S.ai[0] * dx + S.ai[1] * dy;
    sv = S.ai[2] * dx + S.ai[3] * dy;
  } else {
    const double* h = S.hi;
    const double gx = h[0] * x + h[1] * y + h[2], gy = h[3] * x + h[4] * y + h[5], gz = h[6] * x + h[7] * y + h[8];
    su = gx / gz;
    sv = gy / gz;
  }
}

inline bool texCoords(const LinkSetup& S, double su, double sv, double& fx, double& fy) {
  fx = (su - S.ox) * S.inv_texel;
  fy = (sv - S.oy) * S.inv_texel;
  return fx >= 0 && fy >= 0 && fx < S.tcols - 1 && fy < S.trows - 1;
}

// A persistent pool: run(n, f) calls f(0..n-1) on the workers and the caller.
// A frame is a dozen passes a few hundred microseconds apart, and waking a
// sleeping thread costs tens of microseconds on a virtual machine (the idle
// vCPU halts): so a worker spins for a short while after each job before it
// sleeps on the condition variable, and the caller spins for the workers'
// last bands. Between frames (or when the machine is busy) the workers sleep.
class Pool {
 public:
  explicit Pool(int threads) {
    for (int t = 1; t < threads; ++t) workers_.emplace_back([this, t] { loop(t); });
  }
  ~Pool() {
    {
      std::lock_guard<std::mutex> lk(m_);
      quit_.store(true);
    }
    cv_.notify_all();
    for (auto& w : workers_) w.join();
  }
  // f(i, t): item i on thread t (0 the caller, 1.. the workers).
  void run(int n, const std::function<void(int, int)>& f) {
    if (workers_.empty() || n < 2) {
      for (int i = 0; i < n; ++i) f(i, 0);
      return;
    }
    job_ = &f;
    njobs_ = n;
    next_.store(0);
    active_.store(static_cast<int>(workers_.size()));
    {
      std::lock_guard<std::mutex> lk(m_);
      gen_.fetch_add(1, std::memory_order_release);
    }
    cv_.notify_all();
    work(f, n, 0);
    // The workers hold f until they have seen the job through.
    for (int i = 0; active_.load(std::memory_order_acquire) != 0; ++i) {
      if (i % 16 == 15) std::this_thread::yield();
      else pause();
    }
  }

 private:
  static void pause() {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#else
    std::this_thread::yield();
#endif
  }
  void work(const std::function<void(int, int)>& f, int n, int t) {
    for (int i = next_++; i < n; i = next_++) f(i, t);
  }
  // Spins up to kSpin for a new generation; true if one came.
  bool spinFor(uint64_t seen) const {
    constexpr auto kSpin = std::chrono::microseconds(400);
    const auto t0 = std::chrono::steady_clock::now();
    while (true) {
      for (int i = 0; i < 16; ++i) {
        if (gen_.load(std::memory_order_acquire) != seen || quit_.load()) return true;
        pause();
      }
      // Another thread of the process (the capture thread decoding the next
      // frame) gets the core if it wants it.
      std::this_thread::yield();
      if (std::chrono::steady_clock::now() - t0 > kSpin) return false;
    }
  }
  void loop(int t) {
    uint64_t seen = 0;
    while (true) {
      if (!spinFor(seen)) {
        std::unique_lock<std::mutex> lk(m_);
        cv_.wait(lk, [&] { return quit_.load() || gen_.load() != seen; });
      }
      if (quit_.load()) return;
      seen = gen_.load(std::memory_order_acquire);
      work(*job_, njobs_, t);
      active_.fetch_sub(1, std::memory_order_release);
    }
  }
  std::vector<std::thread> workers_;
  std::mutex m_;
  std::condition_variable cv_;
  const std::function<void(int, int)>* job_ = nullptr;
  int njobs_ = 0;
  std::atomic<int> next_{0}, active_{0};
  std::atomic<uint64_t> gen_{0};
  std::atomic<bool> quit_{false};
};

}  // namespace

struct OnePassKernel::Impl {
  int threads = 1;
  std::unique_ptr<Pool> pool;
  std::vector<BandAcc<6>> bands6;
  std::vector<BandAcc<9>> bands9;
  // Per thread: the pending blocks of the band it runs, and row scratch.
  template <int P>
  struct alignas(64) Scratch {  // own cache lines: no false sharing of the vectors' ends
    std::vector<Block<P>> blocks;
    std::vector<Span> spans;
    std::vector<int> cuts, cover;
    std::vector<Lay> stack;
  };
  std::vector<Scratch<6>> scratch6;
  std::vector<Scratch<9>> scratch9;
  template <int P>
  std::vector<Scratch<P>>& scratch() {
    if constexpr (P == 6) return scratch6;
    else return scratch9;
  }
  std::vector<LinkSetup> links;
  Eigen::MatrixXd dq_scratch, cphi, hphi;  // per-link setup and assembly scratch
  template <int P>
  std::vector<BandAcc<P>>& bands() {
    if constexpr (P == 6) return bands6;
    else return bands9;
  }
  template <int P, Mode kMode>
  PassOutput run(const PassInput& in, const PassConfig& cfg);
};

OnePassKernel::OnePassKernel(int threads) : impl_(std::make_unique<Impl>()) {
  impl_->threads = std::max(1, threads);
  if (impl_->threads > 1) impl_->pool = std::make_unique<Pool>(impl_->threads);
}
OnePassKernel::~OnePassKernel() = default;
int OnePassKernel::threads() const { return impl_->threads; }

namespace {
bool affineInput(const PassInput& in) {
  return !in.warps->empty() && (*in.warps)[0].mode == Deformation::Affine;
}
}  // namespace

PassOutput OnePassKernel::run(const PassInput& in, const PassConfig& cfg, bool want_jacobian) {
  if (affineInput(in))
    return want_jacobian ? impl_->run<6, Mode::Jacobian>(in, cfg) : impl_->run<6, Mode::Energy>(in, cfg);
  return want_jacobian ? impl_->run<9, Mode::Jacobian>(in, cfg) : impl_->run<9, Mode::Energy>(in, cfg);
}

OnePassKernel::Residual OnePassKernel::residual(const PassInput& in, const PassConfig& cfg) {
  PassOutput o = affineInput(in) ? impl_->run<6, Mode::Residual>(in, cfg) : impl_->run<9, Mode::Residual>(in, cfg);
  return {o.ne.E, o.ne.pixels};
}

template <int P, Mode kMode>
PassOutput OnePassKernel::Impl::run(const PassInput& in, const PassConfig& cfg) {
  using Vec = Eigen::Matrix<double, P, 1>;
  using Mat = Eigen::Matrix<double, P, P>;
  constexpr bool kJac = kMode == Mode::Jacobian;
  constexpr bool kSeg = kMode != Mode::Residual;
  const auto& warps = *in.warps;
  const int L = static_cast<int>(warps.size());
  const int n = in.num_dofs;
  const cv::Rect roi = in.roi & cv::Rect(0, 0, in.image->cols, in.image->rows);
  constexpr bool affine = P == 6;
  const double ramp = cfg.ramp_px;
  const double inv_ramp = 1.0 / ramp;
  const double huber_k = cfg.huber_k;

  // Per-link setup: half-planes, chain DOFs, Phi, flattened warp and template.
  const double span_delta = 0.5 * ramp + 1e-7;  // rowSpans' outer/inner offsets
  links.resize(L);
  for (int j = 0; j < L; ++j) links[j].reset();
  for (size_t r = 0; r < in.order.size(); ++r) links[in.order[r]].rank = static_cast<int>(r);
  for (int j = 0; j < L; ++j) {
    LinkSetup& S = links[j];
    const LinkWarp& W = warps[j];
    S.W = &W;
    S.T = in.tpl[j];
    bool in_order = std::find(in.order.begin(), in.order.end(), j) != in.order.end();
    S.usable = W.valid && S.T != nullptr && in_order;
    if (!S.usable) continue;
    if (!convex(W.poly)) {
      PassOutput ref = referencePass(in, cfg, kJac);
      return ref;
    }
    double area2 = 0;
    const size_t nv = W.poly.size();
    for (size_t i = 0, k = nv - 1; i < nv; k = i++) area2 += W.poly[k].x() * W.poly[i].y() - W.poly[i].x() * W.poly[k].y();
    for (size_t k = 0; k < nv; ++k) {
      const Eigen::Vector2d& a = W.poly[k];
      const Eigen::Vector2d& b = W.poly[(k + 1) % nv];
      Eigen::Vector2d e = b - a;
      if (e.norm() < 1e-12) continue;
      e.normalize();
      Eigen::Vector2d nrm = area2 > 0 ? Eigen::Vector2d(e.y(), -e.x()) : Eigen::Vector2d(-e.y(), e.x());
      S.hn.push_back(nrm);
      S.hc.push_back(nrm.dot(a));
      S.hedge.push_back(static_cast<int>(k));
      // n.x x + n.y y <= c widened by +-delta, solved for x on row y.
      const double na = nrm.x(), nb = nrm.y(), c = S.hc.back();
      auto& rb = na > 1e-12 ? S.right : na < -1e-12 ? S.left : S.flat;
      if (&rb == &S.flat) {
        rb.k.push_back(-nb), rb.co.push_back(c + span_delta), rb.ci.push_back(c - span_delta);
      } else {
        rb.k.push_back(-nb / na), rb.co.push_back((c + span_delta) / na), rb.ci.push_back((c - span_delta) / na);
      }
    }
    if (kJac) {
      Eigen::MatrixXd& full = dq_scratch;
      full.resize(P, n);
      if (affine) {
        for (int k = 0; k < 3; ++k) full.middleRows(2 * k, 2) = W.D[k];
      } else {
        for (int k = 0; k < 3; ++k) full.middleRows(3 * k, 3) = W.B[k];
        for (const auto& s : W.poly_uv) {
          Eigen::Vector3d p = W.P0 + s.x() * W.Pu + s.y() * W.Pv;
          const double iz = 1.0 / p.z();
          Eigen::Matrix<double, 2, 3> Jp;
          Jp << W.fx * iz, 0, -W.fx * p.x() * iz * iz, 0, W.fy * iz, -W.fy * p.y() * iz * iz;
          S.vert_jpi.push_back(Jp);
        }
      }
      for (int c = 0; c < n; ++c)
        if (full.col(c).cwiseAbs().maxCoeff() > 0) S.dofs.push_back(c);
      S.Phi.resize(P, S.dofs.size());
      for (size_t c = 0; c < S.dofs.size(); ++c) S.Phi.col(c) = full.col(S.dofs[c]);
    }
    S.box = W.bbox & roi;
    S.orientation = polygonOrientation(W.poly);
    const LinkTemplate& T = *S.T;
    S.val = T.value.ptr<float>(0);
    S.stride = T.value.step1();
    S.ox = T.origin_uv.x();
    S.oy = T.origin_uv.y();
    S.inv_texel = 1.0 / T.texel_mm;
    S.tcols = T.value.cols;
    S.trows = T.value.rows;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) S.hi[3 * r + c] = W.H_inv(r, c);
    if (affine) {
      S.ai[0] = W.A_inv(0, 0), S.ai[1] = W.A_inv(0, 1), S.ai[2] = W.A_inv(1, 0), S.ai[3] = W.A_inv(1, 1);
      S.at[0] = W.A(0, 2), S.at[1] = W.A(1, 2);
    }
    S.fx = W.fx, S.fy = W.fy, S.cx = W.cx, S.cy = W.cy;
  }

  const cv::Mat& I = *in.image;
  const cv::Mat* Bimg = in.background && !in.background->empty() ? in.background : nullptr;
  const int nbands = (roi.height + kBandRows - 1) / kBandRows;
  auto& band_acc = bands<P>();
  if (static_cast<int>(band_acc.size()) < nbands) band_acc.resize(nbands);

  // Template value (and psi) of link S at pixel (x, y); false off the grid.
  auto regionAt = [&](const LinkSetup& S, double x, double y, float& T, double* psi) {
    double su, sv, fx, fy;
    toTemplate<P>(S, x, y, su, sv);
    // The same domain as LinkTemplate::sample: 0 <= f < size - 1.
    if (!texCoords(S, su, sv, fx, fy)) return false;
    const TexSample t = texAt<kJac>(S, fx, fy);
    T = t.T;
    if constexpr (kJac) psiAt<P>(S, x, y, su, sv, t.gu, t.gv, psi);
    return true;
  };
  // psi of dM/dq * ramp at pixel w (on the soft edge).
  auto boundaryPsi = [&](const LinkSetup& S, const BoundaryDistance& bd, Vec& psi) {
    const LinkWarp& W = *S.W;
    const int a = bd.edge, b = (bd.edge + 1) % static_cast<int>(W.poly.size());
    const Eigen::Vector2d& sa = W.poly_uv[a];
    const Eigen::Vector2d& sb = W.poly_uv[b];
    const Eigen::Vector2d& nn = bd.normal;
    if constexpr (affine) {
      Eigen::Vector2d s = (1 - bd.t) * sa + bd.t * sb;
      psi[0] = nn.x() * s.x(), psi[1] = nn.y() * s.x(), psi[2] = nn.x() * s.y();
      psi[3] = nn.y() * s.y(), psi[4] = nn.x(), psi[5] = nn.y();
    } else {
      const Eigen::Vector3d ha = S.vert_jpi[a].transpose() * nn, hb = S.vert_jpi[b].transpose() * nn;
      const double ta = 1 - bd.t, tb = bd.t;
      for (int i = 0; i < 3; ++i) {
        psi[i] = ta * ha[i] + tb * hb[i];
        psi[3 + i] = ta * (sa.x() * ha[i]) + tb * (sb.x() * hb[i]);
        psi[6 + i] = ta * (sa.y() * ha[i]) + tb * (sb.y() * hb[i]);
      }
    }
  };

  // The region term over a run of pixels [x0, x1) of row y that see link S
  // alone (M = 1). Returns false (nothing added) if the run leaves the
  // template grid, so the caller takes the general path.
  auto fastSegment = [&](const LinkSetup& S, const float* Irow, int y, int x0, int x1, BandAcc<P>& acc) {
    const LinkWarp& W = *S.W;
    // Template coordinates along the row: affine s(x) = s0 + x ds; perspective
    // via homogeneous coordinates g(x) = g0 + x dg.
    const Eigen::Vector3d h0 = W.H_inv * Eigen::Vector3d(x0, y, 1), dh = W.H_inv.col(0);
    const Eigen::Vector2d s0 = affine ? Eigen::Vector2d(W.A_inv * (Eigen::Vector2d(x0, y) - W.A.col(2)))
                                      : Eigen::Vector2d(0, 0);
    const Eigen::Vector2d ds = affine ? Eigen::Vector2d(W.A_inv.col(0)) : Eigen::Vector2d(0, 0);
    auto sAt = [&](int x, double& su, double& sv) {
      const double k = double(x - x0);
      if constexpr (affine) {
        su = s0.x() + k * ds.x();
        sv = s0.y() + k * ds.y();
      } else {
        const double iz = 1.0 / (h0.z() + k * dh.z());
        su = (h0.x() + k * dh.x()) * iz;
        sv = (h0.y() + k * dh.y()) * iz;
      }
    };
    double su, sv, fx, fy;
    sAt(x0, su, sv);
    if (!texCoords(S, su, sv, fx, fy)) return false;
    sAt(x1 - 1, su, sv);
    if (!texCoords(S, su, sv, fx, fy)) return false;
    const int link = W.link;
    double E = 0, sii = 0, scc = 0, sic = 0;
    const double* hi = S.hi;
    const double yc = y - S.cy;
    for (int x = x0; x < x1; ++x) {
      sAt(x, su, sv);
      fx = (su - S.ox) * S.inv_texel;
      fy = (sv - S.oy) * S.inv_texel;
      const TexSample t = texAt<kJac>(S, fx, fy);
      const double Iv = Irow[x];
      const double r = Iv - t.T;
      const double wt = huberWeight(r, huber_k);
      E += 0.5 * wt * r * r;
      if constexpr (kSeg) {
        sii += Iv * Iv;
        scc += double(t.T) * t.T;
        sic += Iv * t.T;
      }
      if constexpr (kJac) {
        // psiAt's terms; psi itself is formed at the block's flush.
        if constexpr (affine) {
          acc.pushRaw(link, su, sv, S.ai[0] * t.gu + S.ai[2] * t.gv, S.ai[1] * t.gu + S.ai[3] * t.gv, 0, 0, wt, wt * r);
        } else {
          const double m0 = t.gu * (hi[0] - su * hi[6]) + t.gv * (hi[3] - sv * hi[6]);
          const double m1 = t.gu * (hi[1] - su * hi[7]) + t.gv * (hi[4] - sv * hi[7]);
          acc.pushRaw(link, su, sv, m0, m1, x - S.cx, yc, wt, wt * r);
        }
      }
    }
    const int len = x1 - x0;
    acc.E += E;
    acc.pixels += len;
    if constexpr (kSeg) {
      acc.sum_ii += sii;
      acc.sum_cc += scc;
      acc.sum_ic += sic;
      acc.modelled += len;
      acc.visible[link] += len;
      acc.lii[link] += sii;
      acc.ltt[link] += scc;
      acc.lit[link] += sic;
    }
    return true;
  };
  // Window areas and occluders of every covering link over a fast-path run.
  auto segmentStats = [&](const std::vector<int>& cover, const std::vector<Span>& spans, int y, int x0,
                          int x1, BandAcc<P>& acc) {
    bool all_inner = true;
    for (int k : cover) all_inner = all_inner && spans[k].i0 <= x0 && x1 - 1 <= spans[k].i1;
    if (all_inner) {
      const double len = x1 - x0;
      for (size_t k = 0; k < cover.size(); ++k) {
        acc.area[spans[cover[k]].link] += len;
        if (k + 1 < cover.size()) acc.occ[size_t(spans[cover[k + 1]].link) * L + spans[cover[k]].link] += len;
      }
      return;
    }
    double Ms[16];
    int ids[16];
    for (int x = x0; x < x1; ++x) {
      int m = 0;
      for (int k : cover) {
        if (m == 16) break;
        const Span& sp = spans[k];
        double Mw = 1;
        if (!(sp.i0 <= x && x <= sp.i1))
          Mw = std::clamp(0.5 + windowDistance(links[sp.link], x, y).d * inv_ramp, 0.0, 1.0);
        if (Mw <= 0) continue;
        Ms[m] = Mw;
        ids[m++] = sp.link;
      }
      for (int k = 0; k < m; ++k) {
        acc.area[ids[k]] += Ms[k];
        if (k + 1 < m) acc.occ[size_t(ids[k + 1]) * L + ids[k]] += Ms[k + 1] * Ms[k];
      }
    }
  };

  auto& thread_scratch = scratch<P>();
  if (static_cast<int>(thread_scratch.size()) < threads) thread_scratch.resize(threads);
  auto processBand = [&](int band, int thread) {
    BandAcc<P>& acc = band_acc[band];
    auto& ts = thread_scratch[thread];
    acc.blocks = &ts.blocks;
    acc.init(L, kMode);
    if constexpr (kJac) {
      acc.focal.resize(L);
      for (int j = 0; j < L; ++j) acc.focal[j] = {float(links[j].fx), float(links[j].fy)};
    }
    const int y0 = roi.y + band * kBandRows, y1 = std::min(roi.y + roi.height, y0 + kBandRows);
    // Row scratch of the thread (no allocation per pass).
    std::vector<Span>& spans = ts.spans;
    std::vector<int>& cuts = ts.cuts;
    std::vector<int>& cover = ts.cover;
    std::vector<Lay>& stack = ts.stack;
    Vec psi[8], psib;
    float Tv[8];
    double below[8], tau[8];
    int vis_links[8];
    for (int y = y0; y < y1; ++y) {
      const float* Irow = I.ptr<float>(y);
      const float* Brow = Bimg ? Bimg->ptr<float>(y) : nullptr;
      spans.clear();
      cuts.clear();
      cuts.push_back(roi.x);
      cuts.push_back(roi.x + roi.width);
      for (int j = 0; j < L; ++j) {
        const LinkSetup& S = links[j];
        if (!S.usable || y < S.box.y || y >= S.box.y + S.box.height) continue;
        double lo, hi, ilo, ihi;
        rowSpans(S, y, lo, hi, ilo, ihi);
        Span sp{j, std::max(int(std::ceil(lo)), roi.x), std::min(int(std::floor(hi)), roi.x + roi.width - 1), 1, 0};
        if (sp.o0 > sp.o1) continue;
        lo = ilo, hi = ihi;
        sp.i0 = std::max(int(std::ceil(lo)), sp.o0);
        sp.i1 = std::min(int(std::floor(hi)), sp.o1);
        spans.push_back(sp);
        cuts.push_back(sp.o0);
        cuts.push_back(sp.o1 + 1);
        if (sp.i0 <= sp.i1) {
          cuts.push_back(sp.i0);
          cuts.push_back(sp.i1 + 1);
        }
      }
      // Most visible first, once per row, so each segment's cover comes out ordered.
      std::sort(spans.begin(), spans.end(),
                [&](const Span& a, const Span& b) { return links[a.link].rank < links[b.link].rank; });
      std::sort(cuts.begin(), cuts.end());
      cuts.erase(std::unique(cuts.begin(), cuts.end()), cuts.end());
      for (size_t c = 0; c + 1 < cuts.size(); ++c) {
        const int x0 = cuts[c], x1 = cuts[c + 1];
        if (x0 < roi.x || x1 > roi.x + roi.width || x0 >= x1) continue;
        cover.clear();
        for (size_t k = 0; k < spans.size(); ++k)
          if (spans[k].o0 <= x0 && x1 - 1 <= spans[k].o1) cover.push_back(static_cast<int>(k));
        if (cover.empty()) {
          // Four partial sums (independent adds), combined in a fixed order.
          double e[4] = {0, 0, 0, 0};
          int x = x0;
          if (Brow) {
            for (; x + 4 <= x1; x += 4)
              for (int k = 0; k < 4; ++k) {
                const double r = double(Irow[x + k]) - Brow[x + k];
                e[k] += r * r;
              }
            for (; x < x1; ++x) {
              const double r = double(Irow[x]) - Brow[x];
              e[0] += r * r;
            }
          } else {
            for (; x + 4 <= x1; x += 4)
              for (int k = 0; k < 4; ++k) e[k] += double(Irow[x + k]) * Irow[x + k];
            for (; x < x1; ++x) e[0] += double(Irow[x]) * Irow[x];
          }
          acc.E += 0.5 * ((e[0] + e[1]) + (e[2] + e[3]));
          acc.pixels += x1 - x0;
          continue;
        }
        // (spans are in rank order: so is cover)
        // Fast path: the most visible covering link is fully inside here, so
        // every pixel sees it alone (M = 1): region term only.
        const Span& top = spans[cover[0]];
        if (cfg.windows && top.i0 <= x0 && x1 - 1 <= top.i1) {
          const LinkSetup& S = links[top.link];
          if (fastSegment(S, Irow, y, x0, x1, acc)) {
            if constexpr (kSeg) segmentStats(cover, spans, y, x0, x1, acc);
            continue;
          }
        }
        for (int x = x0; x < x1; ++x) {
          const double Iv = Irow[x];
          const double B = Brow ? Brow[x] : 0.0;
          // Windows of every covering link at this pixel, most visible first.
          stack.clear();
          for (int k : cover) {
            const Span& sp = spans[k];
            Lay ly{sp.link, 1.0, false, {}};
            if (!(sp.i0 <= x && x <= sp.i1)) {
              ly.bd = windowDistance(links[sp.link], x, y);
              ly.M = std::clamp(0.5 + ly.bd.d * inv_ramp, 0.0, 1.0);
              ly.edge = ly.M > 0 && ly.M < 1;
              if (ly.M <= 0) continue;
            }
            stack.push_back(ly);
            // E alone: nothing below the first opaque layer is seen (with windows).
            if (!kSeg && cfg.windows && ly.M >= 1) break;
          }
          if (stack.empty()) {
            const double r = Iv - B;
            acc.E += 0.5 * r * r;
            acc.pixels++;
            continue;
          }
          if constexpr (kSeg) {
            for (size_t k = 0; k < stack.size(); ++k) {
              acc.area[stack[k].link] += stack[k].M;
              if (cfg.windows && k + 1 < stack.size())
                acc.occ[size_t(stack[k + 1].link) * L + stack[k].link] += stack[k + 1].M * stack[k].M;
            }
          }
          if (!cfg.windows) {
            for (const Lay& ly : stack) {
              float T;
              if (!regionAt(links[ly.link], x, y, T, psi[0].data())) continue;
              const double r = ly.M * (Iv - T);
              const double wt = huberWeight(r, huber_k);
              acc.E += 0.5 * wt * r * r;
              acc.pixels++;
              if constexpr (kSeg) {
                acc.visible[ly.link] += ly.M;
                acc.sum_ii += Iv * Iv;
                acc.sum_cc += double(T) * T;
                acc.sum_ic += Iv * T;
                acc.modelled++;
                acc.lii[ly.link] += ly.M * Iv * Iv;
                acc.ltt[ly.link] += ly.M * double(T) * T;
                acc.lit[ly.link] += ly.M * Iv * T;
              }
              if constexpr (kJac) {
                const Vec q = ly.M * psi[0];
                acc.push(ly.link, q, wt, wt * r);
              }
            }
            continue;
          }
          // Visible layers: down to the first opaque one.
          int m = 0;
          bool modelled = true;
          for (const Lay& ly : stack) {
            if (m == 8) break;
            if (!regionAt(links[ly.link], x, y, Tv[m], psi[m].data())) {
              modelled = false;
              break;
            }
            vis_links[m] = static_cast<int>(&ly - stack.data());
            ++m;
            if (ly.M >= 1) break;
          }
          if (!modelled) continue;
          double X = B;
          for (int i = m - 1; i >= 0; --i) {
            below[i] = X;
            const double Mi = stack[vis_links[i]].M;
            X = Mi * Tv[i] + (1 - Mi) * X;
          }
          const double Ic = X;
          const double r = Iv - Ic;
          const double wt = huberWeight(r, huber_k);
          acc.E += 0.5 * wt * r * r;
          acc.pixels++;
          if constexpr (!kSeg) continue;
          tau[0] = 1;
          for (int i = 1; i < m; ++i) tau[i] = tau[i - 1] * (1 - stack[vis_links[i - 1]].M);
          acc.sum_ii += Iv * Iv;
          acc.sum_cc += Ic * Ic;
          acc.sum_ic += Iv * Ic;
          acc.modelled++;
          for (int i = 0; i < m; ++i) {
            const int lk = stack[vis_links[i]].link;
            const double wv = tau[i] * stack[vis_links[i]].M;
            acc.visible[lk] += wv;
            acc.lii[lk] += wv * Iv * Iv;
            acc.ltt[lk] += wv * double(Tv[i]) * Tv[i];
            acc.lit[lk] += wv * Iv * Tv[i];
          }
          if constexpr (kJac) {
            for (int i = 0; i < m; ++i) {
              const Lay& ly = stack[vis_links[i]];
              psi[i] *= tau[i] * ly.M;
              if (ly.edge && cfg.boundary_term) {
                boundaryPsi(links[ly.link], ly.bd, psib);
                psi[i] -= (tau[i] * (Tv[i] - below[i]) * inv_ramp) * psib;
              }
            }
            for (int i = 0; i < m; ++i) {
              const int a = stack[vis_links[i]].link;
              acc.push(a, psi[i], wt, wt * r);
              for (int k = i + 1; k < m; ++k) {
                const int b = stack[vis_links[k]].link;
                if (a < b) acc.crossBlock(a, b, L).noalias() += wt * psi[i] * psi[k].transpose();
                else acc.crossBlock(b, a, L).noalias() += wt * psi[k] * psi[i].transpose();
              }
            }
          }
        }
      }
    }
    if constexpr (kJac) acc.flushAll();
  };

  if (pool && nbands >= 2) {
    const std::function<void(int, int)> f = std::ref(processBand);
    pool->run(nbands, f);
  } else {
    for (int b = 0; b < nbands; ++b) processBand(b, 0);
  }

  // Merge bands in order (deterministic), then assemble H and b once.
  PassOutput out;
  out.ne.reset(kSeg ? n : 0);  // E-only: zero H and b of the full size, as referencePass
  if constexpr (kSeg) {
    out.seg.area.assign(L, 0);
    out.seg.visible.assign(L, 0);
    out.seg.link_ii.assign(L, 0);
    out.seg.link_tt.assign(L, 0);
    out.seg.link_it.assign(L, 0);
    out.seg.occluders.assign(L, {});
  }
  std::vector<Mat> C(kJac ? L : 0, Mat::Zero());
  std::vector<Vec> beta(kJac ? L : 0, Vec::Zero());
  std::vector<double> occ(kSeg ? size_t(L) * L : 0, 0.0);
  std::map<std::pair<int, int>, Mat> cross;
  for (int b = 0; b < nbands; ++b) {
    const BandAcc<P>& acc = band_acc[b];
    out.ne.E += acc.E;
    out.ne.pixels += acc.pixels;
    if constexpr (kSeg) {
      for (int j = 0; j < L; ++j) {
        out.seg.area[j] += acc.area[j];
        out.seg.visible[j] += acc.visible[j];
        out.seg.link_ii[j] += acc.lii[j];
        out.seg.link_tt[j] += acc.ltt[j];
        out.seg.link_it[j] += acc.lit[j];
      }
      for (size_t k = 0; k < occ.size(); ++k) occ[k] += acc.occ[k];
      out.seg.sum_ii += acc.sum_ii;
      out.seg.sum_cc += acc.sum_cc;
      out.seg.sum_ic += acc.sum_ic;
      out.seg.modelled_pixels += acc.modelled;
    }
    if constexpr (kJac) {
      for (int j = 0; j < L; ++j)
        if (acc.used[j]) {
          C[j] += acc.C[j];
          beta[j] += acc.beta[j];
        }
      for (size_t k = 0; k < acc.cross.size(); ++k) {
        auto it = cross.find(acc.cross_pairs[k]);
        if (it == cross.end()) cross.emplace(acc.cross_pairs[k], acc.cross[k]);
        else it->second += acc.cross[k];
      }
    }
  }
  if constexpr (kSeg) {
    for (int h = 0; h < L; ++h)
      for (int o = 0; o < L; ++o)
        if (occ[size_t(h) * L + o] != 0) out.seg.occluders[h][o] = occ[size_t(h) * L + o];
  }
  if constexpr (kJac) {
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, n);
    for (int j = 0; j < L; ++j) {
      const LinkSetup& S = links[j];
      if (!S.usable || S.dofs.empty()) continue;
      const Mat Cj = C[j].template selfadjointView<Eigen::Upper>();
      cphi.noalias() = Cj.lazyProduct(S.Phi);
      hphi.noalias() = S.Phi.transpose().lazyProduct(cphi);
      for (size_t a = 0; a < S.dofs.size(); ++a) {
        out.ne.b[S.dofs[a]] += S.Phi.col(a).dot(beta[j]);
        for (size_t c = 0; c < S.dofs.size(); ++c) H(S.dofs[a], S.dofs[c]) += hphi(a, c);
      }
    }
    for (const auto& [ab, Cab] : cross) {
      const LinkSetup& A = links[ab.first];
      const LinkSetup& Bs = links[ab.second];
      Eigen::MatrixXd h = A.Phi.transpose() * Cab * Bs.Phi;
      for (size_t a = 0; a < A.dofs.size(); ++a)
        for (size_t c = 0; c < Bs.dofs.size(); ++c) {
          H(A.dofs[a], Bs.dofs[c]) += h(a, c);
          H(Bs.dofs[c], A.dofs[a]) += h(a, c);
        }
    }
    out.ne.H = H;
  }
  return out;
}

}  // namespace digiteyes
