#include <doctest/doctest.h>

#include <cmath>
#include <stdexcept>
#include <thread>
#include <vector>
#if defined(__SSE2__)
#include <xmmintrin.h>
#endif

#include "gpsafe/gp.hpp"
#include "test_util.hpp"

using gpsafe::RowMatrixXd;
using gpsafe::SEKernel;
using gpsafe::StructuredGP;

namespace {

constexpr double kLog2Pi = 1.8378770664093453;

StructuredGP plain_gp(int d) {
  Eigen::VectorXd ell = Eigen::VectorXd::LinSpaced(d, 0.8, 1.6);
  return StructuredGP({SEKernel(ell, 1.3)}, 0.2, false);
}

// Compound GP with m inputs: part 0 for the drift, parts 1..m for the gains.
StructuredGP compound_gp(int d, int m) {
  std::vector<SEKernel> parts;
  parts.emplace_back(Eigen::VectorXd::Constant(d, 1.0), 1.0);
  for (int i = 0; i < m; ++i) parts.emplace_back(Eigen::VectorXd::Constant(d, 0.6 + 0.3 * i), 0.5 + 0.2 * i);
  return StructuredGP(parts, 0.1, true);
}

RowMatrixXd affine_weights(const RowMatrixXd& U) {
  RowMatrixXd W(U.rows(), U.cols() + 1);
  W.col(0).setOnes();
  W.rightCols(U.cols()) = U;
  return W;
}

void check_same_model(const StructuredGP& a, const StructuredGP& b, const RowMatrixXd& Xq, const RowMatrixXd& Wq) {
  Eigen::VectorXd ma, mb, va, vb;
  Eigen::MatrixXd ca, cb;
  a.predict(Xq, Wq, ma, &va, &ca);
  b.predict(Xq, Wq, mb, &vb, &cb);
  CHECK((ma - mb).cwiseAbs().maxCoeff() < 1e-10);
  CHECK((va - vb).cwiseAbs().maxCoeff() < 1e-10);
  CHECK((ca - cb).cwiseAbs().maxCoeff() < 1e-10);
  CHECK(std::abs(a.log_marginal_likelihood() - b.log_marginal_likelihood()) < 1e-10);
}

// (K + sn^2 I)^-1 of a plain GP on X, computed densely (the textbook reference).
Eigen::MatrixXd noisy_gram_inverse(const StructuredGP& gp, const RowMatrixXd& X) {
  Eigen::MatrixXd K = gp.parts()[0].matrix(X, X);
  K.diagonal().array() += gp.noise_std() * gp.noise_std();
  return K.inverse();
}

}  // namespace

TEST_CASE("posterior and likelihood match a dense textbook computation") {
  const int n = 30, d = 2;
  const RowMatrixXd X = gpsafe_test::random_matrix(n, d, 21);
  const Eigen::VectorXd y = gpsafe_test::random_vector(n, 22);
  StructuredGP gp = plain_gp(d);
  gp.fit(X, RowMatrixXd(), y);
  const auto& k = gp.parts()[0];
  const Eigen::MatrixXd Kinv = noisy_gram_inverse(gp, X);
  const RowMatrixXd Xq = gpsafe_test::random_matrix(5, d, 23);
  const Eigen::MatrixXd Ks = k.matrix(X, Xq);
  const Eigen::VectorXd mean_ref = Ks.transpose() * Kinv * y;
  const Eigen::MatrixXd cov_ref = k.matrix(Xq, Xq) - Ks.transpose() * Kinv * Ks;
  Eigen::VectorXd mean, var;
  Eigen::MatrixXd cov;
  gp.predict(Xq, RowMatrixXd(), mean, &var, &cov);
  CHECK((mean - mean_ref).cwiseAbs().maxCoeff() < 1e-10);
  CHECK((cov - cov_ref).cwiseAbs().maxCoeff() < 1e-10);
  CHECK((var - cov_ref.diagonal()).cwiseAbs().maxCoeff() < 1e-10);
  const double lml_ref = -0.5 * y.dot(Kinv * y) - 0.5 * std::log(1.0 / Kinv.determinant()) - 0.5 * n * kLog2Pi;
  CHECK(gp.log_marginal_likelihood() == doctest::Approx(lml_ref).epsilon(1e-12));
  double m1, v1;
  gp.predict_one(Xq.row(2).transpose(), Eigen::VectorXd(), m1, v1);
  CHECK(std::abs(m1 - mean_ref[2]) < 1e-10);
  CHECK(std::abs(v1 - cov_ref(2, 2)) < 1e-10);
}

