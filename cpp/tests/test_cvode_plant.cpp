#include <doctest/doctest.h>

#include <cmath>
#include <memory>
#include <stdexcept>
#include <thread>

#include "gpsafe/compiled_function.hpp"
#include "gpsafe/cvode_plant.hpp"
#include "gpsafe/episode.hpp"

using gpsafe::CompiledFunction;
using gpsafe::CvodePlant;

namespace {

std::shared_ptr<CompiledFunction> load(const char* name) {
  return std::make_shared<CompiledFunction>(GPSAFE_TEST_MODEL, name);
}

// Exact solution of x'' + c x' + k x = u (constant u) for an underdamped oscillator.
Eigen::Vector2d exact(double k, double c, double u, const Eigen::Vector2d& x0, double t) {
  const double xs = u / k, a = c / 2, w = std::sqrt(k - a * a);
  const double e0 = x0[0] - xs, v0 = x0[1];
  const double A = e0, B = (v0 + a * e0) / w, ex = std::exp(-a * t);
  const double pos = xs + ex * (A * std::cos(w * t) + B * std::sin(w * t));
  const double vel =
      ex * (-a * (A * std::cos(w * t) + B * std::sin(w * t)) + w * (-A * std::sin(w * t) + B * std::cos(w * t)));
  return {pos, vel};
}

}  // namespace

TEST_CASE("compiled function scatters a sparse Jacobian into a dense matrix") {
  auto jac = load("osc_jac");
  CHECK(jac->n_in() == 3);
  CHECK_FALSE(jac->sparsity_out(0).dense());
  const double x[2] = {0.3, -0.2}, u[1] = {0.0}, p[2] = {4.0, 0.5};
  double J[4] = {9, 9, 9, 9};
  const double* arg[3] = {x, u, p};
  double* res[1] = {J};
  jac->call(arg, res);
  CHECK(J[0] == 0.0);   // (0,0) structurally zero
  CHECK(J[1] == -4.0);  // (1,0)
  CHECK(J[2] == 1.0);   // (0,1)
  CHECK(J[3] == -0.5);  // (1,1)
}

TEST_CASE("CVODE plant matches the exact oscillator solution under zero-order hold") {
  for (bool bdf : {true, false}) {
    gpsafe::CvodeOptions opt;
    opt.bdf = bdf;
    CvodePlant plant(load("osc_rhs"), bdf ? load("osc_jac") : nullptr, Eigen::Vector2d(4.0, 0.5), opt);
    Eigen::Vector2d x0(1.0, 0.0);
    plant.reset(x0, 0.0);
    Eigen::Vector2d x = x0;
    double t = 0.0, worst = 0.0;
    for (int k = 0; k < 200; ++k) {  // piecewise-constant input, exact solution piece by piece
      const double u = std::sin(0.1 * k);
      const Eigen::VectorXd xn = plant.advance(Eigen::VectorXd::Constant(1, u), 0.05);
      x = exact(4.0, 0.5, u, x, 0.05);
      t += 0.05;
      worst = std::max(worst, (xn - x).cwiseAbs().maxCoeff());
    }
    CHECK(worst < 1e-8);
    CHECK(plant.t() == doctest::Approx(t));
  }
}

TEST_CASE("CVODE plant rejects bad input and keeps its state") {
  CvodePlant plant(load("osc_rhs"), load("osc_jac"), Eigen::Vector2d(4.0, 0.5));
  CHECK_THROWS_AS(plant.advance(Eigen::VectorXd::Zero(1), 0.1), std::logic_error);
  plant.reset(Eigen::Vector2d(1.0, 0.0), 0.0);
  CHECK_THROWS_AS(plant.advance(Eigen::VectorXd::Zero(2), 0.1), std::invalid_argument);
  CHECK_THROWS_AS(plant.advance(Eigen::VectorXd::Constant(1, NAN), 0.1), std::invalid_argument);
  CHECK_THROWS_AS(plant.advance(Eigen::VectorXd::Zero(1), 0.0), std::invalid_argument);
  CHECK_THROWS_AS(plant.reset(Eigen::Vector2d(NAN, 0.0), 0.0), std::invalid_argument);
  CHECK_THROWS_AS(plant.set_params(Eigen::VectorXd::Zero(3)), std::invalid_argument);
  CHECK(plant.x()[0] == 1.0);
  CHECK_THROWS_AS(CompiledFunction("/nonexistent/model.so", "f"), std::runtime_error);
  CHECK_THROWS_AS(CompiledFunction(GPSAFE_TEST_MODEL, "no_such_function"), std::runtime_error);
}

