#include <doctest/doctest.h>

#include <random>
#include <vector>

#include "gpsafe/cholesky.hpp"
#include "test_util.hpp"

using gpsafe::IncrementalCholesky;

namespace {

Eigen::MatrixXd random_spd(int n, unsigned seed) {
  const Eigen::MatrixXd A = gpsafe_test::random_matrix(n, n, seed);
  return A * A.transpose() + n * Eigen::MatrixXd::Identity(n, n);
}

Eigen::MatrixXd lower(const IncrementalCholesky& c) { return c.L().triangularView<Eigen::Lower>(); }

Eigen::MatrixXd scratch_factor(const Eigen::MatrixXd& A) { return A.llt().matrixL(); }

Eigen::MatrixXd submatrix(const Eigen::MatrixXd& A, const std::vector<int>& idx) {
  Eigen::MatrixXd S(idx.size(), idx.size());
  for (size_t i = 0; i < idx.size(); ++i)
    for (size_t j = 0; j < idx.size(); ++j) S(i, j) = A(idx[i], idx[j]);
  return S;
}

}  // namespace

TEST_CASE("appending rows one by one reproduces the from-scratch factor") {
  const int n = 40;
  const Eigen::MatrixXd A = random_spd(n, 11);
  IncrementalCholesky c;
  for (int k = 0; k < n; ++k) REQUIRE(c.append(A.row(k).head(k).transpose(), A(k, k), 0.0));
  CHECK((lower(c) - scratch_factor(A)).cwiseAbs().maxCoeff() < 1e-10);
}

TEST_CASE("removing any row reproduces the factor of the reduced matrix") {
  const int n = 25;
  const Eigen::MatrixXd A = random_spd(n, 12);
  for (int i : {0, 7, n - 1}) {
    IncrementalCholesky c;
    REQUIRE(c.factor(A));
    c.remove(i);
    std::vector<int> keep;
    for (int k = 0; k < n; ++k)
      if (k != i) keep.push_back(k);
    CHECK(c.size() == n - 1);
    CHECK((lower(c) - scratch_factor(submatrix(A, keep))).cwiseAbs().maxCoeff() < 1e-10);
  }
}

TEST_CASE("a random sequence of appends and removes stays equal to a refactorisation") {
  const int pool = 60;
  const Eigen::MatrixXd A = random_spd(pool, 13);
  std::mt19937 gen(5);
  std::vector<int> active;
  std::vector<int> unused;
  for (int k = 0; k < pool; ++k) unused.push_back(k);
  IncrementalCholesky c;
  for (int step = 0; step < 300; ++step) {
    const bool add = active.size() < 3 || (!unused.empty() && gen() % 3 != 0);
    if (add) {
      const int pick = static_cast<int>(gen() % unused.size());
      const int idx = unused[pick];
      unused.erase(unused.begin() + pick);
      Eigen::VectorXd cross(active.size());
      for (size_t j = 0; j < active.size(); ++j) cross[j] = A(idx, active[j]);
      REQUIRE(c.append(cross, A(idx, idx), 0.0));
      active.push_back(idx);
    } else {
      const int pos = static_cast<int>(gen() % active.size());
      c.remove(pos);
      unused.push_back(active[pos]);
      active.erase(active.begin() + pos);
    }
    REQUIRE(c.size() == static_cast<int>(active.size()));
    if (step % 25 == 0 || step == 299)
      CHECK((lower(c) - scratch_factor(submatrix(A, active))).cwiseAbs().maxCoeff() < 1e-10);
  }
}

TEST_CASE("factor refuses a matrix that is not positive definite, append a zero pivot") {
  Eigen::MatrixXd A(2, 2);
  A << 1.0, 2.0, 2.0, 1.0;
  IncrementalCholesky c;
  CHECK_FALSE(c.factor(A));
  CHECK(c.size() == 0);
  Eigen::MatrixXd B = Eigen::MatrixXd::Identity(1, 1);
  REQUIRE(c.factor(B));
  Eigen::VectorXd cross(1);
  cross << 1.0;
  CHECK_FALSE(c.append(cross, 1.0, 1e-12));  // [[1,1],[1,1]] is singular
  CHECK(c.size() == 1);
}

