#include "core/onepass.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <thread>

namespace digiteyes {

namespace {

constexpr int kBandRows = 16;

struct LinkSetup {
  bool usable = false;
  int rank = 0;
  const LinkWarp* W = nullptr;
  const LinkTemplate* T = nullptr;
  std::vector<Eigen::Vector2d> hn;  // half-planes n.x <= c, n outward, unit
  std::vector<double> hc;
  std::vector<int> dofs;            // columns of the link's chain
  Eigen::MatrixXd Phi;              // P x dofs.size()
  std::vector<Eigen::Matrix<double, 2, 3>> vert_jpi;  // perspective: Jpi at vertices
  cv::Rect box;                     // bbox & roi
  double orientation = 1;           // sign of the polygon's area
};

struct Span {
  int link;
  int o0, o1;  // outer: M may be > 0 (inclusive)
  int i0, i1;  // inner: M == 1 (inclusive; empty if i0 > i1)
};

template <int P>
struct BandAcc {
  using Mat = Eigen::Matrix<double, P, P>;
  using Vec = Eigen::Matrix<double, P, 1>;
  std::vector<Mat> C;  // per link, P x P (upper triangle accumulated)
  std::vector<Vec> beta;
  std::vector<int> cross_index;     // L x L (a < b) -> index into cross, -1 none
  std::vector<Mat> cross;
  std::vector<std::pair<int, int>> cross_pairs;
  double E = 0;
  long pixels = 0;
  Segmentation seg;
  void init(int L) {
    C.assign(L, Mat::Zero());
    beta.assign(L, Vec::Zero());
    cross_index.assign(L * L, -1);
    cross.clear();
    cross_pairs.clear();
    E = 0;
    pixels = 0;
    seg = Segmentation{};
    seg.area.assign(L, 0);
    seg.visible.assign(L, 0);
    seg.occluders.assign(L, {});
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

// Span of x where all half-planes offset by delta hold, on row y.
void rowSpan(const LinkSetup& L, double y, double delta, double& lo, double& hi) {
  lo = -1e18;
  hi = 1e18;
  for (size_t i = 0; i < L.hn.size(); ++i) {
    const double a = L.hn[i].x();
    const double rhs = L.hc[i] + delta - L.hn[i].y() * y;
    if (a > 1e-12) hi = std::min(hi, rhs / a);
    else if (a < -1e-12) lo = std::max(lo, rhs / a);
    else if (rhs < 0) {
      lo = 1e18;
      hi = -1e18;
      return;
    }
  }
}

}  // namespace

struct OnePassKernel::Impl {
  int threads = 1;
  std::vector<BandAcc<6>> bands6;
  std::vector<BandAcc<9>> bands9;
  template <int P>
  std::vector<BandAcc<P>>& bands() {
    if constexpr (P == 6) return bands6;
    else return bands9;
  }
  template <int P>
  PassOutput run(const PassInput& in, const PassConfig& cfg, bool want_jacobian);
};

OnePassKernel::OnePassKernel(int threads) : impl_(std::make_unique<Impl>()) {
  impl_->threads = std::max(1, threads);
}
OnePassKernel::~OnePassKernel() = default;
int OnePassKernel::threads() const { return impl_->threads; }

PassOutput OnePassKernel::run(const PassInput& in, const PassConfig& cfg, bool want_jacobian) {
  const bool affine = !in.warps->empty() && (*in.warps)[0].mode == Deformation::Affine;
  return affine ? impl_->run<6>(in, cfg, want_jacobian) : impl_->run<9>(in, cfg, want_jacobian);
}

template <int P>
PassOutput OnePassKernel::Impl::run(const PassInput& in, const PassConfig& cfg, bool want_jacobian) {
  using Vec = Eigen::Matrix<double, P, 1>;
  using Mat = Eigen::Matrix<double, P, P>;
  const auto& warps = *in.warps;
  const int L = static_cast<int>(warps.size());
  const int n = in.num_dofs;
  const cv::Rect roi = in.roi & cv::Rect(0, 0, in.image->cols, in.image->rows);
  constexpr bool affine = P == 6;
  const double ramp = cfg.ramp_px;

  // Per-link setup: half-planes, chain DOFs, Phi.
  std::vector<LinkSetup> links(L);
  for (size_t r = 0; r < in.order.size(); ++r) links[in.order[r]].rank = static_cast<int>(r);
  for (int j = 0; j < L; ++j) {
    LinkSetup& S = links[j];
    const LinkWarp& W = warps[j];
    S.W = &W;
    S.T = in.tpl[j];
    bool in_order = std::find(in.order.begin(), in.order.end(), j) != in.order.end();
    S.usable = W.valid && S.T != nullptr && in_order;
    if (!S.usable) continue;
    if (!convex(W.poly)) return referencePass(in, cfg, want_jacobian);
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
    }
    Eigen::MatrixXd full(P, n);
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
    S.box = W.bbox & roi;
    S.orientation = polygonOrientation(W.poly);
  }

