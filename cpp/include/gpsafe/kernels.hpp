// Squared-exponential kernel with ARD length-scales (thesis (2.5)).
//
// k(x, x') = sf^2 exp(-1/2 sum_d (x_d - x'_d)^2 / l_d^2). The noise term of (2.5) is not
// part of the kernel: it belongs to the likelihood and lives in the GP (gp.hpp).
#pragma once

#include <Eigen/Dense>
#include <vector>

namespace gpsafe {

using RowMatrixXd = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

class SEKernel {
 public:
  SEKernel() = default;
  // Throws std::invalid_argument unless every length-scale and sf are finite and > 0 and sf^2
  // is a finite positive double.
  SEKernel(const Eigen::VectorXd& length_scales, double signal_std);

  int dim() const { return static_cast<int>(length_scales_.size()); }
  int n_params() const { return dim() + 1; }
  const Eigen::VectorXd& length_scales() const { return length_scales_; }
  double signal_std() const { return signal_std_; }
  double variance() const { return signal_std_ * signal_std_; }

  // Log-parameters in the order [log l_1 .. log l_d, log sf].
  Eigen::VectorXd log_params() const;
  void set_log_params(const Eigen::Ref<const Eigen::VectorXd>& theta);

  // k(a, b); a and b must have dim() finite entries (std::invalid_argument otherwise).
  double operator()(const Eigen::Ref<const Eigen::VectorXd>& a, const Eigen::Ref<const Eigen::VectorXd>& b) const;
  // Gram/cross matrix between the rows of A (n x d) and the rows of B (m x d).
  Eigen::MatrixXd matrix(const Eigen::Ref<const RowMatrixXd>& A, const Eigen::Ref<const RowMatrixXd>& B) const;
  // Scaled inputs: column j is row j of X divided elementwise by the length-scales.
  Eigen::MatrixXd scale(const Eigen::Ref<const RowMatrixXd>& X) const;
  // k(x_j, q) for every column x_j of scaled inputs Xs (d x n), q already scaled.
  void cross_scaled(const Eigen::Ref<const Eigen::MatrixXd>& Xs, const Eigen::Ref<const Eigen::VectorXd>& qs,
                    Eigen::Ref<Eigen::VectorXd> out) const;
  // d k(a, b) / d log-params, in the order of log_params(); sizes checked as for operator().
  Eigen::VectorXd gradient(const Eigen::Ref<const Eigen::VectorXd>& a,
                           const Eigen::Ref<const Eigen::VectorXd>& b) const;

 private:
  void check_pair(const Eigen::Ref<const Eigen::VectorXd>& a, const Eigen::Ref<const Eigen::VectorXd>& b,
                  const char* where) const;
  Eigen::VectorXd length_scales_;
  double signal_std_ = 1.0;
};

}  // namespace gpsafe
