// The list-priority reference pass (see pass.hpp). Plain, not fast.
#include <algorithm>
#include <cmath>

#include "core/pass.hpp"

namespace digiteyes {

double normalisedCorrelation(double ii, double tt, double it, double n) {
  constexpr double kMinEnergyPerPixel = 1e-4;  // LoG units squared
  const double floor = kMinEnergyPerPixel * std::max(n, 1.0);
  if (ii <= floor || tt <= floor) return 0;
  return it / std::sqrt(ii * tt);
}

double Segmentation::confidence() const {
  return normalisedCorrelation(sum_ii, sum_cc, sum_ic, static_cast<double>(modelled_pixels));
}

double Segmentation::linkConfidence(int j, double min_visible_px) const {
  if (j < 0 || static_cast<size_t>(j) >= link_ii.size() || static_cast<size_t>(j) >= visible.size()) return 0;
  if (visible[j] < min_visible_px) return 0;
  return normalisedCorrelation(link_ii[j], link_tt[j], link_it[j], visible[j]);
}

namespace {

struct Layer {
  int link = -1;
  float M = 0;
};

// Window value and its derivative at pixel w for warp W.
struct WindowSample {
  double M = 0;
  Eigen::RowVectorXd dM;  // dM/dq (zero unless on the ramp)
};

WindowSample window(const LinkWarp& W, const Eigen::Vector2d& w, double ramp, bool deriv, int n) {
  WindowSample s;
  BoundaryDistance bd = signedDistance(W.poly, w);
  s.M = std::clamp(0.5 + bd.d / ramp, 0.0, 1.0);
  if (deriv) {
    s.dM.setZero(n);
    if (s.M > 0 && s.M < 1) {
      const int a = bd.edge, b = (bd.edge + 1) % static_cast<int>(W.poly.size());
      // df/dq at the edge's two vertices, interpolated along it.
      Matrix2X Va, Vb;
      W.dfdq(W.poly_uv[a], Va);
      W.dfdq(W.poly_uv[b], Vb);
      Matrix2X V = (1 - bd.t) * Va + bd.t * Vb;
      s.dM = (bd.normal.transpose() * V) / ramp;
    }
  }
  return s;
}

// Template value at pixel w and dT/dq at fixed w.
bool templateAt(const LinkWarp& W, const LinkTemplate& T, const Eigen::Vector2d& w, bool deriv,
                float& value, Eigen::RowVectorXd* dT) {
  Eigen::Vector2d s = W.toTemplate(w);
  Eigen::Vector2d gs;
  if (!T.sample(s, value, deriv ? &gs : nullptr)) return false;
  if (deriv) {
    // d T(f^-1(q, w)) / dq = -grad_s T^T (df/ds)^-1 df/dq(s)
    Eigen::Vector2d gw = W.dfds(s).transpose().inverse() * gs;
    Matrix2X F;
    W.dfdq(s, F);
    *dT = -(gw.transpose() * F);
  }
  return true;
}

double huberWeight(double r, double k) {
  if (k <= 0) return 1.0;
  double a = std::abs(r);
  return a <= k ? 1.0 : k / a;
}

}  // namespace

PassOutput referencePass(const PassInput& in, const PassConfig& cfg, bool want_jacobian,
                         cv::Mat* composite, cv::Mat* labels) {
  const int n = in.num_dofs;
  const auto& warps = *in.warps;
  const size_t L = warps.size();
  const cv::Rect roi = in.roi & cv::Rect(0, 0, in.image->cols, in.image->rows);
  PassOutput out;
  out.ne.reset(n);
  out.seg.area.assign(L, 0);
  out.seg.visible.assign(L, 0);
  out.seg.link_ii.assign(L, 0);
  out.seg.link_tt.assign(L, 0);
  out.seg.link_it.assign(L, 0);
  out.seg.occluders.assign(L, {});
  if (composite) composite->create(roi.size(), CV_32F);
  if (labels) labels->create(roi.size(), CV_16S);
  auto usable = [&](int j) {
    return j >= 0 && j < static_cast<int>(L) && warps[j].valid && in.tpl[j] != nullptr;
  };

  // Stage 1: list-priority painting, least visible first; the last write is
  // on top. Each pixel keeps its stack of windows (top last); with soft edges a
  // pixel can see through the ramp of one template into the next.
  std::vector<std::vector<Layer>> stack(roi.area());
  for (int idx = static_cast<int>(in.order.size()) - 1; idx >= 0; --idx) {
    const int j = in.order[idx];
    if (!usable(j)) continue;
    cv::Rect box = warps[j].bbox & roi;
    for (int y = box.y; y < box.y + box.height; ++y)
      for (int x = box.x; x < box.x + box.width; ++x) {
        double M = window(warps[j], Eigen::Vector2d(x, y), cfg.ramp_px, false, n).M;
        if (M <= 0) continue;
        const int p = (y - roi.y) * roi.width + (x - roi.x);
        out.seg.area[j] += M;
        if (cfg.windows && !stack[p].empty()) out.seg.occluders[stack[p].back().link][j] += stack[p].back().M * M;
        stack[p].push_back({j, float(M)});
      }
  }

  // Stage 2: residual and region term at every pixel of the roi. The
  // composite is the painter's nesting of Eq. 11 over the pixel's stack:
  // X_i = M_i T_i + (1 - M_i) X_{i+1}, X_{n+1} = I_b, Ic = X_1.
  struct Row {
    double r, w;
    Eigen::RowVectorXd J;
    std::vector<int> links;       // visible layers, top first
    std::vector<double> tau;      // transmittance above each layer
    std::vector<double> T, below; // template value and X_{i+1} per layer
  };
  std::vector<Row> rows;
  std::vector<int> row_of(roi.area(), -1);
  const cv::Mat& I = *in.image;
  for (int y = roi.y; y < roi.y + roi.height; ++y) {
    const float* Irow = I.ptr<float>(y);
    const float* Brow = in.background && !in.background->empty() ? in.background->ptr<float>(y) : nullptr;
    for (int x = roi.x; x < roi.x + roi.width; ++x) {
      const int p = (y - roi.y) * roi.width + (x - roi.x);
      const Eigen::Vector2d w(x, y);
      const double Iv = Irow[x];
      const double B = Brow ? Brow[x] : 0.0;
      const auto& st = stack[p];
      if (labels) labels->at<short>(y - roi.y, x - roi.x) = short(st.empty() ? -1 : st.back().link);
      if (st.empty()) {
        out.ne.addResidualOnly(Iv - B);
        if (composite) composite->at<float>(y - roi.y, x - roi.x) = float(B);
        continue;
      }
      if (!cfg.windows) {
        // Every template compared over its whole window, no layering.
        double c_sum = 0;
        for (const Layer& ly : st) {
          float T;
          Eigen::RowVectorXd dT;
          if (!templateAt(warps[ly.link], *in.tpl[ly.link], w, want_jacobian, T, &dT)) continue;
          double r = ly.M * (Iv - T);
          double wt = huberWeight(r, cfg.huber_k);
          if (want_jacobian) out.ne.add(Eigen::RowVectorXd(-double(ly.M) * dT), r, wt);
          else out.ne.addResidualOnly(r, wt);
          out.seg.visible[ly.link] += ly.M;
          out.seg.sum_ii += Iv * Iv;
          out.seg.sum_cc += double(T) * T;
          out.seg.sum_ic += Iv * T;
          out.seg.modelled_pixels++;
          out.seg.link_ii[ly.link] += ly.M * Iv * Iv;
          out.seg.link_tt[ly.link] += ly.M * double(T) * T;
          out.seg.link_it[ly.link] += ly.M * Iv * T;
          c_sum += T;
        }
        if (composite) composite->at<float>(y - roi.y, x - roi.x) = float(c_sum / st.size());
        continue;
      }
      Row row;
      row.J = Eigen::RowVectorXd::Zero(n);
      std::vector<double> Ms;
      std::vector<Eigen::RowVectorXd> dTs;
      bool modelled = true;
      // Visible layers: from the top down to the first opaque one.
      for (int i = static_cast<int>(st.size()) - 1; i >= 0; --i) {
        float T = 0;
        Eigen::RowVectorXd dT;
        if (!templateAt(warps[st[i].link], *in.tpl[st[i].link], w, want_jacobian, T, &dT)) {
          modelled = false;  // off the template grid: the pixel is not modelled
          break;
        }
        row.links.push_back(st[i].link);
        row.T.push_back(T);
        Ms.push_back(st[i].M);
        dTs.push_back(dT);
        if (st[i].M >= 1) break;
      }
      if (!modelled) {
        if (composite) composite->at<float>(y - roi.y, x - roi.x) = float(Iv);
        continue;
      }
      const int m = static_cast<int>(row.links.size());
      row.below.assign(m, B);
      double X = B;
      for (int i = m - 1; i >= 0; --i) {
        row.below[i] = X;
        X = Ms[i] * row.T[i] + (1 - Ms[i]) * X;
      }
      const double Ic = X;
      row.tau.assign(m, 1.0);
      for (int i = 1; i < m; ++i) row.tau[i] = row.tau[i - 1] * (1 - Ms[i - 1]);
      for (int i = 0; i < m; ++i) {
        const double wv = row.tau[i] * Ms[i];
        out.seg.visible[row.links[i]] += wv;
        out.seg.link_ii[row.links[i]] += wv * Iv * Iv;
        out.seg.link_tt[row.links[i]] += wv * row.T[i] * row.T[i];
        out.seg.link_it[row.links[i]] += wv * Iv * row.T[i];
        if (want_jacobian) row.J -= row.tau[i] * Ms[i] * dTs[i];  // region term (Eq. 16)
      }
      row.r = Iv - Ic;
      row.w = huberWeight(row.r, cfg.huber_k);
      out.seg.sum_ii += Iv * Iv;
      out.seg.sum_cc += Ic * Ic;
      out.seg.sum_ic += Iv * Ic;
      out.seg.modelled_pixels++;
      if (composite) composite->at<float>(y - roi.y, x - roi.x) = float(Ic);
      row_of[p] = static_cast<int>(rows.size());
      rows.push_back(std::move(row));
    }
  }

  // Stage 3: scan each template's discretised boundary (its window ramp); at
  // each visible boundary pixel add the occlusion-boundary term (Eq. 18),
  // [I_below - I_j] dM_j/dq: the image changes as the boundary of j covers or
  // reveals the template (or background) below it.
  if (want_jacobian && cfg.windows && cfg.boundary_term) {
    for (size_t jj = 0; jj < L; ++jj) {
      const int j = static_cast<int>(jj);
      if (!usable(j)) continue;
      cv::Rect box = warps[j].bbox & roi;
      for (int y = box.y; y < box.y + box.height; ++y)
        for (int x = box.x; x < box.x + box.width; ++x) {
          const int p = (y - roi.y) * roi.width + (x - roi.x);
          if (row_of[p] < 0) continue;
          Row& row = rows[row_of[p]];
          auto it = std::find(row.links.begin(), row.links.end(), j);
          if (it == row.links.end()) continue;  // hidden here: no effect
          const int i = static_cast<int>(it - row.links.begin());
          WindowSample ws = window(warps[j], Eigen::Vector2d(x, y), cfg.ramp_px, true, n);
          if (ws.M <= 0 || ws.M >= 1) continue;
          row.J -= row.tau[i] * (row.T[i] - row.below[i]) * ws.dM;
        }
    }
  }
  for (const auto& row : rows) {
    if (want_jacobian) out.ne.add(row.J, row.r, row.w);
    else out.ne.addResidualOnly(row.r, row.w);
  }
  return out;
}

namespace {
bool sameWarp(const LinkWarp& a, const LinkWarp& b) {
  return a.valid == b.valid && a.mode == b.mode && a.bbox == b.bbox && a.H_inv == b.H_inv && a.A == b.A &&
         a.poly == b.poly;
}
}  // namespace

cv::Rect changedRegion(const PassInput& a, const PassInput& b) {
  const auto& wa = *a.warps;
  const auto& wb = *b.warps;
  const size_t L = std::max(wa.size(), wb.size());
  // Rank in each order of the links that composite (-1: not drawn).
  auto ranks = [&](const PassInput& in) {
    std::vector<int> r(L, -1);
    for (size_t k = 0; k < in.order.size(); ++k) {
      const int j = in.order[k];
      if (j >= 0 && size_t(j) < in.warps->size() && size_t(j) < in.tpl.size() && (*in.warps)[j].valid && in.tpl[j])
        r[j] = static_cast<int>(k);
    }
    return r;
  };
  const std::vector<int> ra = ranks(a), rb = ranks(b);
  cv::Rect region;
  auto add = [&](const cv::Rect& r) { region |= r; };  // |= skips empty rectangles
  std::vector<char> same(L, 0);
  for (size_t j = 0; j < L; ++j) {
    const bool da = ra[j] >= 0, db = rb[j] >= 0;
    if (!da && !db) {
      same[j] = 1;
      continue;
    }
    if (da && db && a.tpl[j] == b.tpl[j] && sameWarp(wa[j], wb[j])) {
      same[j] = 1;
      continue;
    }
    if (da) add(wa[j].bbox);
    if (db) add(wb[j].bbox);
  }
  for (size_t i = 0; i < L; ++i)
    for (size_t k = i + 1; k < L; ++k)
      if (same[i] && same[k] && ra[i] >= 0 && ra[k] >= 0 && (ra[i] < ra[k]) != (rb[i] < rb[k]))
        add(wa[i].bbox & wa[k].bbox);
  return region;
}

}  // namespace digiteyes
