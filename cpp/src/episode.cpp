#include "gpsafe/episode.hpp"

#include <chrono>
#include <climits>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "gpsafe/interrupt.hpp"

namespace gpsafe {

namespace {

void require(bool ok, const std::string& msg) {
  if (!ok) throw std::invalid_argument("run_episode: " + msg);
}

}  // namespace

EpisodeLog run_episode(CvodePlant& plant, const CompiledFunction& policy, const CompiledFunction* fault,
                       const std::vector<const StructuredGP*>& gps, const Eigen::VectorXd& x0, double t0, double dt,
                       int steps, const RowMatrixXd& noise) {
  // Every array handed to a compiled function below is sized from these checks.
  const int n = plant.n_states(), m = plant.n_inputs();
  require(steps >= 0 && steps < INT_MAX, "steps must be >= 0 and < " + std::to_string(INT_MAX));
  require(dt > 0 && std::isfinite(dt) && std::isfinite(t0) && std::isfinite(t0 + steps * dt),
          "dt must be finite and > 0, t0 and the final time finite");
  long long G = 0;
  for (const auto* gp : gps) {
    require(gp != nullptr && gp->dim() == n, "every GP must take the full state as input");
    G += gp->n_parts() + static_cast<long long>(gp->n_parts()) * gp->n_parts();
  }
  require(policy.n_in() == 3 && policy.n_out() == 2, "the policy must map (x, t, g) to (u, diagnostics)");
  require(policy.numel_in(2) == G, "the policy's GP input has " + std::to_string(policy.numel_in(2)) +
                                       " entries, the GPs give " + std::to_string(G));
  policy.require_shape("run_episode: the policy (x, t, g) -> (u, diagnostics)", {n, 1, G}, {m, -1});
  if (fault) fault->require_shape("run_episode: the fault model (t, u) -> u", {1, m}, {m});
  const bool noisy = noise.size() > 0;
  if (noisy) require(noise.rows() == steps && noise.cols() == n, "noise must be steps x n");
  require(x0.size() == n, "x0 has " + std::to_string(x0.size()) + " entries, expected " + std::to_string(n));
  require(noise.allFinite(), "noise must be finite");

  // Held for the whole run: another thread's plant.advance()/reset() or GP add()/remove()/fit()
  // gets ConcurrentUse instead of reallocating what this loop reads.
  const auto plant_lease = plant.lease("run_episode");
  std::vector<UseGuard::Lease> gp_leases;
  for (const auto* gp : gps) gp_leases.push_back(gp->read_lease("run_episode"));

  const int D = static_cast<int>(policy.numel_out(1));
  EpisodeLog log;
  log.t.resize(steps + 1);
  log.x.resize(steps + 1, n);
  log.x_measured.resize(steps, n);
  log.u_command.resize(steps, m);
  log.u_applied.resize(steps, m);
  log.diagnostics.resize(steps, D);

  Eigen::VectorXd xm(n), g(G), u(m), ua(m), d(D), mean;
  Eigen::MatrixXd cov;
  double t = t0;
  const auto start = std::chrono::steady_clock::now();
  plant.reset(x0, t0);
  for (int k = 0; k < steps; ++k) {
    if (k % 64 == 0) poll_interrupt();
    t = t0 + k * dt;
    log.t[k] = t;
    log.x.row(k) = plant.x().transpose();
    xm = log.x.row(k).transpose();
    if (noisy) xm += noise.row(k).transpose();
    long long o = 0;
    for (const auto* gp : gps) {
      gp->parts_posterior(xm, mean, cov);
      const int P = gp->n_parts();
      g.segment(o, P) = mean;
      g.segment(o + P, P * P) = Eigen::Map<const Eigen::VectorXd>(cov.data(), P * P);
      o += P + P * P;
    }
    {
      const double* arg[3] = {xm.data(), &t, g.data()};
      double* res[2] = {u.data(), d.data()};
      policy.call(arg, res);
    }
    if (!u.allFinite()) {
      std::ostringstream msg;
      msg << "the policy returned a non-finite input at step " << k << " (t = " << t << ")";
      throw std::runtime_error(msg.str());
    }
    if (fault) {
      const double* arg[2] = {&t, u.data()};
      double* res[1] = {ua.data()};
      fault->call(arg, res);
    } else {
      ua = u;
    }
    log.x_measured.row(k) = xm.transpose();
    log.u_command.row(k) = u.transpose();
    log.u_applied.row(k) = ua.transpose();
    log.diagnostics.row(k) = d.transpose();
    plant.advance(ua, dt);
  }
  log.t[steps] = t0 + steps * dt;
  log.x.row(steps) = plant.x().transpose();
  log.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return log;
}

}  // namespace gpsafe
