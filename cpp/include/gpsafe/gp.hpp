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
// only ever grows until the next fit() or set_log_params(), which restart from zero. The policy
// must be finite and reach max in at most kMaxJitterRetries retries, so escalation is bounded.
//
// Numbers: a kernel matrix, prior variance, mean or variance that is not finite (signal
// variance x weights^2 overflowing) is an error (std::overflow_error), never clipped. A
// posterior variance is computed as prior - k^T K^-1 k; when that difference is below its
// rounding resolution (variance_resolution()) its digits are noise, and the variance is
// reported as that resolution: a conservative value, never an exact 0 claimed from noise.
//
// Threading: const methods read only, except predict_one (a scratch buffer): they may run in
// several threads at once. The mutators (fit, add, remove, refactor, set_log_params) take
// the object exclusively and throw ConcurrentUse while another thread holds it (a native
// episode holds shared leases on its GPs for its whole run). The readers of the training data
// (X, W, y, predict, predict_one, parts_posterior, the likelihood and its gradient) take a
// shared lease per call, so they throw ConcurrentUse while another thread holds the object
// exclusively (a native episode that learns into it: exclusive_lease). From Python every call
// holds the GIL; the episode releases it and is the only concurrent user.
#pragma once

#include <Eigen/Dense>
#include <atomic>
#include <mutex>
#include <string>
#include <vector>

#include "gpsafe/cholesky.hpp"
#include "gpsafe/kernels.hpp"
#include "gpsafe/use_guard.hpp"

namespace gpsafe {

struct JitterPolicy {
  double first = 1e-10;          // first relative jitter tried
  double factor = 10.0;          // growth per retry
  double max = 1e-6;             // largest relative jitter before giving up
  double min_pivot_rel = 1e-12;  // appended pivot^2 below this * diag counts as a failure
};

constexpr int kMaxJitterRetries = 64;  // a policy needing more retries is refused

// What add() drops when the GP is at its budget (set_budget): the oldest point, or the stored
// point most correlated with the new one under the model's kernel (the most redundant with the
// data about to arrive: the GP keeps its coverage of the state space and the newest information
// where the plant is now).
enum class BudgetPolicy { Oldest, Nearest };

// The rounding resolution of a variance computed as prior - q (q = ||L^-1 k||^2 over n points):
// a difference below it carries no digits.
double variance_resolution(double prior, double q, int n);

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
  RowMatrixXd X() const;
  RowMatrixXd W() const;
  Eigen::VectorXd y() const;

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

  // Bounded cost for online learning: at most `budget` points (0 = unbounded); an add() at the
  // budget first drops one point chosen by `policy` (a rank-1 downdate), so every add and every
  // posterior costs O(budget^2) however long the run. Refused when the GP holds more points than
  // the budget. Storage for the budget is reserved now (no reallocation during the run). If the
  // add after an eviction fails (no jitter makes it PD), the eviction stands: the model is valid,
  // one point smaller.
  void set_budget(int budget, BudgetPolicy policy);
  int budget() const { return budget_; }
  BudgetPolicy budget_policy() const { return budget_policy_; }
  long evicted() const { return evicted_; }  // points dropped by the budget since construction
  // Storage for n points, so adds up to n never reallocate (fit keeps a headroom on its own).
  void reserve_points(int n);
  int capacity() const { return static_cast<int>(X_.rows()); }

  // Posterior of the latent sum f(x, w) = sum_p w_p f_p(x) at M query rows.
  // var and cov are filled only when requested (non-null).
  void predict(const Eigen::Ref<const RowMatrixXd>& Xq, const Eigen::Ref<const RowMatrixXd>& Wq, Eigen::VectorXd& mean,
               Eigen::VectorXd* var, Eigen::MatrixXd* cov) const;
  // Fast path for one query: mean and variance.
  void predict_one(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w, double& mean,
                   double& var) const;
  // Joint posterior of the parts (f_0(x), ..., f_{P-1}(x)) at one x: mean P, covariance P x P.
  // cross (may be null): receives the cross-covariances C (n x P, C(:, p) = w_p(X) .* k_p(X, x))
  // the posterior is computed from, for a twin's mean (parts_mean_of_cross).
  void parts_posterior(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::VectorXd& mean, Eigen::MatrixXd& cov,
                       Eigen::MatrixXd* cross = nullptr) const;
  // The mean of parts_posterior alone (no solve with the factor: O(n P)).
  void parts_mean(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::VectorXd& mean) const;
  // The same mean from the cross-covariances C that a twin's parts_posterior at x gave (a GP
  // with same_posterior_covariance has the same C at every x: one kernel evaluation serves
  // both). Equal to the bit to parts_mean(x). std::invalid_argument unless C is size() x n_parts().
  void parts_mean_of_cross(const Eigen::MatrixXd& C, Eigen::VectorXd& mean) const;
  // Whether parts_posterior gives this GP and `other` the same covariance at every x, to the bit:
  // the same kernels, training inputs and weights, and the same factor (the targets may differ).
  // Two GPs of one data set with different targets (a barrier's and a CLF's residuals) are such
  // twins: an episode then solves with the factor once per step for both. O(n^2).
  bool same_posterior_covariance(const StructuredGP& other) const;
  // What the posterior is computed from: the lower Cholesky factor L of K + (sn^2 + jitter) I (n x n)
  // and alpha = K^-1 y. An exported controller (gpsafe.deploy) embeds them to give this posterior.
  Eigen::MatrixXd factor() const;
  Eigen::VectorXd alpha_vector() const;

