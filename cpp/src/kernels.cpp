#include "gpsafe/kernels.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

namespace gpsafe {

SEKernel::SEKernel(const Eigen::VectorXd& length_scales, double signal_std)
    : length_scales_(length_scales), signal_std_(signal_std) {
  if (length_scales_.size() == 0) throw std::invalid_argument("SEKernel: need at least one length-scale");
  for (Eigen::Index i = 0; i < length_scales_.size(); ++i) {
    const double l = length_scales_[i];
    if (!std::isfinite(l) || l <= 0.0)
      throw std::invalid_argument("SEKernel: length-scale " + std::to_string(i) + " must be finite and > 0, got " +
                                  std::to_string(l));
  }
  if (!std::isfinite(signal_std_) || signal_std_ <= 0.0)
    throw std::invalid_argument("SEKernel: signal std must be finite and > 0, got " + std::to_string(signal_std_));
  // The kernel works with sf^2: it must neither overflow (an infinite prior variance made the
  // jitter escalation loop forever) nor underflow to zero.
  if (!std::isfinite(variance()) || !(variance() > 0.0)) {
    std::ostringstream msg;
    msg << "SEKernel: the signal variance sf^2 = " << signal_std_ << "^2 is not a finite positive double";
    throw std::invalid_argument(msg.str());
  }
}

void SEKernel::check_pair(const Eigen::Ref<const Eigen::VectorXd>& a, const Eigen::Ref<const Eigen::VectorXd>& b,
                          const char* where) const {
  if (a.size() != dim() || b.size() != dim())
    throw std::invalid_argument(std::string("SEKernel.") + where + ": a and b must have " + std::to_string(dim()) +
                                " entries each, got " + std::to_string(a.size()) + " and " + std::to_string(b.size()));
  if (!a.allFinite() || !b.allFinite())
    throw std::invalid_argument(std::string("SEKernel.") + where + ": a and b must not contain NaN or Inf");
}

Eigen::VectorXd SEKernel::log_params() const {
  Eigen::VectorXd theta(n_params());
  theta.head(dim()) = length_scales_.array().log().matrix();
  theta[dim()] = std::log(signal_std_);
  return theta;
}

void SEKernel::set_log_params(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  if (theta.size() != n_params())
    throw std::invalid_argument("SEKernel: expected " + std::to_string(n_params()) + " log-parameters, got " +
                                std::to_string(theta.size()));
  *this = SEKernel(theta.head(dim()).array().exp().matrix(), std::exp(theta[dim()]));
}

double SEKernel::operator()(const Eigen::Ref<const Eigen::VectorXd>& a,
                            const Eigen::Ref<const Eigen::VectorXd>& b) const {
  check_pair(a, b, "__call__");
  const double r2 = ((a - b).array() / length_scales_.array()).square().sum();
  return variance() * std::exp(-0.5 * r2);
}

Eigen::MatrixXd SEKernel::scale(const Eigen::Ref<const RowMatrixXd>& X) const {
  if (X.cols() != dim())
    throw std::invalid_argument("SEKernel: inputs have " + std::to_string(X.cols()) + " columns, kernel has " +
                                std::to_string(dim()));
  return (X.transpose().array().colwise() / length_scales_.array()).matrix();
}

void SEKernel::cross_scaled(const Eigen::Ref<const Eigen::MatrixXd>& Xs, const Eigen::Ref<const Eigen::VectorXd>& qs,
                            Eigen::Ref<Eigen::VectorXd> out) const {
  // The squared distances first, then exp on a plain array: Eigen vectorises that exp (it does
  // not through the partial reduction, which falls back to one scalar libm exp per point).
  const double sf2 = variance();
  const Eigen::Index n = Xs.cols();
  // In one and two dimensions (the thesis plants) the squared distances in a plain loop: Eigen's
  // column-wise squaredNorm runs a generic reduction per column, most of this function's time.
  // The loop repeats the reduction's arithmetic exactly, hence the same bits (pinned against the
  // Eigen expression by test_kernels.cpp): d0^2, then d1^2 added, which GCC contracts to one
  // fused multiply-add when the target has FMA. Elsewhere (another compiler, no FMA) the Eigen
  // expression itself.
  if (Xs.rows() == 1) {
    const double q0 = qs[0];
    for (Eigen::Index j = 0; j < n; ++j) {
      const double d0 = Xs(0, j) - q0;
      out[j] = d0 * d0;
    }
#if defined(__FMA__) && defined(__GNUC__) && !defined(__clang__)
  } else if (Xs.rows() == 2) {
    const double q0 = qs[0], q1 = qs[1];
    for (Eigen::Index j = 0; j < n; ++j) {
      const double d0 = Xs(0, j) - q0, d1 = Xs(1, j) - q1;
      out[j] = std::fma(d1, d1, d0 * d0);
    }
#endif
  } else {
    out = (Xs.colwise() - qs).colwise().squaredNorm().transpose();
  }
  out = sf2 * (-0.5 * out.array()).exp();
}

Eigen::MatrixXd SEKernel::matrix(const Eigen::Ref<const RowMatrixXd>& A, const Eigen::Ref<const RowMatrixXd>& B) const {
  if (!A.allFinite() || !B.allFinite())
    throw std::invalid_argument("SEKernel.matrix: A and B must not contain NaN or Inf");
  const Eigen::MatrixXd As = scale(A), Bs = scale(B);
  Eigen::MatrixXd K(A.rows(), B.rows());
  for (Eigen::Index j = 0; j < B.rows(); ++j) cross_scaled(As, Bs.col(j), K.col(j));
  return K;
}

Eigen::VectorXd SEKernel::gradient(const Eigen::Ref<const Eigen::VectorXd>& a,
                                   const Eigen::Ref<const Eigen::VectorXd>& b) const {
  check_pair(a, b, "gradient");
  Eigen::VectorXd g(n_params());
  const Eigen::ArrayXd s2 = ((a - b).array() / length_scales_.array()).square();
  const double k = variance() * std::exp(-0.5 * s2.sum());
  g.head(dim()) = (k * s2).matrix();
  g[dim()] = 2.0 * k;
  return g;
}

}  // namespace gpsafe
