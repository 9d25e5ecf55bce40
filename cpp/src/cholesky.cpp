#include "gpsafe/cholesky.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>

namespace gpsafe {

namespace {

// Forward substitution L X = B for P right-hand sides (column-major, leading dimension ldb),
// W columns of L at a time: the W unknowns of a block are solved, then every row below is
// updated for all P right-hand sides from one read of the W columns of L. Rows at or past
// end[c] are zero in column c, so a block's updates stop at the largest end of its columns, and
// a block whose unknowns are all exactly zero changes nothing (L is finite) and is skipped.
//
// Exactly zero work is skipped without changing a single result: the blocks before the first
// row where some right-hand side is nonzero (their unknowns are zeros, and so is every update
// they would make), a division whose numerator is zero (0 / l = 0 with the numerator's sign, as
// the division gives) and an in-block update by a zero unknown. Only the sign of a zero entry of
// X may differ from a solve that performs those operations (b - l * (-0) turns -0 into +0);
// callers use X in sums and products, where a zero's sign cannot change a nonzero result. The
// P right-hand sides are interleaved inside a block (their dependency chains through the
// divisions are independent, so they overlap) with the same operations per right-hand side.
template <int P, int W>
void forward_substitution(const double* L, Eigen::Index ld, int n, const int* end, double* B, Eigen::Index ldb) {
  double* b[P];
  for (int p = 0; p < P; ++p) b[p] = B + p * ldb;
  int first = n;  // the first row where some right-hand side is nonzero
  for (int p = 0; p < P; ++p)
    for (int i = 0; i < first; ++i)
      if (b[p][i] != 0.0) {
        first = i;
        break;
      }
  int c = first / W * W;
  for (; c + W <= n; c += W) {
    const double* l[W];
    for (int k = 0; k < W; ++k) l[k] = L + (c + k) * ld;
    double x[P][W];
    bool any = false;
    for (int k = 0; k < W; ++k) {
      const double d = l[k][c + k];
      for (int p = 0; p < P; ++p) {
        const double r = b[p][c + k];
        const double v = r != 0.0 ? r / d : r;
        b[p][c + k] = v;
        x[p][k] = v;
        any = any || v != 0.0;
      }
      for (int p = 0; p < P; ++p) {
        const double v = x[p][k];
        if (v == 0.0) continue;
        for (int i = c + k + 1; i < c + W; ++i) b[p][i] -= l[k][i] * v;
      }
    }
    if (!any) continue;
    int stop = c + W;
    for (int k = 0; k < W; ++k) stop = std::max(stop, end[c + k]);
      // the right-hand sides never overlap L or each other: no loop-carried dependence (vectorise)
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC ivdep
#endif
    for (int i = c + W; i < stop; ++i) {
      double li[W];
      for (int k = 0; k < W; ++k) li[k] = l[k][i];
      for (int p = 0; p < P; ++p) {
        double acc = 0.0;
        for (int k = 0; k < W; ++k) acc += li[k] * x[p][k];
        b[p][i] -= acc;
      }
    }
  }
  for (; c < n; ++c) {
    const double* l0 = L + c * ld;
    for (int p = 0; p < P; ++p) {
      if (b[p][c] == 0.0) continue;
      const double v = b[p][c] / l0[c];
      b[p][c] = v;
      for (int i = c + 1; i < end[c]; ++i) b[p][i] -= l0[i] * v;
    }
  }
}

}  // namespace

void IncrementalCholesky::solve_lower_columns(Eigen::Ref<Eigen::MatrixXd> B) const {
  if (B.rows() != n_)
    throw std::invalid_argument("IncrementalCholesky::solve_lower_columns: B has the wrong row count");
  const double* L = buf_.data();
  const int* end = col_end_.data();
  const Eigen::Index ld = buf_.rows(), ldb = B.outerStride();
  constexpr int W = 8;
  Eigen::Index p = 0;
  // groups of up to 4 right-hand sides per pass (beyond that the accumulators spill)
  for (; p + 4 <= B.cols(); p += 4) forward_substitution<4, W>(L, ld, n_, end, B.data() + p * ldb, ldb);
  switch (B.cols() - p) {
    case 3:
      forward_substitution<3, W>(L, ld, n_, end, B.data() + p * ldb, ldb);
      break;
    case 2:
      forward_substitution<2, W>(L, ld, n_, end, B.data() + p * ldb, ldb);
      break;
    case 1:
      forward_substitution<1, W>(L, ld, n_, end, B.data() + p * ldb, ldb);
      break;
    default:
      break;
  }
}

void IncrementalCholesky::refresh_envelope() {
  col_end_.assign(static_cast<size_t>(n_), 0);
  for (int c = 0; c < n_; ++c) {
    const double* col = buf_.col(c).data();
    int e = n_;
    while (e > c + 1 && col[e - 1] == 0.0) --e;  // the diagonal (> 0) always counts
    col_end_[static_cast<size_t>(c)] = e;
  }
}

void IncrementalCholesky::reserve(int n) {
  if (n <= buf_.rows()) return;
  const int cap = std::max<int>(n, std::max<int>(16, 2 * static_cast<int>(buf_.rows())));
  Eigen::MatrixXd bigger(cap, cap);
  bigger.topLeftCorner(n_, n_) = buf_.topLeftCorner(n_, n_);
  buf_.swap(bigger);
}

bool IncrementalCholesky::factor(const Eigen::Ref<const Eigen::MatrixXd>& A) {
  const int n = static_cast<int>(A.rows());
  clear();
  reserve(n);
  auto block = buf_.topLeftCorner(n, n);
  block = A;
  Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>> llt(block);  // factors in place
  if (llt.info() != Eigen::Success) return false;
  const auto d = block.diagonal();
  if (!d.allFinite() || (d.array() <= 0.0).any()) return false;
  n_ = n;
  refresh_envelope();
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
  for (int c = 0; c < n_; ++c)
    if (l[c] != 0.0) col_end_[static_cast<size_t>(c)] = n_ + 1;
  col_end_.push_back(n_ + 1);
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
  refresh_envelope();  // the update fills the trailing block; O(n^2) like the update itself
}
}  // namespace gpsafe
