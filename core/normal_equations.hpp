// The small linear system the passes accumulate into (style.md 9): H = J^T W J,
// b = J^T W r, E = 1/2 r^T W r, never storing J in the fast path. Reset, add,
// merge (per-thread accumulators are merged in a fixed order).
#pragma once

#include <Eigen/Core>

namespace digiteyes {

struct NormalEquations {
  Eigen::MatrixXd H;
  Eigen::VectorXd b;
  double E = 0;
  long pixels = 0;

  void reset(int n) {
    H.setZero(n, n);
    b.setZero(n);
    E = 0;
    pixels = 0;
  }
  // One residual row: r with Jacobian row J (dr/dq) and weight w.
  template <typename Row>
  void add(const Row& J_in, double r, double w = 1.0) {
    const Eigen::VectorXd J = J_in.transpose();  // evaluate expressions once
    H.selfadjointView<Eigen::Upper>().rankUpdate(J, w);
    b.noalias() += (w * r) * J;
    E += 0.5 * w * r * r;
    ++pixels;
  }
  void addResidualOnly(double r, double w = 1.0) {
    E += 0.5 * w * r * r;
    ++pixels;
  }
  void merge(const NormalEquations& o) {
    H += o.H;
    b += o.b;
    E += o.E;
    pixels += o.pixels;
  }
  // H is accumulated in its upper triangle; mirror it before solving.
  Eigen::MatrixXd fullH() const {
    Eigen::MatrixXd F = H.selfadjointView<Eigen::Upper>();
    return F;
  }
};

}  // namespace digiteyes