TEST_CASE("the one-pass solve of a few columns equals the solve of each column, for any size") {
  // sizes around the 8-column blocks and 1..9 right-hand sides (groups of 4 and the remainders)
  for (int n : {1, 5, 8, 9, 16, 23, 64}) {
    const Eigen::MatrixXd A = random_spd(n, 100 + n);
    IncrementalCholesky c;
    REQUIRE(c.factor(A));
    // capacity larger than the factor (appends): the solve must read L with its real stride
    REQUIRE(c.append(Eigen::VectorXd::Zero(n), 1.0, 0.0));
    c.remove(n);
    for (int P = 1; P <= 9; ++P) {
      Eigen::MatrixXd B = gpsafe_test::random_matrix(n, P, 7 * n + P);
      // leading zero rows (the solve starts below them), different per column; P = 5 all zero
      for (int q = 0; q < P; ++q) B.col(q).head(std::min(n, (q * 5 + n / 3) % (n + 1))).setZero();
      if (P == 5) B.setZero();
      Eigen::MatrixXd X = B;
      c.solve_lower_columns(X);
      const Eigen::MatrixXd ref = scratch_factor(A).triangularView<Eigen::Lower>().solve(B);
      CHECK((X - ref).cwiseAbs().maxCoeff() <= 1e-12 * (1.0 + ref.cwiseAbs().maxCoeff()));
    }
  }
  IncrementalCholesky c;
  REQUIRE(c.factor(random_spd(4, 3)));
  Eigen::MatrixXd wrong(5, 2);
  CHECK_THROWS_AS(c.solve_lower_columns(wrong), std::invalid_argument);
}

namespace {

// A kernel matrix of points on a line far apart relative to the length scale: entries of far
// pairs underflow to exact zeros, so K (and its factor) has an envelope. Order shuffled in blocks
// so the envelope is ragged, not a clean band.
Eigen::MatrixXd banded_kernel(int n, double spacing) {
  std::vector<double> z(n);
  for (int i = 0; i < n; ++i) z[i] = spacing * (i + ((i / 7) % 2 ? 3 : 0));
  Eigen::MatrixXd K(n, n);
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < n; ++j) K(i, j) = std::exp(-0.5 * (z[i] - z[j]) * (z[i] - z[j])) + (i == j ? 0.25 : 0.0);
  return K;
}

std::vector<int> envelope_of(const IncrementalCholesky& c) {
  std::vector<int> e(c.size());
  const Eigen::MatrixXd L = lower(c);
  for (int col = 0; col < c.size(); ++col) {
    int end = c.size();
    while (end > col + 1 && L(end - 1, col) == 0.0) --end;
    e[col] = end;
  }
  return e;
}

std::vector<int> envelope_kept(const IncrementalCholesky& c) {
  std::vector<int> e(c.size());
  for (int col = 0; col < c.size(); ++col) e[col] = c.column_end(col);
  return e;
}

}  // namespace

TEST_CASE("the solve skips exact zeros of L's envelope and of the unknowns, to the bit") {
  const int n = 90;
  const Eigen::MatrixXd K = banded_kernel(n, 4.0);  // exp(-8 k^2): zero beyond ~10 neighbours
  IncrementalCholesky c;
  REQUIRE(c.factor(K));
  const std::vector<int> env = envelope_kept(c);
  CHECK(env == envelope_of(c));
  long work = 0;
  for (int col = 0; col < n; ++col) work += env[col] - col;
  CHECK(work < n * (n + 1) / 4);  // the envelope really is sparse (else the test checks nothing)
  for (int P = 1; P <= 6; ++P) {
    Eigen::MatrixXd B = gpsafe_test::random_matrix(n, P, 31 + P);
    for (int q = 0; q < P; ++q) B.col(q).head(q * 17).setZero();  // zero leading stretches
    if (P == 3) B.bottomRows(n - 40).setZero();                   // zero trailing stretch
    Eigen::MatrixXd X = B;
    c.solve_lower_columns(X);
    const Eigen::MatrixXd ref = lower(c).triangularView<Eigen::Lower>().solve(B);
    CHECK((X - ref).cwiseAbs().maxCoeff() <= 1e-12 * (1.0 + ref.cwiseAbs().maxCoeff()));
    // rows of a zero leading stretch stay exactly zero (those blocks are skipped)
    for (int q = 0; q < P; ++q) CHECK((X.col(q).head(q * 17).array() == 0.0).all());
  }
}