  // log p(y | X, theta) of (2.6) (with the N/2 log 2 pi term the thesis prints as 1/2 log 2 pi).
  double log_marginal_likelihood() const;
  // Gradient with respect to log_params().
  Eigen::VectorXd lml_gradient() const;

  // A shared (read) lease for the whole of a concurrent read (a native episode): mutators
  // throw ConcurrentUse until it is released. Throws ConcurrentUse while a mutator runs.
  UseGuard::Lease read_lease(const std::string& who) const;
  // An exclusive (write) lease for the whole of a run that adds points from one thread (a native
  // episode that learns): from another thread, the mutators and the readers of the training data
  // (see Threading above) throw ConcurrentUse until it is released; the holding thread's own calls
  // go through. Throws ConcurrentUse while another thread holds a lease or runs such a call.
  UseGuard::Lease exclusive_lease(const std::string& who);

 private:
  void check_point(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                   const char* where) const;
  void reserve(int n);
  void remove_at(int i);  // remove() without the lease (callers hold it)
  int eviction_index(const Eigen::Ref<const Eigen::VectorXd>& cross, double new_prior) const;
  void rescale_inputs();
  // C(:, p) = cov(y, f_p(x)) = w_p(X) .* k_p(X, x) (checks x), and mean = C^T alpha.
  void parts_cross(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::MatrixXd& C, Eigen::VectorXd& mean) const;
  // Cross-covariance between the training targets and the latent sum at (x, w), into out (n).
  void cross_sum(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                 Eigen::Ref<Eigen::VectorXd> out) const;
  double prior_var_sum(const Eigen::Ref<const Eigen::VectorXd>& w) const;
  Eigen::MatrixXd gram() const;  // K (without noise) on the active data
  double target_scale() const;
  void factor_with_policy();  // full factorisation, escalating jitter; throws on failure
  void update_weights();      // w_ = L^{-1} y and alpha_ = K^{-1} y
  const Eigen::VectorXd& alpha() const;
  void invalidate_alpha() { alpha_.valid.store(false, std::memory_order_release); }
  UseGuard::Lease write_lease(const char* what) const;
  // A posterior variance v = prior - q as computed: checked finite, floored at its resolution.
  double posterior_variance(double prior, double v, const char* where) const;

  std::vector<SEKernel> parts_;
  double noise_std_;
  bool weighted_;
  JitterPolicy policy_;
  double jitter_ = 0.0;
  int budget_ = 0;
  BudgetPolicy budget_policy_ = BudgetPolicy::Oldest;
  long evicted_ = 0;

  int n_ = 0;
  RowMatrixXd X_, W_;                // capacity rows
  std::vector<Eigen::MatrixXd> Xs_;  // per part: d x capacity scaled inputs
  Eigen::VectorXd y_;
  IncrementalCholesky chol_;
  Eigen::VectorXd white_;  // L^{-1} y
  // K^{-1} y, computed lazily by the first reader (under a lock, so concurrent readers agree).
  struct AlphaCache {
    Eigen::VectorXd value;
    std::atomic<bool> valid{false};
    std::mutex m;
    AlphaCache() = default;
    AlphaCache(const AlphaCache& o) : value(o.value), valid(o.valid.load()) {}
    AlphaCache& operator=(const AlphaCache& o) {
      value = o.value;
      valid.store(o.valid.load());
      return *this;
    }
  };
  mutable AlphaCache alpha_;
  mutable Eigen::VectorXd scratch_;  // cross-covariance buffer for single-point queries
  UseGuard guard_;
};

}  // namespace gpsafe
