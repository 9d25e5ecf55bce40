// A whole closed-loop episode inside the C++ core, with no Python per step:
//   measured x = x + noise[k]  ->  (online learning: new GP points)  ->  GP posteriors at the
//   measured x  ->  compiled policy (barrier terms + filter, one CasADi-generated function, with
//   an optional controller state s carried from step to step)  ->  compiled fault model  ->  CVODE.
// The Python loop (gpsafe.sim.simulate) stays for user-written controllers and gives the same
// trajectory; this path is for long or many runs. Controller state and learning exist so that a
// composed safe controller (integrators, counters, the learner's bookkeeping) runs here too.
#pragma once

#include <Eigen/Dense>
#include <vector>

#include "gpsafe/compiled_function.hpp"
#include "gpsafe/cvode_plant.hpp"
#include "gpsafe/gp.hpp"

namespace gpsafe {

struct EpisodeLog {
  Eigen::VectorXd t;                 // steps + 1 sample instants
  RowMatrixXd x;                     // (steps + 1) x n true states
  RowMatrixXd x_measured;            // steps x n, what the controller saw
  RowMatrixXd u_command, u_applied;  // steps x m
  RowMatrixXd diagnostics;           // steps x D, the policy's second output
  RowMatrixXd controller_state;      // (steps + 1) x S: row 0 = s0, row k + 1 = s after step k
  Eigen::Matrix<int, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> learned;  // steps x K points added
  double seconds = 0.0;                                                         // wall time of the loop
};

// policy: (x[n], t[1], g[G]) -> (u[m], diagnostics[D]), where g stacks, for each GP, the joint
// posterior of its parts at the measured x: mean (P) then covariance (P x P, column-major).
// Or, with controller state (S >= 1 entries, s0 of size S, empty s0 for the first form):
//   policy: (x[n], t[1], g[G], s[S]) -> (u[m], diagnostics[D], s_next[S]); step k gets s_k.
// fault (may be null): (t[1], u[m]) -> applied u[m]. noise: steps x n (or empty for none).
// fault_substeps (1: the fault model at the control instant t_k, its output held over the step):
// N > 1 lets the fault vary within the step: the plant advances N sub-steps of dt / N, each with
// fault(t_k + (j + 1/2) dt / N, u_k) (the command u_k held); u_applied logs their mean.
// learn (may be null): (x[n], t[1], s[S], u_prev[m]) -> (flags[K], points[sum_j n + W_j + 1]),
// K = gps.size(), W_j = n_parts of GP j if it is weighted, else 0 (S = 0 without state). At the
// start of each step k >= 1, before the posteriors: x measured, s = s_k, u_prev = applied u of
// step k - 1; for each j with flags[j] > 0.5 the segment [x_j, w_j, y_j] of points is added to
// GP j, so it already shapes step k. Points stay in the GPs (also when a later step fails).
// Throws std::invalid_argument before the first step when a function's inputs/outputs or s0 do
// not match these shapes, std::runtime_error naming the step when the policy returns NaN/Inf
// (input or state), the learner a non-finite flag, a point cannot be added, or the plant fails.
// Threading: holds the plant exclusively for the whole run, and each GP shared (or exclusively
// with learn: then any call from another thread, predictions included, is refused) — a
// conflicting call from another thread gets ConcurrentUse, including a second episode on the
// same plant; policy, learn and fault are called from this thread only (ConcurrentUse if another
// thread calls them meanwhile). Polls poll_interrupt() every 64 steps.
EpisodeLog run_episode(CvodePlant& plant, const CompiledFunction& policy, const CompiledFunction* fault,
                       const std::vector<StructuredGP*>& gps, const Eigen::VectorXd& x0, double t0, double dt,
                       int steps, const RowMatrixXd& noise, const Eigen::VectorXd& s0 = Eigen::VectorXd(),
                       const CompiledFunction* learn = nullptr, int fault_substeps = 1);

}  // namespace gpsafe