  const cv::Mat& I = *in.image;
  const cv::Mat* Bimg = in.background && !in.background->empty() ? in.background : nullptr;
  const int nbands = (roi.height + kBandRows - 1) / kBandRows;
  auto& band_acc = bands<P>();
  band_acc.resize(nbands);

  // psi of the region term for layer j at pixel w; returns false off the grid.
  auto regionPsi = [&](const LinkSetup& S, const Eigen::Vector2d& w, bool deriv, float& T,
                       Vec& psi) {
    const LinkWarp& W = *S.W;
    Eigen::Vector2d s = W.toTemplate(w);
    Eigen::Vector2d gs;
    if (!S.T->sample(s, T, deriv ? &gs : nullptr)) return false;
    if (!deriv) return true;
    if (affine) {
      Eigen::Vector2d gw = W.A_inv.transpose() * gs;
      if constexpr (P == 6) psi << gw.x() * s.x(), gw.y() * s.x(), gw.x() * s.y(), gw.y() * s.y(), gw.x(), gw.y();
    } else {
      Eigen::Vector3d p = W.P0 + s.x() * W.Pu + s.y() * W.Pv;
      const double iz = 1.0 / p.z();
      Eigen::Matrix<double, 2, 3> Jp;
      Jp << W.fx * iz, 0, -W.fx * p.x() * iz * iz, 0, W.fy * iz, -W.fy * p.y() * iz * iz;
      Eigen::Matrix<double, 3, 2> E;
      E.col(0) = W.Pu;
      E.col(1) = W.Pv;
      Eigen::Matrix2d dfds = Jp * E;
      Eigen::Vector2d gw = dfds.transpose().inverse() * gs;
      Eigen::Vector3d h = Jp.transpose() * gw;
      if constexpr (P == 9) psi << h, s.x() * h, s.y() * h;
    }
    return true;
  };
  // psi of dM/dq * ramp at pixel w (on the soft edge).
  auto boundaryPsi = [&](const LinkSetup& S, const BoundaryDistance& bd, Vec& psi) {
    const LinkWarp& W = *S.W;
    const int a = bd.edge, b = (bd.edge + 1) % static_cast<int>(W.poly.size());
    const Eigen::Vector2d& sa = W.poly_uv[a];
    const Eigen::Vector2d& sb = W.poly_uv[b];
    const Eigen::Vector2d& nn = bd.normal;
    if (affine) {
      Eigen::Vector2d s = (1 - bd.t) * sa + bd.t * sb;
      if constexpr (P == 6) psi << nn.x() * s.x(), nn.y() * s.x(), nn.x() * s.y(), nn.y() * s.y(), nn.x(), nn.y();
    } else {
      Eigen::Vector3d ha = S.vert_jpi[a].transpose() * nn, hb = S.vert_jpi[b].transpose() * nn;
      if constexpr (P == 9) {
        Vec pa, pb;
        pa << ha, sa.x() * ha, sa.y() * ha;
        pb << hb, sb.x() * hb, sb.y() * hb;
        psi = (1 - bd.t) * pa + bd.t * pb;
      }
    }
  };

