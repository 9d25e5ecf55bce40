// A whole closed-loop episode inside the C++ core, with no Python per step:
//   measured x = x + noise[k]  ->  GP posteriors at the measured x  ->  compiled policy
//   (barrier terms + filter, one CasADi-generated function)  ->  compiled fault model  ->  CVODE plant.
// The Python loop (gpsafe.sim.simulate) stays for user-written controllers and gives the same
// trajectory; this path is for long or many runs.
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
  double seconds = 0.0;              // wall time of the loop
};

// policy: (x[n], t[1], g[G]) -> (u[m], diagnostics[D]), where g stacks, for each GP, the joint
// posterior of its parts at the measured x: mean (P) then covariance (P x P, column-major).
// fault (may be null): (t[1], u[m]) -> applied u[m]. noise: steps x n (or empty for none).
// Throws std::invalid_argument before the first step when a function's inputs/outputs do not
// match these shapes, std::runtime_error naming the step when the policy returns NaN/Inf or
// the plant fails.
// Threading: holds the plant exclusively and each GP shared for the whole run (ConcurrentUse
// for a conflicting call from another thread, including a second episode on the same plant);
// policy and fault are called from this thread only (ConcurrentUse if another thread calls
// them meanwhile). Polls poll_interrupt() every 64 steps.
EpisodeLog run_episode(CvodePlant& plant, const CompiledFunction& policy, const CompiledFunction* fault,
                       const std::vector<const StructuredGP*>& gps, const Eigen::VectorXd& x0, double t0, double dt,
                       int steps, const RowMatrixXd& noise);

}  // namespace gpsafe