TEST_CASE("adding points one at a time equals fitting from scratch") {
  const int n = 80, d = 4;
  const RowMatrixXd X = gpsafe_test::random_matrix(n, d, 31);
  const Eigen::VectorXd y = gpsafe_test::random_vector(n, 32);
  StructuredGP inc = plain_gp(d), full = plain_gp(d);
  inc.fit(X.topRows(5), RowMatrixXd(), y.head(5));
  for (int i = 5; i < n; ++i) inc.add(X.row(i).transpose(), Eigen::VectorXd(), y[i]);
  full.fit(X, RowMatrixXd(), y);
  check_same_model(inc, full, gpsafe_test::random_matrix(6, d, 33), RowMatrixXd());
}

TEST_CASE("removing points equals fitting the remaining data from scratch") {
  const int n = 50, d = 3, m = 2;
  const RowMatrixXd X = gpsafe_test::random_matrix(n, d, 41);
  const RowMatrixXd W = affine_weights(gpsafe_test::random_matrix(n, m, 42));
  const Eigen::VectorXd y = gpsafe_test::random_vector(n, 43);
  StructuredGP inc = compound_gp(d, m);
  inc.fit(X, W, y);
  std::vector<int> keep;
  for (int i = 0; i < n; ++i) keep.push_back(i);
  for (int pos : {0, 17, 3, 40, 25}) {  // positions in the current (shrinking) data set
    inc.remove(pos);
    keep.erase(keep.begin() + pos);
  }
  RowMatrixXd Xk(keep.size(), d), Wk(keep.size(), m + 1);
  Eigen::VectorXd yk(keep.size());
  for (size_t i = 0; i < keep.size(); ++i) {
    Xk.row(i) = X.row(keep[i]);
    Wk.row(i) = W.row(keep[i]);
    yk[i] = y[keep[i]];
  }
  StructuredGP full = compound_gp(d, m);
  full.fit(Xk, Wk, yk);
  const RowMatrixXd Xq = gpsafe_test::random_matrix(4, d, 44);
  check_same_model(inc, full, Xq, affine_weights(gpsafe_test::random_matrix(4, m, 45)));
  Eigen::VectorXd ma, mb;
  Eigen::MatrixXd ca, cb;
  inc.parts_posterior(Xq.row(0).transpose(), ma, ca);
  full.parts_posterior(Xq.row(0).transpose(), mb, cb);
  CHECK((ma - mb).cwiseAbs().maxCoeff() < 1e-10);
  CHECK((ca - cb).cwiseAbs().maxCoeff() < 1e-10);
}