  // The region term over a run of pixels [x0, x1) of row y that see link S
  // alone. Returns false (nothing added) if a pixel falls off the template
  // grid, so the caller takes the general path.
  auto fastSegment = [&](const LinkSetup& S, const float* Irow, int y, int x0, int x1, bool deriv,
                         BandAcc<P>& acc) {
    const LinkWarp& W = *S.W;
    const LinkTemplate& T = *S.T;
    const double inv_texel = 1.0 / T.texel_mm;
    const float* val = T.value.ptr<float>(0);
    const size_t stride = T.value.step1();
    // Template coordinates along the row: affine s(x) = s0 + x ds; perspective
    // via homogeneous coordinates.
    Eigen::Vector3d h0 = W.H_inv * Eigen::Vector3d(x0, y, 1), dh = W.H_inv.col(0);
    Eigen::Vector2d s0 = W.A_inv * (Eigen::Vector2d(x0, y) - W.A.col(2)), ds = W.A_inv.col(0);
    // Check the run's ends first (the template grid is convex: a box).
    auto onGrid = [&](const Eigen::Vector2d& s) {
      const double fx = (s.x() - T.origin_uv.x()) * inv_texel, fy = (s.y() - T.origin_uv.y()) * inv_texel;
      return fx >= 0 && fy >= 0 && fx < T.value.cols - 1 && fy < T.value.rows - 1;
    };
    auto sAt = [&](int x) -> Eigen::Vector2d {
      if constexpr (affine) return s0 + double(x - x0) * ds;
      Eigen::Vector3d h = h0 + double(x - x0) * dh;
      return h.head<2>() / h.z();
    };
    if (!onGrid(sAt(x0)) || !onGrid(sAt(x1 - 1))) return false;
    Mat& C = acc.C[S.W->link];
    Vec& beta = acc.beta[S.W->link];
    const Eigen::Matrix2d AinvT = W.A_inv.transpose();
    Vec psi;
    double E = 0, sii = 0, scc = 0, sic = 0;
    for (int x = x0; x < x1; ++x) {
      const Eigen::Vector2d s = sAt(x);
      const double fx = (s.x() - T.origin_uv.x()) * inv_texel, fy = (s.y() - T.origin_uv.y()) * inv_texel;
      const int ix = static_cast<int>(fx), iy = static_cast<int>(fy);
      const float* r0 = val + iy * stride + ix;
      const float* r1 = r0 + stride;
      const double ax = fx - ix, ay = fy - iy;
      const double top = r0[0] + ax * (r0[1] - r0[0]);
      const double bot = r1[0] + ax * (r1[1] - r1[0]);
      const float Tv = static_cast<float>(top + ay * (bot - top));
      const double Iv = Irow[x];
      const double r = Iv - Tv;
      const double wt = huberWeight(r, cfg.huber_k);
      E += 0.5 * wt * r * r;
      sii += Iv * Iv;
      scc += double(Tv) * Tv;
      sic += Iv * Tv;
      if (!deriv) continue;
      const Eigen::Vector2d gs(((r0[1] - r0[0]) * (1 - ay) + (r1[1] - r1[0]) * ay) * inv_texel,
                               (bot - top) * inv_texel);
      if constexpr (affine) {
        const Eigen::Vector2d gw = AinvT * gs;
        psi << gw.x() * s.x(), gw.y() * s.x(), gw.x() * s.y(), gw.y() * s.y(), gw.x(), gw.y();
      } else {
        const Eigen::Vector3d p = W.P0 + s.x() * W.Pu + s.y() * W.Pv;
        const double iz = 1.0 / p.z();
        Eigen::Matrix<double, 2, 3> Jp;
        Jp << W.fx * iz, 0, -W.fx * p.x() * iz * iz, 0, W.fy * iz, -W.fy * p.y() * iz * iz;
        Eigen::Matrix<double, 3, 2> Em;
        Em.col(0) = W.Pu;
        Em.col(1) = W.Pv;
        const Eigen::Matrix2d dfds = Jp * Em;
        const Eigen::Vector2d gw = dfds.transpose().inverse() * gs;
        const Eigen::Vector3d h = Jp.transpose() * gw;
        psi << h, s.x() * h, s.y() * h;
      }
      C.template selfadjointView<Eigen::Upper>().rankUpdate(psi, wt);
      beta.noalias() += (wt * r) * psi;
    }
    const int len = x1 - x0;
    acc.E += E;
    acc.pixels += len;
    acc.seg.sum_ii += sii;
    acc.seg.sum_cc += scc;
    acc.seg.sum_ic += sic;
    acc.seg.modelled_pixels += len;
    acc.seg.visible[S.W->link] += len;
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
        acc.seg.area[spans[cover[k]].link] += len;
        if (k + 1 < cover.size()) acc.seg.occluders[spans[cover[k + 1]].link][spans[cover[k]].link] += len;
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
        double M = 1;
        if (!(sp.i0 <= x && x <= sp.i1))
          M = std::clamp(0.5 + signedDistance(links[sp.link].W->poly, Eigen::Vector2d(x, y), links[sp.link].orientation).d / ramp, 0.0, 1.0);
        if (M <= 0) continue;
        Ms[m] = M;
        ids[m++] = sp.link;
      }
      for (int k = 0; k < m; ++k) {
        acc.seg.area[ids[k]] += Ms[k];
        if (k + 1 < m) acc.seg.occluders[ids[k + 1]][ids[k]] += Ms[k + 1] * Ms[k];
      }
    }
  };