namespace {

// The blocked forward substitution of solve_lower_columns with nothing skipped: every block, every
// division, every update down to the last row (W = 8 columns per block, the same accumulation
// order per row). The solve must give exactly these numbers.
Eigen::MatrixXd blocked_solve_without_skips(const Eigen::MatrixXd& L, Eigen::MatrixXd B) {
  const int n = static_cast<int>(L.rows()), W = 8;
  for (int p = 0; p < B.cols(); ++p) {
    double* b = B.col(p).data();
    int c = 0;
    for (; c + W <= n; c += W) {
      double x[W];
      for (int k = 0; k < W; ++k) {
        x[k] = b[c + k] / L(c + k, c + k);
        b[c + k] = x[k];
        for (int i = c + k + 1; i < c + W; ++i) b[i] -= L(i, c + k) * x[k];
      }
      for (int i = c + W; i < n; ++i) {
        double acc = 0.0;
        for (int k = 0; k < W; ++k) acc += L(i, c + k) * x[k];
        b[i] -= acc;
      }
    }
    for (; c < n; ++c) {
      b[c] /= L(c, c);
      for (int i = c + 1; i < n; ++i) b[i] -= L(i, c) * b[c];
    }
  }
  return B;
}

}  // namespace

TEST_CASE("skipping zero blocks, divisions and updates changes no number of the solve") {
  // a banded factor (exact zeros outside its envelope), right-hand sides with leading zero
  // stretches of every length (also past the first blocks and all-zero), negative zeros and
  // values that underflow, 1..6 columns: equal to the unskipped blocked solve (== : a zero's sign
  // may differ, see solve_lower_columns)
  for (int n : {5, 8, 13, 90}) {
    const Eigen::MatrixXd K = banded_kernel(n, 4.0);
    IncrementalCholesky c;
    REQUIRE(c.factor(K));
    const Eigen::MatrixXd L = lower(c);
    for (int P = 1; P <= 6; ++P)
      for (int lead : {0, 1, 7, 8, 9, 17, 40, n}) {
        Eigen::MatrixXd B = gpsafe_test::random_matrix(n, P, 100 * P + lead + n);
        for (int q = 0; q < P; ++q) B.col(q).head(std::min(n, lead + 3 * q)).setZero();
        for (int i = 0; i < n; i += 5) B(i, P - 1) = i % 2 ? -0.0 : 1e-300 * B(i, P - 1);
        Eigen::MatrixXd X = B;
        c.solve_lower_columns(X);
        const Eigen::MatrixXd ref = blocked_solve_without_skips(L, B);
        INFO("n = " << n << ", P = " << P << ", leading zeros " << lead);
        CHECK((X.array() == ref.array()).all());
      }
  }
}

TEST_CASE("the envelope follows appends, removals and refactors") {
  const int n = 60;
  const Eigen::MatrixXd K = banded_kernel(n, 3.0);
  IncrementalCholesky c;
  for (int k = 0; k < n; ++k) {
    REQUIRE(c.append(K.row(k).head(k).transpose(), K(k, k), 0.0));
    REQUIRE(envelope_kept(c) == envelope_of(c));
  }
  for (int i : {0, 17, 30, -1, 5}) {
    c.remove(i < 0 ? c.size() - 1 : i);
    REQUIRE(envelope_kept(c) == envelope_of(c));
    Eigen::VectorXd b = gpsafe_test::random_matrix(c.size(), 1, 7 + i);
    Eigen::VectorXd x = b;
    c.solve_lower_columns(x);
    const Eigen::VectorXd ref = lower(c).triangularView<Eigen::Lower>().solve(b);
    CHECK((x - ref).cwiseAbs().maxCoeff() <= 1e-12 * (1.0 + ref.cwiseAbs().maxCoeff()));
  }
  REQUIRE(c.factor(K));  // a refactor replaces the envelope
  CHECK(envelope_kept(c) == envelope_of(c));
  CHECK_FALSE(c.factor(-Eigen::MatrixXd::Identity(4, 4)));  // a failed factor leaves it empty
  CHECK(c.size() == 0);
  REQUIRE(c.append(Eigen::VectorXd::Zero(0), 2.0, 0.0));
  CHECK(c.column_end(0) == 1);
}