TEST_CASE("compound posterior of (f, g_1..g_m) matches the dense joint Gaussian of (6.12)-(6.14)") {
  const int n = 35, d = 2, m = 2;
  const RowMatrixXd X = gpsafe_test::random_matrix(n, d, 51);
  const RowMatrixXd U = gpsafe_test::random_matrix(n, m, 52);
  const Eigen::VectorXd y = gpsafe_test::random_vector(n, 53);
  StructuredGP gp = compound_gp(d, m);
  gp.fit(X, affine_weights(U), y);
  const auto& kf = gp.parts()[0];
  // K_com = K_f + sum_i U_i K_g^i U_i + sn^2 I
  Eigen::MatrixXd Kc = kf.matrix(X, X);
  for (int i = 0; i < m; ++i) {
    const Eigen::MatrixXd Ui = U.col(i).asDiagonal();
    Kc += Ui * gp.parts()[i + 1].matrix(X, X) * Ui;
  }
  Kc.diagonal().array() += 0.01;
  const Eigen::MatrixXd Kinv = Kc.inverse();
  const RowMatrixXd xq = gpsafe_test::random_matrix(1, d, 54);
  Eigen::MatrixXd C(n, m + 1);  // cov(y, z), z = (f(x*), g_1(x*), .., g_m(x*))
  C.col(0) = kf.matrix(X, xq).col(0);
  for (int i = 0; i < m; ++i) C.col(i + 1) = U.col(i).cwiseProduct(gp.parts()[i + 1].matrix(X, xq).col(0));
  Eigen::MatrixXd prior = Eigen::MatrixXd::Zero(m + 1, m + 1);
  for (int p = 0; p <= m; ++p) prior(p, p) = gp.parts()[p].variance();
  const Eigen::VectorXd mean_ref = C.transpose() * Kinv * y;
  const Eigen::MatrixXd cov_ref = prior - C.transpose() * Kinv * C;
  Eigen::VectorXd mean;
  Eigen::MatrixXd cov;
  gp.parts_posterior(xq.row(0).transpose(), mean, cov);
  CHECK((mean - mean_ref).cwiseAbs().maxCoeff() < 1e-10);
  CHECK((cov - cov_ref).cwiseAbs().maxCoeff() < 1e-10);
  // The latent sum at (x*, [1; u*]) is the linear image of the joint posterior.
  Eigen::VectorXd w(m + 1);
  w << 1.0, 0.7, -1.2;
  double ms, vs;
  gp.predict_one(xq.row(0).transpose(), w, ms, vs);
  CHECK(std::abs(ms - w.dot(mean_ref)) < 1e-10);
  CHECK(std::abs(vs - w.dot(cov_ref * w)) < 1e-10);
}

TEST_CASE("a twin's mean from the cross-covariances of parts_posterior equals its own parts_mean, to the bit") {
  // two GPs on one data set with different targets (the ACC's barrier and CLF residual GPs): the
  // episode evaluates the kernel once per step and hands the twin its cross-covariances
  const int n = 40, d = 2, m = 1;
  const RowMatrixXd X = gpsafe_test::random_matrix(n, d, 61, 2.0);
  const RowMatrixXd W = affine_weights(gpsafe_test::random_matrix(n, m, 62));
  StructuredGP a = compound_gp(d, m), b = compound_gp(d, m);
  a.fit(X, W, gpsafe_test::random_vector(n, 63));
  b.fit(X, W, gpsafe_test::random_vector(n, 64));
  REQUIRE(b.same_posterior_covariance(a));
  for (unsigned k = 0; k < 20; ++k) {
    const Eigen::VectorXd x = gpsafe_test::random_vector(d, 70 + k, 2.0);
    Eigen::VectorXd mean_a, mean_b, mean_twin, mean_plain;
    Eigen::MatrixXd cov_a, cov_plain, C;
    a.parts_posterior(x, mean_a, cov_a, &C);
    a.parts_posterior(x, mean_plain, cov_plain);  // asking for C changes nothing
    CHECK((mean_a.array() == mean_plain.array()).all());
    CHECK((cov_a.array() == cov_plain.array()).all());
    b.parts_mean(x, mean_b);
    b.parts_mean_of_cross(C, mean_twin);
    CHECK((mean_twin.array() == mean_b.array()).all());
  }
  Eigen::VectorXd mean;
  CHECK_THROWS_AS(b.parts_mean_of_cross(Eigen::MatrixXd::Zero(n - 1, m + 1), mean), std::invalid_argument);
  CHECK_THROWS_AS(b.parts_mean_of_cross(Eigen::MatrixXd::Zero(n, m), mean), std::invalid_argument);
}

TEST_CASE("likelihood gradient matches central differences (plain and compound)") {
  const int n = 25, d = 2;
  const RowMatrixXd X = gpsafe_test::random_matrix(n, d, 61);
  const Eigen::VectorXd y = gpsafe_test::random_vector(n, 62);
  const RowMatrixXd W = affine_weights(gpsafe_test::random_matrix(n, 1, 63));
  for (bool compound : {false, true}) {
    StructuredGP gp = compound ? compound_gp(d, 1) : plain_gp(d);
    gp.fit(X, compound ? W : RowMatrixXd(), y);
    const Eigen::VectorXd g = gp.lml_gradient();
    const Eigen::VectorXd theta = gp.log_params();
    const double h = 1e-5;
    for (int i = 0; i < theta.size(); ++i) {
      StructuredGP gpp = gp, gpm = gp;
      Eigen::VectorXd tp = theta, tm = theta;
      tp[i] += h;
      tm[i] -= h;
      gpp.set_log_params(tp);
      gpm.set_log_params(tm);
      const double fd = (gpp.log_marginal_likelihood() - gpm.log_marginal_likelihood()) / (2 * h);
      CHECK(g[i] == doctest::Approx(fd).epsilon(1e-6).scale(1.0));
    }
  }
}

