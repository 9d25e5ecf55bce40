// Exact Gaussian-process regression with a structured (compound) kernel.
//
// The kernel between training inputs (x, w) and (x', w') is
//     k((x,w),(x',w')) = sum_p w_p w'_p k_p(x, x'),
// one squared-exponential part k_p per weight. With a single part and unit weights this is the
// ordinary exact GP; with w = [1; u] it is the compound kernel of thesis (6.10)-(6.12), and
// tying every part's hyperparameters gives the affine-dot-product kernel. One code path serves
// all of them, so the Cholesky bookkeeping, likelihood and gradients exist once.
//
// Noise: y = f + e, e ~ N(0, sn^2). The factor is of K + (sn^2 + jitter) I.
//
// Jitter policy: a factorisation that fails (or an appended pivot below
// min_pivot_rel * diag) is retried with jitter = first * s, first * factor * s, ... up to
// max * s, where s is the mean prior variance of the training targets. Past max, the call throws
// NotPositiveDefinite and the model keeps its previous state. The jitter in use is reported and
// only ever grows until the next fit() or set_log_params(), which restart from zero.
#pragma once

#include <Eigen/Dense>
#include <vector>

#include "gpsafe/cholesky.hpp"
#include "gpsafe/kernels.hpp"

namespace gpsafe {

struct JitterPolicy {
  double first = 1e-10;          // first relative jitter tried
  double factor = 10.0;          // growth per retry
  double max = 1e-6;             // largest relative jitter before giving up
  double min_pivot_rel = 1e-12;  // appended pivot^2 below this * diag counts as a failure
};

class StructuredGP {
 public:
  // parts: one SE kernel per weight; weighted = false means a single part with unit weights.
  StructuredGP(std::vector<SEKernel> parts, double noise_std, bool weighted, JitterPolicy jitter = {});

  int dim() const { return parts_.front().dim(); }
  int n_parts() const { return static_cast<int>(parts_.size()); }
  bool weighted() const { return weighted_; }
  int size() const { return n_; }
  double noise_std() const { return noise_std_; }
  double jitter() const { return jitter_; }
  const JitterPolicy& jitter_policy() const { return policy_; }
  const std::vector<SEKernel>& parts() const { return parts_; }

  // Training data (copies of the active rows).
  RowMatrixXd X() const { return X_.topRows(n_); }
  RowMatrixXd W() const { return W_.topRows(n_); }
  Eigen::VectorXd y() const { return y_.head(n_); }

  // All log-hyperparameters: part 0 [log l.., log sf], part 1, ..., then log sn.
  Eigen::VectorXd log_params() const;
  void set_log_params(const Eigen::Ref<const Eigen::VectorXd>& theta);
  int n_params() const;

  // W is ignored (may be empty) when the model is not weighted.
  void fit(const Eigen::Ref<const RowMatrixXd>& X, const Eigen::Ref<const RowMatrixXd>& W,
           const Eigen::Ref<const Eigen::VectorXd>& y);
  void add(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w, double y);
  void remove(int i);
  void refactor();

  // Posterior of the latent sum f(x, w) = sum_p w_p f_p(x) at M query rows.
  // var and cov are filled only when requested (non-null).
  void predict(const Eigen::Ref<const RowMatrixXd>& Xq, const Eigen::Ref<const RowMatrixXd>& Wq, Eigen::VectorXd& mean,
               Eigen::VectorXd* var, Eigen::MatrixXd* cov) const;
  // Fast path for one query: mean and variance.
  void predict_one(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w, double& mean,
                   double& var) const;
  // Joint posterior of the parts (f_0(x), ..., f_{P-1}(x)) at one x: mean P, covariance P x P.
  void parts_posterior(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::VectorXd& mean, Eigen::MatrixXd& cov) const;

  // log p(y | X, theta) of (2.6) (with the N/2 log 2 pi term the thesis prints as 1/2 log 2 pi).
  double log_marginal_likelihood() const;
  // Gradient with respect to log_params().
  Eigen::VectorXd lml_gradient() const;

 private:
  void check_point(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                   const char* where) const;
  void reserve(int n);
  void rescale_inputs();
  // Cross-covariance between the training targets and the latent sum at (x, w), into out (n).
  void cross_sum(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                 Eigen::Ref<Eigen::VectorXd> out) const;
  double prior_var_sum(const Eigen::Ref<const Eigen::VectorXd>& w) const;
  Eigen::MatrixXd gram() const;  // K (without noise) on the active data
  double target_scale() const;
  void factor_with_policy();  // full factorisation, escalating jitter; throws on failure
  void update_weights();      // w_ = L^{-1} y and alpha_ = K^{-1} y
  const Eigen::VectorXd& alpha() const;

  std::vector<SEKernel> parts_;
  double noise_std_;
  bool weighted_;
  JitterPolicy policy_;
  double jitter_ = 0.0;

  int n_ = 0;
  RowMatrixXd X_, W_;                // capacity rows
  std::vector<Eigen::MatrixXd> Xs_;  // per part: d x capacity scaled inputs
  Eigen::VectorXd y_;
  IncrementalCholesky chol_;
  Eigen::VectorXd white_;          // L^{-1} y
  mutable Eigen::VectorXd alpha_;  // K^{-1} y, computed lazily
  mutable bool alpha_valid_ = false;
  mutable Eigen::VectorXd scratch_;  // cross-covariance buffer for single-point queries
};

}  // namespace gpsafe
