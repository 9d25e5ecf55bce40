#include "gpsafe/cholesky.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace gpsafe {

void IncrementalCholesky::reserve(int n) {
  if (n <= buf_.rows()) return;
  const int cap = std::max<int>(n, std::max<int>(16, 2 * static_cast<int>(buf_.rows())));
  Eigen::MatrixXd bigger(cap, cap);
  bigger.topLeftCorner(n_, n_) = buf_.topLeftCorner(n_, n_);
  buf_.swap(bigger);
}

bool IncrementalCholesky::factor(const Eigen::Ref<const Eigen::MatrixXd>& A) {
  const int n = static_cast<int>(A.rows());
  n_ = 0;
  reserve(n);
  auto block = buf_.topLeftCorner(n, n);
  block = A;
  Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(block);  // factors in place
  if (llt.info() != Eigen::Success) return false;
  const auto d = block.diagonal();
  if (!d.allFinite() || (d.array() <= 0.0).any()) return false;
  n_ = n;
  return true;
}

bool IncrementalCholesky::append(const Eigen::Ref<const Eigen::VectorXd>& cross, double diag, double min_pivot) {
  reserve(n_ + 1);
  Eigen::VectorXd l = cross;
  solve_lower_in_place(l);
  const double pivot2 = diag - l.squaredNorm();
  if (!(pivot2 > min_pivot) || !l.allFinite()) return false;
  buf_.row(n_).head(n_) = l.transpose();
  buf_(n_, n_) = std::sqrt(pivot2);
  ++n_;
  return true;
}

void IncrementalCholesky::remove(int i) {
  if (i < 0 || i >= n_) throw std::out_of_range("IncrementalCholesky::remove: index out of range");
  const int t = n_ - i - 1;  // size of the trailing block
  // The trailing block L33 absorbs the removed column l32: L33' L33'^T = L33 L33^T + l32 l32^T
  // (a rank-1 update by Givens-like rotations). Each updated column kk is written one column to
  // the left and one row up, which also closes the gap left by row/column i in one pass.
  Eigen::VectorXd x = buf_.col(i).segment(i + 1, t);
  for (int k = 0; k < t; ++k) {
    const int kk = i + 1 + k;
    const double lkk = buf_(kk, kk);
    const double r = std::hypot(lkk, x[k]);
    const double c = r / lkk, s = x[k] / lkk;
    buf_(kk - 1, kk - 1) = r;
    const int rest = t - k - 1;
    if (rest > 0) {
      auto src = buf_.col(kk).segment(kk + 1, rest);
      auto dst = buf_.col(kk - 1).segment(kk, rest);
      auto xr = x.segment(k + 1, rest);
      dst = (src + s * xr) / c;
      xr = c * xr - s * dst;
    }
  }
  // Rows below i move up by one in the columns left of i.
  for (int c = 0; c < i && t > 0; ++c) {
    double* col = buf_.col(c).data();
    std::memmove(col + i, col + i + 1, sizeof(double) * t);
  }
  --n_;
}
}  // namespace gpsafe