TEST_CASE("jitter policy: duplicated inputs with tiny noise get jitter, never NaN") {
  const int d = 1;
  RowMatrixXd X(6, d);
  X << 0.0, 0.0, 0.0, 1.0, 1.0, 2.0;
  Eigen::VectorXd y(6);
  y << 1.0, 1.0, 1.0, 0.0, 0.0, 2.0;
  StructuredGP gp({SEKernel(Eigen::VectorXd::Constant(1, 1e3), 1.0)}, 1e-12, false);
  gp.fit(X, RowMatrixXd(), y);
  CHECK(gp.jitter() > 0.0);
  Eigen::VectorXd mean, var;
  gp.predict(gpsafe_test::random_matrix(5, d, 71), RowMatrixXd(), mean, &var, nullptr);
  CHECK(mean.allFinite());
  CHECK(var.allFinite());
  CHECK((var.array() >= 0.0).all());
  CHECK(std::isfinite(gp.log_marginal_likelihood()));
}

TEST_CASE("jitter policy: past the limit a clear error, and the model keeps its previous state") {
  gpsafe::JitterPolicy strict;
  strict.first = 1e-30;
  strict.max = 1e-29;
  StructuredGP gp({SEKernel(Eigen::VectorXd::Constant(1, 1e3), 1.0)}, 1e-14, false, strict);
  RowMatrixXd X1(2, 1);
  X1 << 0.0, 5000.0;
  gp.fit(X1, RowMatrixXd(), Eigen::Vector2d(1.0, 2.0));
  const double lml = gp.log_marginal_likelihood();
  RowMatrixXd X2(3, 1);
  X2 << 0.0, 0.0, 0.0;
  CHECK_THROWS_AS(gp.fit(X2, RowMatrixXd(), Eigen::Vector3d(1.0, 1.0, 1.0)), gpsafe::NotPositiveDefinite);
  CHECK(gp.size() == 2);
  CHECK(gp.log_marginal_likelihood() == doctest::Approx(lml));
  CHECK_THROWS_AS(gp.add(Eigen::VectorXd::Constant(1, 0.0), Eigen::VectorXd(), 1.0), gpsafe::NotPositiveDefinite);
  CHECK(gp.size() == 2);
  CHECK(gp.log_marginal_likelihood() == doctest::Approx(lml));
}

TEST_CASE("bad input is rejected with invalid_argument") {
  StructuredGP gp = plain_gp(2);
  const RowMatrixXd X = gpsafe_test::random_matrix(4, 2, 81);
  CHECK_THROWS_AS(gp.fit(X, RowMatrixXd(), Eigen::VectorXd::Zero(3)), std::invalid_argument);
  RowMatrixXd Xn = X;
  Xn(1, 1) = NAN;
  CHECK_THROWS_AS(gp.fit(Xn, RowMatrixXd(), Eigen::VectorXd::Zero(4)), std::invalid_argument);
  gp.fit(X, RowMatrixXd(), Eigen::VectorXd::Zero(4));
  CHECK_THROWS_AS(gp.add(Eigen::VectorXd::Zero(3), Eigen::VectorXd(), 0.0), std::invalid_argument);
  CHECK_THROWS_AS(gp.remove(4), std::out_of_range);
  StructuredGP c = compound_gp(2, 1);
  CHECK_THROWS_AS(c.fit(X, gpsafe_test::random_matrix(4, 1, 1), Eigen::VectorXd::Zero(4)), std::invalid_argument);
}

