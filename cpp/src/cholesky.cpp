#include "gpsafe/cholesky.hpp"

#include <algorithm>
#include <cmath>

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
  // The trailing block L33 must absorb the removed column l32: L33' L33'^T = L33 L33^T + l32 l32^T.
  Eigen::VectorXd x = buf_.col(i).segment(i + 1, t);
  for (int k = 0; k < t; ++k) {
    const int kk = i + 1 + k;
    const double lkk = buf_(kk, kk);
    const double r = std::hypot(lkk, x[k]);
    const double c = r / lkk, s = x[k] / lkk;
    buf_(kk, kk) = r;
    const int rest = t - k - 1;
    if (rest > 0) {
      auto col = buf_.col(kk).segment(kk + 1, rest);
      auto xr = x.segment(k + 1, rest);
      col = (col + s * xr) / c;
      xr = c * xr - s * col;
    }
  }
  // Shift rows below i up by one in columns < i, and the trailing block up-left by one.
  for (int c = 0; c < i; ++c)
    for (int r = i; r < n_ - 1; ++r) buf_(r, c) = buf_(r + 1, c);
  for (int c = i; c < n_ - 1; ++c)
    for (int r = c; r < n_ - 1; ++r) buf_(r, c) = buf_(r + 1, c + 1);
  --n_;
}

}  // namespace gpsafe
