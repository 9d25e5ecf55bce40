#include "gpsafe/episode.hpp"

#include <chrono>
#include <climits>
#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

#include "gpsafe/cholesky.hpp"
#include "gpsafe/interrupt.hpp"

namespace gpsafe {

namespace {

void require(bool ok, const std::string& msg) {
  if (!ok) throw std::invalid_argument("run_episode: " + msg);
}

}  // namespace

EpisodeLog run_episode(CvodePlant& plant, const CompiledFunction& policy, const CompiledFunction* fault,
                       const std::vector<StructuredGP*>& gps, const Eigen::VectorXd& x0, double t0, double dt,
                       int steps, const RowMatrixXd& noise, const Eigen::VectorXd& s0, const CompiledFunction* learn,
                       int fault_substeps) {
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
  const bool stateful = policy.n_in() == 4;
  require((policy.n_in() == 3 && policy.n_out() == 2) || (policy.n_in() == 4 && policy.n_out() == 3),
          "the policy must map (x, t, g) to (u, diagnostics), or (x, t, g, s) to (u, diagnostics, s_next)");
  require(policy.numel_in(2) == G, "the policy's GP input has " + std::to_string(policy.numel_in(2)) +
                                       " entries, the GPs give " + std::to_string(G));
  long long S = 0;
  if (stateful) {
    S = policy.numel_in(3);
    require(S >= 1, "the policy's controller state s must have at least one entry");
    policy.require_shape("run_episode: the policy (x, t, g, s) -> (u, diagnostics, s_next)", {n, 1, G, S}, {m, -1, S});
    require(s0.size() == S,
            "s0 has " + std::to_string(s0.size()) + " entries, the policy's controller state " + std::to_string(S));
  } else {
    policy.require_shape("run_episode: the policy (x, t, g) -> (u, diagnostics)", {n, 1, G}, {m, -1});
    require(s0.size() == 0, "s0 must be empty: the policy (x, t, g) has no controller state");
  }
  require(s0.allFinite(), "s0 must be finite");
  if (fault) fault->require_shape("run_episode: the fault model (t, u) -> u", {1, m}, {m});
  require(fault_substeps >= 1 && fault_substeps <= (1 << 20),
          "fault_substeps must be in [1, 2^20], got " + std::to_string(fault_substeps));
  require(fault_substeps == 1 || fault, "fault_substeps > 1 needs a fault model");
  const long long K = static_cast<long long>(gps.size());
  long long n_points = 0;  // entries of the learner's points output: sum over GPs of n + W_j + 1
  if (learn) {
    require(K >= 1, "a learner needs at least one GP to learn into");
    for (const auto* gp : gps) n_points += n + (gp->weighted() ? gp->n_parts() : 0) + 1;
    require(learn->n_in() == 4 && learn->n_out() == 2,
            "the learner must map (x, t, s, u_prev) to (flags, points), it has " + std::to_string(learn->n_in()) +
                " inputs and " + std::to_string(learn->n_out()) + " outputs");
    require(learn->numel_out(0) == K, "the learner gives " + std::to_string(learn->numel_out(0)) +
                                          " flags, expected one per GP (" + std::to_string(K) + ")");
    require(learn->numel_out(1) == n_points, "the learner gives " + std::to_string(learn->numel_out(1)) +
                                                 " point entries, the GPs need " + std::to_string(n_points) +
                                                 " (per GP: x (n), its weights (n_parts if weighted, else 0), y (1))");
    learn->require_shape("run_episode: the learner (x, t, s, u_prev) -> (flags, points)", {n, 1, S, m}, {K, n_points});
  }
  const bool noisy = noise.size() > 0;
  if (noisy) require(noise.rows() == steps && noise.cols() == n, "noise must be steps x n");
  require(x0.size() == n, "x0 has " + std::to_string(x0.size()) + " entries, expected " + std::to_string(n));
  require(noise.allFinite(), "noise must be finite");

  // Held for the whole run: another thread's plant.advance()/reset() or GP add()/remove()/fit()
  // gets ConcurrentUse instead of reallocating what this loop reads. A learning episode writes
  // its GPs, so it holds them exclusively: then another thread's predictions are refused too.
  const auto plant_lease = plant.lease("run_episode");
  std::vector<UseGuard::Lease> gp_leases;
  for (auto* gp : gps)
    gp_leases.push_back(learn ? gp->exclusive_lease("run_episode (learning)") : gp->read_lease("run_episode"));

  const int D = static_cast<int>(policy.numel_out(1));
  EpisodeLog log;
  log.t.resize(steps + 1);
  log.x.resize(steps + 1, n);
  log.x_measured.resize(steps, n);
  log.u_command.resize(steps, m);
  log.u_applied.resize(steps, m);
  log.diagnostics.resize(steps, D);
  log.controller_state.resize(steps + 1, S);
  log.controller_state.row(0) = s0.transpose();
  log.learned.setZero(steps, K);

  Eigen::VectorXd xm(n), g(G), u(m), ua(m), d(D), mean, s = s0, s_next(S), flags(learn ? K : 0),
                                                        points(learn ? n_points : 0);
  Eigen::MatrixXd cov, u_sub(m, fault ? fault_substeps : 0);
  // GPs whose posterior covariance equals an earlier GP's at every x (one data set, other
  // targets): their covariance is that GP's of the same step, and their mean comes from that
  // GP's cross-covariances (the same kernel values): only alpha is their own. Not in a learning
  // episode (the learner may add to one GP and not the other).
  std::vector<int> twin(gps.size(), -1);
  std::vector<Eigen::MatrixXd> covs(gps.size()), crosses(gps.size());
  std::vector<char> has_twin(gps.size(), 0);
  if (!learn)
    for (size_t j = 1; j < gps.size(); ++j)
      for (size_t i = 0; i < j && twin[j] < 0; ++i)
        if (twin[i] < 0 && gps[j]->same_posterior_covariance(*gps[i])) {
          twin[j] = static_cast<int>(i);
          has_twin[i] = 1;
        }
  double t = t0;
  auto fail = [&](const std::string& what, int k, const char* detail = nullptr) {
    std::ostringstream msg;
    msg << "run_episode: " << what << " at step " << k << " (t = " << t << ")";
    if (detail) msg << ": " << detail;
    throw std::runtime_error(msg.str());
  };
  const auto start = std::chrono::steady_clock::now();
  plant.reset(x0, t0);
  for (int k = 0; k < steps; ++k) {
    if (k % 64 == 0) poll_interrupt();
    t = t0 + k * dt;
    log.t[k] = t;
    log.x.row(k) = plant.x().transpose();
    xm = log.x.row(k).transpose();
    if (noisy) xm += noise.row(k).transpose();
    if (learn && k > 0) {
      // ua still holds the input applied over step k - 1
      const double* arg[4] = {xm.data(), &t, s.data(), ua.data()};
      double* res[2] = {flags.data(), points.data()};
      learn->call(arg, res);
      long long o = 0;
      for (long long j = 0; j < K; ++j) {
        StructuredGP& gp = *gps[j];
        const int W = gp.weighted() ? gp.n_parts() : 0;
        if (!std::isfinite(flags[j])) fail("the learner returned a non-finite flag for GP " + std::to_string(j), k);
        if (flags[j] > 0.5) {
          const std::string what = "the point the learner gave for GP " + std::to_string(j) + " could not be added";
          try {
            gp.add(points.segment(o, n), points.segment(o + n, W), points[o + n + W]);
          } catch (const NotPositiveDefinite& e) {
            fail(what, k, e.what());
          } catch (const std::invalid_argument& e) {
            fail(what, k, e.what());
          } catch (const std::overflow_error& e) {
            fail(what, k, e.what());
          }
          log.learned(k, j) = 1;
        }
        o += n + W + 1;
      }
    }
    long long o = 0;
    for (size_t j = 0; j < gps.size(); ++j) {
      const StructuredGP* gp = gps[j];
      if (twin[j] >= 0) {
        const auto i = static_cast<size_t>(twin[j]);
        gp->parts_mean_of_cross(crosses[i], mean);
        cov = covs[i];
      } else {
        gp->parts_posterior(xm, mean, cov, has_twin[j] ? &crosses[j] : nullptr);
        covs[j] = cov;
      }
      const int P = gp->n_parts();
      g.segment(o, P) = mean;
      g.segment(o + P, P * P) = Eigen::Map<const Eigen::VectorXd>(cov.data(), P * P);
      o += P + P * P;
    }
    if (stateful) {
      const double* arg[4] = {xm.data(), &t, g.data(), s.data()};
      double* res[3] = {u.data(), d.data(), s_next.data()};
      policy.call(arg, res);
    } else {
      const double* arg[3] = {xm.data(), &t, g.data()};
      double* res[2] = {u.data(), d.data()};
      policy.call(arg, res);
    }
    if (!u.allFinite()) fail("the policy returned a non-finite input", k);
    if (!s_next.allFinite()) fail("the policy returned a non-finite controller state", k);
    if (fault && fault_substeps > 1) {
      // the fault varying within the step: the command held, the fault model evaluated at the
      // midpoint of each sub-step (column j of u_sub); ua logs their mean, the input over the step
      for (int j = 0; j < fault_substeps; ++j) {
        const double tj = t + (j + 0.5) * (dt / fault_substeps);
        const double* arg[2] = {&tj, u.data()};
        double* res[1] = {u_sub.col(j).data()};
        fault->call(arg, res);
      }
      ua = u_sub.rowwise().mean();
    } else if (fault) {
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
    if (stateful) {
      s.swap(s_next);
      log.controller_state.row(k + 1) = s.transpose();
    }
    if (fault && fault_substeps > 1) {
      for (int j = 0; j < fault_substeps; ++j) plant.advance(u_sub.col(j), dt / fault_substeps);
    } else {
      plant.advance(ua, dt);
    }
  }
  log.t[steps] = t0 + steps * dt;
  log.x.row(steps) = plant.x().transpose();
  log.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return log;
}

}  // namespace gpsafe