TEST_CASE("overflow is an error where it is built, and every jitter loop is bounded") {
  const RowMatrixXd X = gpsafe_test::random_matrix(5, 2, 3);
  const Eigen::VectorXd y = Eigen::VectorXd::Zero(5);
  CHECK_THROWS_AS(StructuredGP({SEKernel(Eigen::Vector2d(1, 1), 1.0)}, 1e300, false), std::invalid_argument);
  // finite hyperparameters, but weights^2 x sf^2 overflows: was an endless jitter escalation
  StructuredGP cgp = compound_gp(2, 1);
  RowMatrixXd W = affine_weights(gpsafe_test::random_matrix(5, 1, 4, 1e160));
  CHECK_THROWS_AS(cgp.fit(X, W, y), std::overflow_error);
  CHECK(cgp.size() == 0);
  W = affine_weights(gpsafe_test::random_matrix(5, 1, 4));
  cgp.fit(X, W, y);
  CHECK_THROWS_AS(cgp.add(X.row(0).transpose(), Eigen::Vector2d(1.0, 1e200), 0.0), std::overflow_error);
  CHECK(cgp.size() == 5);
  Eigen::VectorXd mean, var;
  CHECK_THROWS_AS(cgp.predict(X.topRows(1), RowMatrixXd::Constant(1, 2, 1e200), mean, &var, nullptr),
                  std::overflow_error);  // the NaN variance was reported as std 0
  // log-noise 400: sn^2 overflows
  StructuredGP gp = plain_gp(2);
  gp.fit(X, RowMatrixXd(), y);
  Eigen::VectorXd theta = gp.log_params();
  theta[theta.size() - 1] = 400.0;
  CHECK_THROWS_AS(gp.set_log_params(theta), std::invalid_argument);
  CHECK(gp.noise_std() == doctest::Approx(0.2));
  gpsafe::JitterPolicy slow;
  slow.factor = 1.0 + 1e-9;  // ~1e10 retries
  CHECK_THROWS_AS(StructuredGP({SEKernel(Eigen::Vector2d(1, 1), 1.0)}, 0.1, false, slow), std::invalid_argument);
  gpsafe::JitterPolicy endless;
  endless.max = INFINITY;
  CHECK_THROWS_AS(StructuredGP({SEKernel(Eigen::Vector2d(1, 1), 1.0)}, 0.1, false, endless), std::invalid_argument);
}

TEST_CASE("a variance lost to cancellation is reported at its resolution, never as 0") {
  const RowMatrixXd X = gpsafe_test::random_matrix(5, 2, 5);
  StructuredGP gp({SEKernel(Eigen::Vector2d(1, 1), 1e150)}, 0.1, false);
  gp.fit(X, RowMatrixXd(), Eigen::VectorXd::Zero(5));
  double mean = 0, var = 0;
  gp.predict_one(X.row(0).transpose(), Eigen::VectorXd(), mean, var);
  // sf^2 = 1e300: no digit of k(x,x) - k^T K^-1 k survives; the resolution is ~ 7 eps 2e300
  CHECK(var >= gpsafe::variance_resolution(1e300, 1e300, 5) * (1 - 1e-12));
  CHECK(var > 0.01);  // at least the true (noise-limited) variance
  // at ordinary scales the floor is far below any variance and changes nothing
  StructuredGP ok = plain_gp(2);
  ok.fit(X, RowMatrixXd(), Eigen::VectorXd::Zero(5));
  ok.predict_one(X.row(0).transpose(), Eigen::VectorXd(), mean, var);
  CHECK(var > 1e6 * gpsafe::variance_resolution(1.69, 1.69, 5));
}

TEST_CASE("mutators refuse while another thread reads the GP") {
  StructuredGP gp = plain_gp(2);
  const RowMatrixXd X = gpsafe_test::random_matrix(6, 2, 6);
  gp.fit(X, RowMatrixXd(), Eigen::VectorXd::Ones(6));
  bool refused = false;
  {
    const auto lease = gp.read_lease("test");
    std::thread writer([&] {
      try {
        gp.add(Eigen::Vector2d(0.5, 0.5), Eigen::VectorXd(), 1.0);
      } catch (const gpsafe::ConcurrentUse&) {
        refused = true;
      }
    });
    writer.join();
    CHECK_THROWS_AS(gp.remove(0), gpsafe::ConcurrentUse);
    const auto second = gp.read_lease("another reader");  // readers share
  }
  CHECK(refused);
  CHECK(gp.size() == 6);
  gp.add(Eigen::Vector2d(0.5, 0.5), Eigen::VectorXd(), 1.0);  // free again
  CHECK(gp.size() == 7);
}

