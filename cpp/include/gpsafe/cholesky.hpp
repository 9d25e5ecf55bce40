// A lower Cholesky factor L (A = L L^T) kept up to date as rows/columns of A are appended
// or removed, each in O(n^2), so a GP can learn online without refactoring.
//
// Storage has spare capacity (doubled when full) so appends do not reallocate each time.
#pragma once

#include <Eigen/Dense>
#include <stdexcept>
#include <vector>

namespace gpsafe {

// Raised when a matrix is not positive definite even after the jitter policy is exhausted.
class NotPositiveDefinite : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class IncrementalCholesky {
 public:
  int size() const { return n_; }
  // The active factor (n x n, lower triangle meaningful).
  Eigen::Block<const Eigen::MatrixXd> L() const { return buf_.topLeftCorner(n_, n_); }

  // Factor A from scratch. Returns false (factor left empty) if A is not numerically PD.
  bool factor(const Eigen::Ref<const Eigen::MatrixXd>& A);
  // Append a row/column: cross = A[new, 0:n], diag = A[new, new]. Returns false, leaving the
  // factor unchanged, when the new pivot would be <= min_pivot (matrix not numerically PD).
  bool append(const Eigen::Ref<const Eigen::VectorXd>& cross, double diag, double min_pivot);
  // Remove row/column i: the factor of A with row and column i deleted (a rank-1 update).
  void remove(int i);
  void clear() {
    n_ = 0;
    col_end_.clear();
  }
  // Storage for at least n rows/columns (kept across factor/append/remove), so appends up to n
  // never reallocate.
  void reserve(int n);
  int capacity() const { return static_cast<int>(buf_.rows()); }

  // In-place solves with L and L^T on a vector or a block of columns.
  template <typename Derived>
  void solve_lower_in_place(Eigen::MatrixBase<Derived>& b) const {
    L().triangularView<Eigen::Lower>().solveInPlace(b);
  }
  template <typename Derived>
  void solve_upper_in_place(Eigen::MatrixBase<Derived>& b) const {
    L().transpose().triangularView<Eigen::Upper>().solveInPlace(b);
  }
  // Solve L X = B in place for a few right-hand sides (the columns of B) in ONE pass over L:
  // the cost of a GP posterior at one point is this solve, and reading L once for all the parts
  // of a compound GP (instead of once per part, or Eigen's blocked solve, slow for few columns)
  // is what makes it cheaper. Same arithmetic as a column-oriented forward substitution, except
  // that updates which are exactly zero are skipped: rows below a column's envelope (its last
  // nonzero entry: kernel values of far-apart points underflow to exact zeros, and a factor keeps
  // the envelope of its matrix) and blocks whose solved unknowns are all exactly zero (right-hand
  // sides that are zero on a leading stretch). The result is the same to the bit.
  void solve_lower_columns(Eigen::Ref<Eigen::MatrixXd> B) const;
  // One past the last row with a nonzero entry in column c of L (c < size()).
  int column_end(int c) const { return col_end_[static_cast<size_t>(c)]; }
  double log_det() const { return 2.0 * L().diagonal().array().log().sum(); }

 private:
  void refresh_envelope();  // col_end_ from the active factor, O(n^2)

  Eigen::MatrixXd buf_;
  std::vector<int> col_end_;  // envelope of L: column_end(c) for every active column
  int n_ = 0;
};

}  // namespace gpsafe