  auto processBand = [&](int band) {
    BandAcc<P>& acc = band_acc[band];
    acc.init(L);
    const int y0 = roi.y + band * kBandRows, y1 = std::min(roi.y + roi.height, y0 + kBandRows);
    std::vector<Span> spans;
    std::vector<int> cuts;
    std::vector<int> cover;
    struct Lay {
      int link;
      double M;
      bool edge;
      BoundaryDistance bd;
    };
    std::vector<Lay> stack;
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
        double lo, hi;
        rowSpan(S, y, 0.5 * ramp + 1e-7, lo, hi);
        Span sp{j, std::max(int(std::ceil(lo)), roi.x), std::min(int(std::floor(hi)), roi.x + roi.width - 1), 1, 0};
        if (sp.o0 > sp.o1) continue;
        rowSpan(S, y, -0.5 * ramp - 1e-7, lo, hi);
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
      std::sort(cuts.begin(), cuts.end());
      cuts.erase(std::unique(cuts.begin(), cuts.end()), cuts.end());
      for (size_t c = 0; c + 1 < cuts.size(); ++c) {
        const int x0 = cuts[c], x1 = cuts[c + 1];
        if (x0 < roi.x || x1 > roi.x + roi.width || x0 >= x1) continue;
        cover.clear();
        for (size_t k = 0; k < spans.size(); ++k)
          if (spans[k].o0 <= x0 && x1 - 1 <= spans[k].o1) cover.push_back(static_cast<int>(k));
        if (cover.empty()) {
          for (int x = x0; x < x1; ++x) {
            const double r = Irow[x] - (Brow ? Brow[x] : 0.0);
            acc.E += 0.5 * r * r;
          }
          acc.pixels += x1 - x0;
          continue;
        }
        std::sort(cover.begin(), cover.end(),
                  [&](int a, int b) { return links[spans[a].link].rank < links[spans[b].link].rank; });
        // Fast path: the most visible covering link is fully inside here, so
        // every pixel sees it alone (M = 1): region term only.
        const Span& top = spans[cover[0]];
        if (cfg.windows && top.i0 <= x0 && x1 - 1 <= top.i1) {
          const LinkSetup& S = links[top.link];
          if (fastSegment(S, Irow, y, x0, x1, want_jacobian, acc)) {
            segmentStats(cover, spans, y, x0, x1, acc);
            continue;
          }
        }
        for (int x = x0; x < x1; ++x) {
          const Eigen::Vector2d w(x, y);
          const double Iv = Irow[x];
          const double B = Brow ? Brow[x] : 0.0;
          // Windows of every covering link at this pixel, most visible first.
          stack.clear();
          for (int k : cover) {
            const Span& sp = spans[k];
            Lay ly{sp.link, 1.0, false, {}};
            if (!(sp.i0 <= x && x <= sp.i1)) {
              ly.bd = signedDistance(links[sp.link].W->poly, w, links[sp.link].orientation);
              ly.M = std::clamp(0.5 + ly.bd.d / ramp, 0.0, 1.0);
              ly.edge = ly.M > 0 && ly.M < 1;
              if (ly.M <= 0) continue;
            }
            stack.push_back(ly);
          }
          if (stack.empty()) {
            const double r = Iv - B;
            acc.E += 0.5 * r * r;
            acc.pixels++;
            continue;
          }
          for (size_t k = 0; k < stack.size(); ++k) {
            acc.seg.area[stack[k].link] += stack[k].M;
            if (cfg.windows && k + 1 < stack.size())
              acc.seg.occluders[stack[k + 1].link][stack[k].link] += stack[k + 1].M * stack[k].M;
          }
          if (!cfg.windows) {
            for (const Lay& ly : stack) {
              float T;
              if (!regionPsi(links[ly.link], w, want_jacobian, T, psi[0])) continue;
              const double r = ly.M * (Iv - T);
              const double wt = huberWeight(r, cfg.huber_k);
              acc.E += 0.5 * wt * r * r;
              acc.pixels++;
              acc.seg.visible[ly.link] += ly.M;
              acc.seg.sum_ii += Iv * Iv;
              acc.seg.sum_cc += double(T) * T;
              acc.seg.sum_ic += Iv * T;
              acc.seg.modelled_pixels++;
              if (want_jacobian) {
                Vec q = ly.M * psi[0];
                acc.C[ly.link].template selfadjointView<Eigen::Upper>().rankUpdate(q, wt);
                acc.beta[ly.link].noalias() += wt * r * q;
              }
            }
            continue;
          }
          // Visible layers: down to the first opaque one.
          int m = 0;
          bool modelled = true;
          for (const Lay& ly : stack) {
            if (m == 8) break;
            if (!regionPsi(links[ly.link], w, want_jacobian, Tv[m], psi[m])) {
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
            const double M = stack[vis_links[i]].M;
            X = M * Tv[i] + (1 - M) * X;
          }
          const double Ic = X;
          tau[0] = 1;
          for (int i = 1; i < m; ++i) tau[i] = tau[i - 1] * (1 - stack[vis_links[i - 1]].M);
          const double r = Iv - Ic;
          const double wt = huberWeight(r, cfg.huber_k);
          acc.E += 0.5 * wt * r * r;
          acc.pixels++;
          acc.seg.sum_ii += Iv * Iv;
          acc.seg.sum_cc += Ic * Ic;
          acc.seg.sum_ic += Iv * Ic;
          acc.seg.modelled_pixels++;
          for (int i = 0; i < m; ++i) acc.seg.visible[stack[vis_links[i]].link] += tau[i] * stack[vis_links[i]].M;
          if (!want_jacobian) continue;
          for (int i = 0; i < m; ++i) {
            const Lay& ly = stack[vis_links[i]];
            psi[i] *= tau[i] * ly.M;
            if (ly.edge && cfg.boundary_term) {
              boundaryPsi(links[ly.link], ly.bd, psib);
              psi[i] -= (tau[i] * (Tv[i] - below[i]) / ramp) * psib;
            }
          }
          for (int i = 0; i < m; ++i) {
            const int a = stack[vis_links[i]].link;
            acc.C[a].template selfadjointView<Eigen::Upper>().rankUpdate(psi[i], wt);
            acc.beta[a].noalias() += (wt * r) * psi[i];
            for (int k = i + 1; k < m; ++k) {
              const int b = stack[vis_links[k]].link;
              if (a < b) acc.crossBlock(a, b, L).noalias() += wt * psi[i] * psi[k].transpose();
              else acc.crossBlock(b, a, L).noalias() += wt * psi[k] * psi[i].transpose();
            }
          }
        }
      }
    }
  };