TEST_CASE("far-apart data (kernel values in the subnormal range): the dense posterior, the caller's FP mode kept") {
  // Points spread so that many kernel values underflow below 2.2e-308 (the posterior runs with
  // subnormals flushed to zero): mean and variance equal the textbook computation, done here with
  // IEEE gradual underflow, and the caller's MXCSR is the same after the call (and after a throw).
  const int n = 60, d = 2;
  const RowMatrixXd X = gpsafe_test::random_matrix(n, d, 91, 40.0);
  const Eigen::VectorXd y = gpsafe_test::random_vector(n, 92);
  StructuredGP gp = plain_gp(d);
  gp.fit(X, RowMatrixXd(), y);
  const auto& k = gp.parts()[0];
  const Eigen::MatrixXd Kinv = noisy_gram_inverse(gp, X);
  const Eigen::VectorXd xq = X.row(7).transpose() + Eigen::VectorXd::Constant(d, 0.3);
  const Eigen::VectorXd c = k.matrix(X, xq.transpose()).col(0);
  REQUIRE(((c.array() > 0.0) && (c.array() < 2.3e-308)).count() + (c.array() == 0.0).count() > n / 2);
#if defined(__SSE2__)
  const unsigned before = _mm_getcsr();
#endif
  Eigen::VectorXd mean;
  Eigen::MatrixXd cov;
  gp.parts_posterior(xq, mean, cov);
  CHECK(std::abs(mean[0] - c.dot(Kinv * y)) < 1e-12);
  CHECK(std::abs(cov(0, 0) - (k.variance() - c.dot(Kinv * c))) < 1e-12);
  double m1, v1;
  gp.predict_one(xq, Eigen::VectorXd::Ones(1), m1, v1);
  CHECK(m1 == doctest::Approx(mean[0]).epsilon(1e-14));
  CHECK(v1 == doctest::Approx(cov(0, 0)).epsilon(1e-14));
#if defined(__SSE2__)
  CHECK(_mm_getcsr() == before);
  Eigen::VectorXd bad = Eigen::VectorXd::Constant(d, std::nan(""));
  CHECK_THROWS_AS(gp.parts_posterior(bad, mean, cov), std::invalid_argument);
  CHECK(_mm_getcsr() == before);
  // gradual underflow is still on in the caller
  volatile double tiny = 1e-300;
  CHECK(tiny * 1e-10 > 0.0);
#endif
}

TEST_CASE("a budget keeps at most B points: oldest drops the first, the model equals a fit on what is kept") {
  const int d = 2, B = 12, stream = 30;
  const RowMatrixXd X = gpsafe_test::random_matrix(stream, d, 201);
  const Eigen::VectorXd y = gpsafe_test::random_vector(stream, 202);
  StructuredGP gp = plain_gp(d);
  gp.fit(X.topRows(B), RowMatrixXd(), y.head(B));
  CHECK(gp.capacity() >= B + 16);  // headroom: the first adds after a fit do not reallocate
  gp.set_budget(B, gpsafe::BudgetPolicy::Oldest);
  const Eigen::VectorXd one = Eigen::VectorXd::Ones(1);
  for (int k = B; k < stream; ++k) gp.add(X.row(k).transpose(), one, y[k]);
  CHECK(gp.size() == B);
  CHECK(gp.evicted() == stream - B);
  CHECK((gp.X() - X.bottomRows(B)).cwiseAbs().maxCoeff() == 0.0);
  StructuredGP ref = plain_gp(d);
  ref.fit(X.bottomRows(B), RowMatrixXd(), y.tail(B));
  check_same_model(gp, ref, gpsafe_test::random_matrix(4, d, 203), RowMatrixXd());
  // refused: a budget below the size, a fit beyond the budget; 0 = unbounded again
  CHECK_THROWS_AS(gp.set_budget(B - 1, gpsafe::BudgetPolicy::Oldest), std::invalid_argument);
  CHECK_THROWS_AS(gp.fit(X, RowMatrixXd(), y), std::invalid_argument);
  CHECK(gp.size() == B);  // the refused fit left the model as it was
  gp.set_budget(0, gpsafe::BudgetPolicy::Oldest);
  gp.add(X.row(0).transpose(), one, y[0]);
  CHECK(gp.size() == B + 1);
}

