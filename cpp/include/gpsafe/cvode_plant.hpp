// The true plant integrated by SUNDIALS CVODE on a compiled right-hand side xdot = F(x, u, p),
// with the input held constant (zero-order hold) over each advance() and the integrator
// restarted at every sample instant, where the input is discontinuous.
#pragma once

#include <Eigen/Dense>
#include <exception>
#include <memory>
#include <string>

#include "gpsafe/compiled_function.hpp"
#include "gpsafe/use_guard.hpp"

namespace gpsafe {

struct CvodeOptions {
  double rtol = 1e-12;  // defaults keep the thesis plants within ~1e-9 of a tight reference
  double atol = 1e-12;
  long max_steps = 100000;  // per advance()
  double max_step = 0.0;    // 0: no limit
  bool bdf = false;         // false: Adams + fixed-point (non-stiff); true: BDF + Newton, dense LU (stiff)
};

// Threading: one integrator state. Every method that touches it takes the plant exclusively
// (re-entrant within one thread), so a second thread (a second episode, a Python loop while an
// episode runs) gets ConcurrentUse instead of an interleaved, wrong trajectory.
class CvodePlant {
 public:
  // rhs: (x, u, p) -> xdot; jac_x (may be null): (x, u, p) -> dF/dx, used by the Newton solver.
  CvodePlant(std::shared_ptr<const CompiledFunction> rhs, std::shared_ptr<const CompiledFunction> jac_x,
             const Eigen::VectorXd& params, CvodeOptions options = {});
  ~CvodePlant();
  CvodePlant(const CvodePlant&) = delete;
  CvodePlant& operator=(const CvodePlant&) = delete;

  int n_states() const { return n_; }
  int n_inputs() const { return m_; }
  int n_params() const { return static_cast<int>(p_.size()); }
  double t() const { return t_; }
  Eigen::VectorXd x() const;
  const Eigen::VectorXd& params() const { return p_; }
  void set_params(const Eigen::VectorXd& p);
  const CvodeOptions& options() const { return opt_; }

  void reset(const Eigen::VectorXd& x0, double t0);
  // Integrate over [t, t + dt] with u held; returns x(t + dt). Throws on bad input or failure.
  Eigen::VectorXd advance(const Eigen::VectorXd& u, double dt);
  // The right-hand side itself (for tests and for finite-difference data).
  Eigen::VectorXd xdot(const Eigen::VectorXd& x, const Eigen::VectorXd& u) const;

  long steps() const { return n_steps_; }  // internal CVODE steps since construction

  // Holds the plant for this thread until released (a whole episode); re-entrant.
  UseGuard::Lease lease(const std::string& who) const { return guard_.exclusive(who + ": CvodePlant"); }

  // Callback plumbing (public for the C callbacks; not part of the API).
  static int rhs_callback(double t, void* y, void* ydot, void* self);
  bool jacobian_into(const double* x, double* dense_colmajor) const;
  int jacobian_callback(const double* x, double* dense_colmajor);  // 0 ok, 1 recoverable, -1 error

 private:
  struct Impl;
  std::shared_ptr<const CompiledFunction> rhs_, jac_;
  CvodeOptions opt_;
  int n_ = 0, m_ = 0;
  Eigen::VectorXd p_, u_;
  double t_ = 0.0;
  long n_steps_ = 0;
  std::unique_ptr<Impl> impl_;
  UseGuard guard_;
};

}  // namespace gpsafe