TEST_CASE("CVODE plant refuses non-finite tolerances and step sizes") {
  for (double bad : {double(INFINITY), double(NAN), 0.0, -1e-6}) {
    gpsafe::CvodeOptions opt;
    opt.rtol = bad;
    CHECK_THROWS_AS(CvodePlant(load("osc_rhs"), nullptr, Eigen::Vector2d(4.0, 0.5), opt), std::invalid_argument);
    opt = {};
    opt.atol = bad;
    CHECK_THROWS_AS(CvodePlant(load("osc_rhs"), nullptr, Eigen::Vector2d(4.0, 0.5), opt), std::invalid_argument);
  }
  gpsafe::CvodeOptions opt;
  opt.max_step = INFINITY;
  CHECK_THROWS_AS(CvodePlant(load("osc_rhs"), nullptr, Eigen::Vector2d(4.0, 0.5), opt), std::invalid_argument);
  CvodePlant plant(load("osc_rhs"), nullptr, Eigen::Vector2d(4.0, 0.5));
  plant.reset(Eigen::Vector2d(1.0, 0.0), 1e6);
  CHECK_THROWS_AS(plant.advance(Eigen::VectorXd::Zero(1), 1e-20), std::invalid_argument);  // t + dt == t
  CHECK(plant.t() == 1e6);
}

TEST_CASE("compiled functions: shapes are checked before raw arrays are handed over") {
  CHECK_THROWS_WITH_AS(CompiledFunction(GPSAFE_TEST_MODEL, "osc_bad"), doctest::Contains("malformed sparsity"),
                       std::runtime_error);
  auto policy = load("osc_policy"), fault2 = load("osc_fault2");
  CHECK_NOTHROW(policy->require_shape("policy", {2, 1, 0}, {1, -1}));
  CHECK_THROWS_WITH_AS(fault2->require_shape("fault", {1, 1}, {1}), doctest::Contains("returns (1, 1)"),
                       std::invalid_argument);
  // The crash of issue 11: a fault model with two outputs made call() write through res[1].
  CvodePlant plant(load("osc_rhs"), nullptr, Eigen::Vector2d(4.0, 0.5));
  const Eigen::Vector2d x0(1.0, 0.0);
  CHECK_THROWS_WITH_AS(gpsafe::run_episode(plant, *policy, fault2.get(), {}, x0, 0.0, 0.01, 10, {}),
                       doctest::Contains("fault model"), std::invalid_argument);
  CHECK_THROWS_AS(gpsafe::run_episode(plant, *fault2, nullptr, {}, x0, 0.0, 0.01, 10, {}), std::invalid_argument);
  const auto log = gpsafe::run_episode(plant, *policy, nullptr, {}, x0, 0.0, 0.01, 10, {});
  CHECK(log.u_command(0, 0) == -1.0);
}

TEST_CASE("a plant held by one thread refuses another thread, and is re-entrant in its own") {
  CvodePlant plant(load("osc_rhs"), nullptr, Eigen::Vector2d(4.0, 0.5));
  plant.reset(Eigen::Vector2d(1.0, 0.0), 0.0);
  const auto held = plant.lease("test");
  CHECK_NOTHROW(plant.advance(Eigen::VectorXd::Zero(1), 0.01));  // same thread
  bool refused = false;
  std::thread other([&] {
    try {
      plant.advance(Eigen::VectorXd::Zero(1), 0.01);
    } catch (const gpsafe::ConcurrentUse&) {
      refused = true;
    }
  });
  other.join();
  CHECK(refused);
  CHECK(plant.t() == doctest::Approx(0.01));
}