  if (threads <= 1 || nbands < 2) {
    for (int b = 0; b < nbands; ++b) processBand(b);
  } else {
    std::atomic<int> next{0};
    auto worker = [&] {
      for (int b = next++; b < nbands; b = next++) processBand(b);
    };
    std::vector<std::thread> pool;
    for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
    worker();
    for (auto& t : pool) t.join();
  }

  // Merge bands in order (deterministic), then assemble H and b once.
  PassOutput out;
  out.ne.reset(n);
  out.seg.area.assign(L, 0);
  out.seg.visible.assign(L, 0);
  out.seg.occluders.assign(L, {});
  std::vector<Mat> C(L, Mat::Zero());
  std::vector<Vec> beta(L, Vec::Zero());
  std::map<std::pair<int, int>, Mat> cross;
  for (int b = 0; b < nbands; ++b) {
    const BandAcc<P>& acc = band_acc[b];
    out.ne.E += acc.E;
    out.ne.pixels += acc.pixels;
    for (int j = 0; j < L; ++j) {
      out.seg.area[j] += acc.seg.area[j];
      out.seg.visible[j] += acc.seg.visible[j];
      for (const auto& [k, v] : acc.seg.occluders[j]) out.seg.occluders[j][k] += v;
      if (want_jacobian) {
        C[j] += acc.C[j];
        beta[j] += acc.beta[j];
      }
    }
    out.seg.sum_ii += acc.seg.sum_ii;
    out.seg.sum_cc += acc.seg.sum_cc;
    out.seg.sum_ic += acc.seg.sum_ic;
    out.seg.modelled_pixels += acc.seg.modelled_pixels;
    if (want_jacobian)
      for (size_t k = 0; k < acc.cross.size(); ++k) {
        auto it = cross.find(acc.cross_pairs[k]);
        if (it == cross.end()) cross.emplace(acc.cross_pairs[k], acc.cross[k]);
        else it->second += acc.cross[k];
      }
  }
  if (want_jacobian) {
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, n);
    for (int j = 0; j < L; ++j) {
      const LinkSetup& S = links[j];
      if (!S.usable || S.dofs.empty()) continue;
      const Mat Cj = C[j].template selfadjointView<Eigen::Upper>();
      Eigen::MatrixXd h = S.Phi.transpose() * Cj * S.Phi;
      Eigen::VectorXd g = S.Phi.transpose() * beta[j];
      for (size_t a = 0; a < S.dofs.size(); ++a) {
        out.ne.b[S.dofs[a]] += g[a];
        for (size_t c = 0; c < S.dofs.size(); ++c) H(S.dofs[a], S.dofs[c]) += h(a, c);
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
