#include <doctest/doctest.h>

#include <cmath>
#include <stdexcept>

#include "gpsafe/kernels.hpp"
#include "test_util.hpp"

using gpsafe::SEKernel;

TEST_CASE("SE kernel value matches the closed form of (2.5)") {
  Eigen::VectorXd ell(2);
  ell << 0.5, 2.0;
  const SEKernel k(ell, 1.5);
  Eigen::VectorXd a(2), b(2);
  a << 0.3, -1.0;
  b << -0.2, 0.7;
  const double r2 = std::pow((0.3 + 0.2) / 0.5, 2) + std::pow((-1.0 - 0.7) / 2.0, 2);
  CHECK(k(a, b) == doctest::Approx(2.25 * std::exp(-0.5 * r2)).epsilon(1e-14));
  CHECK(k(a, a) == doctest::Approx(2.25));
}

TEST_CASE("SE kernel matrix equals pointwise evaluation and is symmetric") {
  const auto X = gpsafe_test::random_matrix(7, 3, 1);
  const auto Z = gpsafe_test::random_matrix(4, 3, 2);
  const SEKernel k(Eigen::Vector3d(0.7, 1.1, 2.0), 0.8);
  const Eigen::MatrixXd K = k.matrix(X, Z);
  for (int i = 0; i < 7; ++i)
    for (int j = 0; j < 4; ++j) CHECK(K(i, j) == doctest::Approx(k(X.row(i).transpose(), Z.row(j).transpose())));
  const Eigen::MatrixXd G = k.matrix(X, X);
  CHECK((G - G.transpose()).norm() < 1e-15);
}

TEST_CASE("SE kernel gradient with respect to log-parameters matches central differences") {
  const Eigen::VectorXd a = gpsafe_test::random_vector(3, 3), b = gpsafe_test::random_vector(3, 4);
  SEKernel k(Eigen::Vector3d(0.7, 1.1, 2.0), 0.8);
  const Eigen::VectorXd g = k.gradient(a, b);
  const Eigen::VectorXd theta = k.log_params();
  const double h = 1e-6;
  for (int i = 0; i < theta.size(); ++i) {
    Eigen::VectorXd tp = theta, tm = theta;
    tp[i] += h;
    tm[i] -= h;
    SEKernel kp = k, km = k;
    kp.set_log_params(tp);
    km.set_log_params(tm);
    const double fd = (kp(a, b) - km(a, b)) / (2 * h);
    CHECK(g[i] == doctest::Approx(fd).epsilon(1e-7));
  }
}

TEST_CASE("SE kernel rejects non-positive or non-finite hyperparameters") {
  CHECK_THROWS_AS(SEKernel(Eigen::Vector2d(1.0, 0.0), 1.0), std::invalid_argument);
  CHECK_THROWS_AS(SEKernel(Eigen::Vector2d(1.0, NAN), 1.0), std::invalid_argument);
  CHECK_THROWS_AS(SEKernel(Eigen::Vector2d(1.0, 1.0), -1.0), std::invalid_argument);
  CHECK_THROWS_AS(SEKernel(Eigen::VectorXd(0), 1.0), std::invalid_argument);
  const SEKernel k(Eigen::Vector2d(1.0, 1.0), 1.0);
  CHECK_THROWS_AS(k.matrix(gpsafe_test::random_matrix(3, 3, 1), gpsafe_test::random_matrix(3, 3, 1)),
                  std::invalid_argument);
}

TEST_CASE("SE kernel checks every size and refuses an overflowing signal variance") {
  const SEKernel k(Eigen::Vector2d(1.0, 2.0), 1.5);
  const Eigen::Vector2d a(0.1, 0.2);
  const Eigen::VectorXd wrong = Eigen::VectorXd::Ones(5);
  CHECK_THROWS_AS(k(a, wrong), std::invalid_argument);  // read past a before
  CHECK_THROWS_AS(k(wrong, a), std::invalid_argument);  // silently used 2 of 5 entries before
  CHECK_THROWS_AS(k.gradient(a, Eigen::VectorXd::Ones(1)), std::invalid_argument);
  CHECK_THROWS_AS(k(a, Eigen::Vector2d(NAN, 0.0)), std::invalid_argument);
  CHECK(k(a, a) == doctest::Approx(2.25));
  CHECK_THROWS_AS(SEKernel(Eigen::Vector2d(1.0, 1.0), 1e300), std::invalid_argument);   // sf^2 = inf
  CHECK_THROWS_AS(SEKernel(Eigen::Vector2d(1.0, 1.0), 1e-300), std::invalid_argument);  // sf^2 = 0
  CHECK_NOTHROW(SEKernel(Eigen::Vector2d(1.0, 1.0), 1e150));
}

TEST_CASE("cross_scaled equals Eigen's column-wise squared norm and exp to the bit, in every dimension") {
  // cross_scaled has its own loop for the squared distances in one and two dimensions (the
  // thesis plants); it must give exactly the numbers of the generic Eigen expression, or a GP
  // posterior (and every episode built on it) would change in the last bits.
  for (int d : {1, 2, 3, 5}) {
    Eigen::VectorXd ell = gpsafe_test::random_vector(d, 40 + d).cwiseAbs().array() + 0.05;
    const SEKernel k(ell, 1.7);
    for (int n : {1, 3, 4, 7, 300}) {
      // spread wide enough that many entries underflow, with some exact repeats of the query
      Eigen::MatrixXd Xs = gpsafe_test::random_matrix(d, n, 7 * n + d, 20.0);
      const Eigen::VectorXd qs = gpsafe_test::random_vector(d, 3 * n + d, 20.0);
      if (n > 2) Xs.col(1) = qs;
      Eigen::VectorXd got(n);
      k.cross_scaled(Xs, qs, got);
      Eigen::VectorXd ref = (Xs.colwise() - qs).colwise().squaredNorm().transpose();
      ref = k.variance() * (-0.5 * ref.array()).exp();
      for (int j = 0; j < n; ++j) {
        INFO("d = " << d << ", n = " << n << ", j = " << j);
        CHECK(got[j] == ref[j]);
      }
    }
  }
}