TEST_CASE("budget policy nearest drops the stored point most correlated with the new one") {
  const int d = 2, B = 8;
  RowMatrixXd X = gpsafe_test::random_matrix(B, d, 211, 3.0);
  const Eigen::VectorXd y = gpsafe_test::random_vector(B + 1, 212);
  std::vector<SEKernel> parts;
  parts.emplace_back(Eigen::VectorXd::Constant(d, 0.7), 1.1);
  parts.emplace_back(Eigen::VectorXd::Constant(d, 0.9), 0.4);
  StructuredGP gp(parts, 0.1, true);
  RowMatrixXd W = affine_weights(gpsafe_test::random_matrix(B, 1, 213));
  gp.fit(X, W, y.head(B));
  gp.set_budget(B, gpsafe::BudgetPolicy::Nearest);
  const int j = 5;  // the new point sits next to stored point j
  const Eigen::VectorXd xn = X.row(j).transpose() + Eigen::VectorXd::Constant(d, 1e-3);
  Eigen::VectorXd wn(2);
  wn << 1.0, W(j, 1);
  gp.add(xn, wn, y[B]);
  CHECK(gp.size() == B);
  RowMatrixXd Xk(B, d), Wk(B, 2);
  Eigen::VectorXd yk(B);
  for (int i = 0, r = 0; i < B; ++i) {
    if (i == j) continue;
    Xk.row(r) = X.row(i);
    Wk.row(r) = W.row(i);
    yk[r++] = y[i];
  }
  Xk.row(B - 1) = xn.transpose();
  Wk.row(B - 1) = wn.transpose();
  yk[B - 1] = y[B];
  CHECK((gp.X() - Xk).cwiseAbs().maxCoeff() == 0.0);
  StructuredGP ref(parts, 0.1, true);
  ref.fit(Xk, Wk, yk);
  check_same_model(gp, ref, gpsafe_test::random_matrix(3, d, 214),
                   affine_weights(gpsafe_test::random_matrix(3, 1, 215)));
}

TEST_CASE("a long stream under a budget: bounded size and storage, the posterior stays the exact one of the kept set") {
  const int d = 2, B = 40, stream = 1500;
  const RowMatrixXd X = gpsafe_test::random_matrix(stream, d, 221);
  const Eigen::VectorXd y = gpsafe_test::random_vector(stream, 222);
  StructuredGP gp = plain_gp(d);
  gp.fit(X.topRows(4), RowMatrixXd(), y.head(4));
  gp.set_budget(B, gpsafe::BudgetPolicy::Nearest);
  const int cap = gp.capacity();
  const Eigen::VectorXd one = Eigen::VectorXd::Ones(1);
  for (int k = 4; k < stream; ++k) gp.add(X.row(k).transpose(), one, y[k]);
  CHECK(gp.size() == B);
  CHECK(gp.capacity() == cap);  // no reallocation during the run
  CHECK(gp.evicted() == stream - B);
  StructuredGP ref = plain_gp(d);
  ref.fit(gp.X(), RowMatrixXd(), gp.y());
  Eigen::VectorXd ma, mb, va, vb;
  const RowMatrixXd Xq = gpsafe_test::random_matrix(5, d, 223);
  gp.predict(Xq, RowMatrixXd(), ma, &va, nullptr);
  ref.predict(Xq, RowMatrixXd(), mb, &vb, nullptr);
  // 1500 rank-1 up/downdates: the factor drifts by rounding only
  CHECK((ma - mb).cwiseAbs().maxCoeff() < 1e-8 * (1.0 + mb.cwiseAbs().maxCoeff()));
  CHECK((va - vb).cwiseAbs().maxCoeff() < 1e-8);
}
