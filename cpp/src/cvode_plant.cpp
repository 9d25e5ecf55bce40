#include "gpsafe/cvode_plant.hpp"

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>
#include <sunnonlinsol/sunnonlinsol_fixedpoint.h>

#include <cmath>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <utility>

namespace gpsafe {

namespace {

void check(int flag, const char* what) {
  if (flag < 0) {
    char* name = CVodeGetReturnFlagName(flag);
    std::string msg = std::string("CVODE ") + what + " failed: " + (name ? name : "unknown flag");
    std::free(name);
    throw std::runtime_error(msg);
  }
}

template <typename T>
T* require_ptr(T* p, const char* what) {
  if (!p) throw std::runtime_error(std::string("SUNDIALS: could not create ") + what);
  return p;
}

}  // namespace

struct CvodePlant::Impl {
  SUNContext ctx = nullptr;
  N_Vector y = nullptr;
  SUNMatrix A = nullptr;
  SUNLinearSolver LS = nullptr;
  SUNNonlinearSolver NLS = nullptr;
  void* mem = nullptr;
  bool initialised = false;
  bool rhs_nonfinite = false;
  std::exception_ptr callback_error;  // an exception in a callback, rethrown after CVode returns
  ~Impl() {
    if (mem) CVodeFree(&mem);
    if (LS) SUNLinSolFree(LS);
    if (NLS) SUNNonlinSolFree(NLS);
    if (A) SUNMatDestroy(A);
    if (y) N_VDestroy(y);
    if (ctx) SUNContext_Free(&ctx);
  }
};

namespace {

struct Callbacks {
  static int rhs(realtype /*t*/, N_Vector y, N_Vector ydot, void* user) {
    auto* self = static_cast<CvodePlant*>(user);
    return CvodePlant::rhs_callback(0.0, y, ydot, self);
  }
};

}  // namespace

int CvodePlant::rhs_callback(double /*t*/, void* yv, void* ydotv, void* selfv) {
  auto* self = static_cast<CvodePlant*>(selfv);
  N_Vector y = static_cast<N_Vector>(yv), ydot = static_cast<N_Vector>(ydotv);
  const double* arg[3] = {N_VGetArrayPointer(y), self->u_.data(), self->p_.data()};
  double* res[1] = {N_VGetArrayPointer(ydot)};
  try {  // never let an exception unwind through CVODE's C frames
    self->rhs_->call(arg, res);
  } catch (...) {
    self->impl_->callback_error = std::current_exception();
    return -1;  // unrecoverable
  }
  for (int i = 0; i < self->n_; ++i)
    if (!std::isfinite(res[0][i])) {
      self->impl_->rhs_nonfinite = true;
      return 1;  // recoverable: CVODE retries with a smaller step, then gives up
    }
  return 0;
}

namespace {

int jac_callback(realtype /*t*/, N_Vector y, N_Vector /*fy*/, SUNMatrix J, void* user, N_Vector, N_Vector, N_Vector);

}  // namespace

CvodePlant::CvodePlant(std::shared_ptr<const CompiledFunction> rhs, std::shared_ptr<const CompiledFunction> jac_x,
                       const Eigen::VectorXd& params, CvodeOptions options)
    : rhs_(std::move(rhs)), jac_(std::move(jac_x)), opt_(options), impl_(std::make_unique<Impl>()) {
  if (!rhs_) throw std::invalid_argument("CvodePlant: no right-hand side");
  if (rhs_->n_in() != 3 || rhs_->n_out() != 1)
    throw std::invalid_argument("CvodePlant: the right-hand side must map (x, u, p) to xdot");
  const long long n = rhs_->numel_in(0), m = rhs_->numel_in(1), np = rhs_->numel_in(2);
  if (n < 1 || n > (1 << 20) || m > (1 << 20))
    throw std::invalid_argument("CvodePlant: implausible state/input sizes " + std::to_string(n) + ", " +
                                std::to_string(m));
  rhs_->require_shape("CvodePlant: the right-hand side", {n, m, np}, {n});
  if (jac_) jac_->require_shape("CvodePlant: the Jacobian", {n, m, np}, {n * n});
  n_ = static_cast<int>(n);
  m_ = static_cast<int>(m);
  if (!(opt_.rtol > 0) || !std::isfinite(opt_.rtol) || !(opt_.atol > 0) || !std::isfinite(opt_.atol) ||
      opt_.max_steps <= 0 || !(opt_.max_step >= 0) || !std::isfinite(opt_.max_step))
    throw std::invalid_argument(
        "CvodePlant: rtol and atol must be finite and > 0, max_steps > 0, max_step finite and >= 0");
  u_ = Eigen::VectorXd::Zero(m_);
  set_params(params);

  Impl& s = *impl_;
  check(SUNContext_Create(nullptr, &s.ctx), "SUNContext_Create");
  s.y = require_ptr(N_VNew_Serial(n_, s.ctx), "N_Vector");
  // fused vector operations (one call for a linear combination instead of one per term): the same
  // arithmetic in the same order, fewer calls per internal step; CVODE's work vectors are clones
  // of y, so they inherit them
  check(N_VEnableFusedOps_Serial(s.y, SUNTRUE), "N_VEnableFusedOps_Serial");
  N_VConst(0.0, s.y);
  s.mem = require_ptr(CVodeCreate(opt_.bdf ? CV_BDF : CV_ADAMS, s.ctx), "CVODE memory");
  check(CVodeInit(s.mem, Callbacks::rhs, 0.0, s.y), "CVodeInit");
  check(CVodeSetUserData(s.mem, this), "CVodeSetUserData");
  check(CVodeSStolerances(s.mem, opt_.rtol, opt_.atol), "CVodeSStolerances");
  check(CVodeSetMaxNumSteps(s.mem, opt_.max_steps), "CVodeSetMaxNumSteps");
  if (opt_.max_step > 0) check(CVodeSetMaxStep(s.mem, opt_.max_step), "CVodeSetMaxStep");
  if (opt_.bdf) {  // stiff: Newton iterations with a dense LU of the exact (or DQ) Jacobian
    s.A = require_ptr(SUNDenseMatrix(n_, n_, s.ctx), "dense matrix");
    s.LS = require_ptr(SUNLinSol_Dense(s.y, s.A, s.ctx), "dense linear solver");
    check(CVodeSetLinearSolver(s.mem, s.LS, s.A), "CVodeSetLinearSolver");
    if (jac_) check(CVodeSetJacFn(s.mem, jac_callback), "CVodeSetJacFn");
  } else {  // non-stiff Adams: fixed-point iterations, no Jacobian or linear algebra per step
    s.NLS = require_ptr(SUNNonlinSol_FixedPoint(s.y, 0, s.ctx), "fixed-point solver");
    check(CVodeSetNonlinearSolver(s.mem, s.NLS), "CVodeSetNonlinearSolver");
  }
}

CvodePlant::~CvodePlant() = default;

namespace {

int jac_callback(realtype /*t*/, N_Vector y, N_Vector /*fy*/, SUNMatrix J, void* user, N_Vector, N_Vector, N_Vector) {
  return static_cast<CvodePlant*>(user)->jacobian_callback(N_VGetArrayPointer(y), SM_DATA_D(J));
}

}  // namespace

int CvodePlant::jacobian_callback(const double* x, double* dense_colmajor) {
  try {  // never let an exception unwind through CVODE's C frames
    return jacobian_into(x, dense_colmajor) ? 0 : 1;
  } catch (...) {
    impl_->callback_error = std::current_exception();
    return -1;
  }
}

bool CvodePlant::jacobian_into(const double* x, double* dense_colmajor) const {
  const double* arg[3] = {x, u_.data(), p_.data()};
  double* res[1] = {dense_colmajor};
  jac_->call(arg, res);
  for (long long i = 0; i < static_cast<long long>(n_) * n_; ++i)
    if (!std::isfinite(dense_colmajor[i])) return false;
  return true;
}

void CvodePlant::set_params(const Eigen::VectorXd& p) {
  const auto held = lease("set_params");
  if (p.size() != rhs_->numel_in(2))
    throw std::invalid_argument("CvodePlant: expected " + std::to_string(rhs_->numel_in(2)) + " parameters, got " +
                                std::to_string(p.size()));
  if (!p.allFinite()) throw std::invalid_argument("CvodePlant: parameters contain NaN or Inf");
  p_ = p;
}

Eigen::VectorXd CvodePlant::x() const {
  const auto held = guard_.exclusive("x: CvodePlant");  // lease("x") without building the message per call
  return Eigen::Map<const Eigen::VectorXd>(N_VGetArrayPointer(impl_->y), n_);
}

void CvodePlant::reset(const Eigen::VectorXd& x0, double t0) {
  const auto held = lease("reset");
  if (x0.size() != n_)
    throw std::invalid_argument("reset: x0 has " + std::to_string(x0.size()) + " entries, expected " +
                                std::to_string(n_));
  if (!x0.allFinite() || !std::isfinite(t0)) throw std::invalid_argument("reset: x0 and t0 must be finite");
  Eigen::Map<Eigen::VectorXd>(N_VGetArrayPointer(impl_->y), n_) = x0;
  t_ = t0;
  impl_->initialised = true;
}

Eigen::VectorXd CvodePlant::advance(const Eigen::VectorXd& u, double dt) {
  // the lease first: another thread's episode may hold the plant before its reset, and the
  // state below is theirs to write
  const auto held = guard_.exclusive("advance: CvodePlant");  // lease("advance"), message not built per call
  if (!impl_->initialised) throw std::logic_error("advance: call reset(x0) first");
  if (u.size() != m_)
    throw std::invalid_argument("advance: u has " + std::to_string(u.size()) + " entries, expected " +
                                std::to_string(m_));
  if (!u.allFinite()) throw std::invalid_argument("advance: u contains NaN or Inf");
  if (!(dt > 0) || !std::isfinite(dt)) throw std::invalid_argument("advance: dt must be finite and > 0");
  Impl& s = *impl_;
  const double t_end = t_ + dt;
  if (!(t_end > t_) || !std::isfinite(t_end)) {
    std::ostringstream msg;
    msg << "advance: dt = " << dt << " is below the resolution of t = " << t_;
    throw std::invalid_argument(msg.str());
  }
  u_ = u;
  const Eigen::VectorXd x_start = x();
  s.rhs_nonfinite = false;
  s.callback_error = nullptr;
  check(CVodeReInit(s.mem, t_, s.y), "CVodeReInit");
  check(CVodeSetStopTime(s.mem, t_end), "CVodeSetStopTime");
  double t_ret = t_;
  const int flag = CVode(s.mem, t_end, s.y, &t_ret, CV_NORMAL);
  long nst = 0;
  CVodeGetNumSteps(s.mem, &nst);
  n_steps_ += nst;
  if (flag < 0) {
    Eigen::Map<Eigen::VectorXd>(N_VGetArrayPointer(s.y), n_) = x_start;  // leave the plant where it was
    if (s.callback_error) std::rethrow_exception(std::exchange(s.callback_error, nullptr));
    std::ostringstream msg;
    msg << "CVODE could not integrate from t=" << t_ << " to " << t_end;
    if (s.rhs_nonfinite) msg << ": the right-hand side returned NaN/Inf";
    char* name = CVodeGetReturnFlagName(flag);
    msg << " (" << (name ? name : "?") << ")";
    std::free(name);
    throw std::runtime_error(msg.str());
  }
  t_ = t_end;
  const Eigen::VectorXd xe = Eigen::Map<const Eigen::VectorXd>(N_VGetArrayPointer(s.y), n_);
  if (!xe.allFinite()) throw std::runtime_error("CVODE returned a non-finite state at t=" + std::to_string(t_));
  return xe;
}

Eigen::VectorXd CvodePlant::xdot(const Eigen::VectorXd& x, const Eigen::VectorXd& u) const {
  if (x.size() != n_ || u.size() != m_) throw std::invalid_argument("xdot: wrong sizes of x or u");
  const auto held = lease("xdot");
  Eigen::VectorXd out(n_);
  const double* arg[3] = {x.data(), u.data(), p_.data()};
  double* res[1] = {out.data()};
  rhs_->call(arg, res);
  return out;
}

}  // namespace gpsafe
