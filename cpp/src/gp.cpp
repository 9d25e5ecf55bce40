#include "gpsafe/gp.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "gpsafe/interrupt.hpp"
#include "gpsafe/subnormals.hpp"

namespace gpsafe {

namespace {
constexpr double kLog2Pi = 1.8378770664093453;

void require(bool ok, const std::string& msg) {
  if (!ok) throw std::invalid_argument(msg);
}

// A number that overflowed (or became NaN) on the way: an error, never a value.
void require_finite(bool ok, const std::string& msg) {
  if (!ok) throw std::overflow_error(msg);
}

void check_noise(double sn, const char* where) {
  require(std::isfinite(sn) && sn > 0.0, std::string(where) + ": noise std must be finite and > 0");
  const double sn2 = sn * sn;
  if (!(std::isfinite(sn2) && sn2 > 0.0)) {
    std::ostringstream msg;
    msg << where << ": the noise variance sn^2 = " << sn << "^2 is not a finite positive double";
    throw std::invalid_argument(msg.str());
  }
}
}  // namespace

double variance_resolution(double prior, double q, int n) {
  // |fl(prior - q) - (prior - q)| <~ (n + 2) eps (prior + q): the rounding of the n-term sum q
  // and of the difference; a triangular solve adds a comparable relative error to q.
  return (n + 2) * std::numeric_limits<double>::epsilon() * (std::abs(prior) + std::abs(q));
}

StructuredGP::StructuredGP(std::vector<SEKernel> parts, double noise_std, bool weighted, JitterPolicy jitter)
    : parts_(std::move(parts)), noise_std_(noise_std), weighted_(weighted), policy_(jitter) {
  require(!parts_.empty(), "StructuredGP: need at least one kernel part");
  require(weighted_ || parts_.size() == 1, "StructuredGP: an unweighted GP has exactly one kernel part");
  for (const auto& k : parts_)
    require(k.dim() == parts_.front().dim(), "StructuredGP: every kernel part must have the same input dimension");
  check_noise(noise_std_, "StructuredGP");
  require(std::isfinite(policy_.first) && std::isfinite(policy_.factor) && std::isfinite(policy_.max) &&
              std::isfinite(policy_.min_pivot_rel) && policy_.first > 0 && policy_.factor > 1 &&
              policy_.max >= policy_.first && policy_.min_pivot_rel >= 0,
          "StructuredGP: jitter policy needs finite 0 < first <= max, factor > 1, min_pivot_rel >= 0");
  require(std::log(policy_.max / policy_.first) / std::log(policy_.factor) <= kMaxJitterRetries,
          "StructuredGP: the jitter policy needs more than " + std::to_string(kMaxJitterRetries) +
              " retries from first to max; use a larger factor");
  Xs_.resize(parts_.size());
}

int StructuredGP::n_params() const {
  int n = 1;
  for (const auto& k : parts_) n += k.n_params();
  return n;
}

Eigen::VectorXd StructuredGP::log_params() const {
  Eigen::VectorXd theta(n_params());
  int o = 0;
  for (const auto& k : parts_) {
    theta.segment(o, k.n_params()) = k.log_params();
    o += k.n_params();
  }
  theta[o] = std::log(noise_std_);
  return theta;
}

void StructuredGP::set_log_params(const Eigen::Ref<const Eigen::VectorXd>& theta) {
  const FlushSubnormals fp_mode;
  require(theta.size() == n_params(), "StructuredGP: expected " + std::to_string(n_params()) + " log-parameters, got " +
                                          std::to_string(theta.size()));
  require(theta.allFinite(), "StructuredGP: log-parameters must be finite");
  const auto lease = write_lease("set_log_params");
  StructuredGP backup = *this;
  try {
    int o = 0;
    for (auto& k : parts_) {
      k.set_log_params(theta.segment(o, k.n_params()));
      o += k.n_params();
    }
    noise_std_ = std::exp(theta[o]);
    check_noise(noise_std_, "set_log_params");
    rescale_inputs();
    jitter_ = 0.0;
    if (n_ > 0) {
      factor_with_policy();
      update_weights();
    }
  } catch (...) {
    *this = std::move(backup);
    throw;
  }
}

void StructuredGP::reserve_points(int n) {
  require(n >= 0, "reserve: the number of points must be >= 0");
  const auto lease = write_lease("reserve");
  reserve(n);
}

void StructuredGP::reserve(int n) {
  chol_.reserve(n);
  if (n <= X_.rows()) return;
  const int cap = std::max<int>(n, std::max<int>(16, 2 * static_cast<int>(X_.rows())));
  const int P = n_parts(), d = dim();
  RowMatrixXd X(cap, d), W(cap, P);
  Eigen::VectorXd y(cap), white(cap);
  X.topRows(n_) = X_.topRows(n_);
  W.topRows(n_) = W_.topRows(n_);
  y.head(n_) = y_.head(n_);
  if (white_.size() >= n_) white.head(n_) = white_.head(n_);
  X_.swap(X);
  W_.swap(W);
  y_.swap(y);
  white_.swap(white);
  for (int p = 0; p < P; ++p) {
    Eigen::MatrixXd Xs(d, cap);
    if (Xs_[p].cols() >= n_) Xs.leftCols(n_) = Xs_[p].leftCols(n_);
    Xs_[p].swap(Xs);
  }
}

void StructuredGP::rescale_inputs() {
  for (int p = 0; p < n_parts(); ++p) {
    if (Xs_[p].cols() < X_.rows()) Xs_[p].resize(dim(), X_.rows());
    if (n_ > 0) Xs_[p].leftCols(n_) = parts_[p].scale(X_.topRows(n_));
  }
}

void StructuredGP::check_point(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                               const char* where) const {
  require(x.size() == dim(),
          std::string(where) + ": x has " + std::to_string(x.size()) + " entries, expected " + std::to_string(dim()));
  require(x.allFinite(), std::string(where) + ": x contains NaN or Inf");
  if (weighted_) {
    require(w.size() == n_parts(), std::string(where) + ": weights have " + std::to_string(w.size()) +
                                       " entries, expected " + std::to_string(n_parts()));
    require(w.allFinite(), std::string(where) + ": weights contain NaN or Inf");
  }
}

double StructuredGP::prior_var_sum(const Eigen::Ref<const Eigen::VectorXd>& w) const {
  if (!weighted_) return parts_[0].variance();
  double v = 0.0;
  for (int p = 0; p < n_parts(); ++p) v += w[p] * w[p] * parts_[p].variance();
  return v;
}

void StructuredGP::cross_sum(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                             Eigen::Ref<Eigen::VectorXd> out) const {
  if (!weighted_) {
    const Eigen::VectorXd qs = x.array() / parts_[0].length_scales().array();
    parts_[0].cross_scaled(Xs_[0].leftCols(n_), qs, out);
    return;
  }
  out.setZero();
  Eigen::VectorXd tmp(n_);
  for (int p = 0; p < n_parts(); ++p) {
    if (w[p] == 0.0) continue;
    const Eigen::VectorXd qs = x.array() / parts_[p].length_scales().array();
    parts_[p].cross_scaled(Xs_[p].leftCols(n_), qs, tmp);
    out.array() += w[p] * W_.col(p).head(n_).array() * tmp.array();
  }
}

Eigen::MatrixXd StructuredGP::gram() const {
  Eigen::MatrixXd K = Eigen::MatrixXd::Zero(n_, n_);
  Eigen::VectorXd col(n_);
  for (int p = 0; p < n_parts(); ++p) {
    const auto Xs = Xs_[p].leftCols(n_);
    for (int j = 0; j < n_; ++j) {
      if (j % 256 == 0) poll_interrupt();
      parts_[p].cross_scaled(Xs, Xs.col(j), col);
      if (weighted_)
        K.col(j).array() += W_(j, p) * W_.col(p).head(n_).array() * col.array();
      else
        K.col(j) += col;
    }
  }
  require_finite(K.allFinite(), "the kernel matrix of " + std::to_string(n_) +
                                    " points has non-finite entries (signal variance x weights^2 overflows)");
  return K;
}

double StructuredGP::target_scale() const {
  double s = 0.0;
  for (int j = 0; j < n_; ++j) s += prior_var_sum(W_.row(j).transpose());
  return s / std::max(n_, 1) + noise_std_ * noise_std_;
}

UseGuard::Lease StructuredGP::write_lease(const char* what) const {
  return guard_.exclusive(std::string("StructuredGP.") + what);
}

UseGuard::Lease StructuredGP::read_lease(const std::string& who) const {
  auto lease = guard_.shared(who + ": StructuredGP");
  alpha();  // computed now, so the readers never race to fill the cache
  return lease;
}

UseGuard::Lease StructuredGP::exclusive_lease(const std::string& who) {
  return guard_.exclusive(who + ": StructuredGP");
}

RowMatrixXd StructuredGP::X() const {
  const auto lease = guard_.shared("StructuredGP.X");
  return X_.topRows(n_);
}

RowMatrixXd StructuredGP::W() const {
  const auto lease = guard_.shared("StructuredGP.W");
  return W_.topRows(n_);
}

Eigen::VectorXd StructuredGP::y() const {
  const auto lease = guard_.shared("StructuredGP.y");
  return y_.head(n_);
}

double StructuredGP::posterior_variance(double prior, double v, const char* where) const {
  if (!std::isfinite(v) || !std::isfinite(prior)) {
    std::ostringstream msg;
    msg << where << ": the posterior variance is not finite (prior " << prior << ", posterior " << v
        << "): the kernel scale overflows double precision";
    throw std::overflow_error(msg.str());
  }
  return std::max(v, variance_resolution(prior, prior - v, n_));
}

void StructuredGP::factor_with_policy() {
  Eigen::MatrixXd K = gram();
  K.diagonal().array() += noise_std_ * noise_std_;
  const double s = target_scale();
  require_finite(std::isfinite(s) && s > 0.0, "the mean prior variance of the targets is not finite");
  double j = jitter_;
  // Bounded: j reaches policy_.max * s within kMaxJitterRetries + 1 retries (checked at construction).
  for (int retry = 0; retry <= kMaxJitterRetries + 1; ++retry) {
    poll_interrupt();
    Eigen::MatrixXd A = K;
    if (j > 0.0) A.diagonal().array() += j;
    if (chol_.factor(A)) {
      jitter_ = j;
      return;
    }
    j = (j == 0.0) ? policy_.first * s : j * policy_.factor;
    if (!(j <= policy_.max * s * (1.0 + 1e-12))) break;
  }
  std::ostringstream msg;
  msg << "kernel matrix of " << n_ << " points is not positive definite even with jitter " << policy_.max * s << " ("
      << policy_.max << " x the mean prior variance); duplicated inputs with tiny noise, or extreme hyperparameters?";
  throw NotPositiveDefinite(msg.str());
}

void StructuredGP::update_weights() {
  white_.head(n_) = y_.head(n_);
  auto wv = white_.head(n_);
  chol_.solve_lower_in_place(wv);
  invalidate_alpha();
}

const Eigen::VectorXd& StructuredGP::alpha() const {
  if (!alpha_.valid.load(std::memory_order_acquire)) {
    std::lock_guard<std::mutex> lock(alpha_.m);
    if (!alpha_.valid.load(std::memory_order_relaxed)) {
      alpha_.value = white_.head(n_);
      chol_.solve_upper_in_place(alpha_.value);
      alpha_.valid.store(true, std::memory_order_release);
    }
  }
  return alpha_.value;
}

void StructuredGP::fit(const Eigen::Ref<const RowMatrixXd>& X, const Eigen::Ref<const RowMatrixXd>& W,
                       const Eigen::Ref<const Eigen::VectorXd>& y) {
  const FlushSubnormals fp_mode;
  const int n = static_cast<int>(X.rows());
  require(X.cols() == dim(), "fit: X has " + std::to_string(X.cols()) + " columns, expected " + std::to_string(dim()));
  require(y.size() == n, "fit: X has " + std::to_string(n) + " rows but y has " + std::to_string(y.size()));
  require(X.allFinite() && y.allFinite(), "fit: X and y must not contain NaN or Inf");
  if (weighted_) {
    require(W.rows() == n && W.cols() == n_parts(),
            "fit: weights must be " + std::to_string(n) + " x " + std::to_string(n_parts()));
    require(W.allFinite(), "fit: weights must not contain NaN or Inf");
  }
  const auto lease = write_lease("fit");
  StructuredGP backup = *this;
  try {
    require(budget_ == 0 || n <= budget_, "fit: " + std::to_string(n) + " points exceed the budget of " +
                                              std::to_string(budget_) + " (set_budget(0) first)");
    n_ = 0;
    // headroom for online adds: the first adds after a fit do not reallocate (with a budget,
    // its whole storage is reserved by set_budget)
    reserve(budget_ > 0 ? budget_ : n + std::min(256, std::max(16, n / 8)));
    n_ = n;
    X_.topRows(n) = X;
    if (weighted_)
      W_.topRows(n) = W;
    else
      W_.topRows(n).setOnes();
    y_.head(n) = y;
    rescale_inputs();
    jitter_ = 0.0;
    if (n > 0)
      factor_with_policy();
    else
      chol_.clear();
    update_weights();
  } catch (...) {
    *this = std::move(backup);
    throw;
  }
}

void StructuredGP::add(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                       double y) {
  const FlushSubnormals fp_mode;
  check_point(x, w, "add");
  require(std::isfinite(y), "add: y must be finite");
  const auto lease = write_lease("add");
  if (budget_ > 0 && n_ >= budget_) {
    Eigen::VectorXd cross(n_);
    const Eigen::VectorXd wn = weighted_ ? Eigen::VectorXd(w) : Eigen::VectorXd::Ones(n_parts());
    cross_sum(x, wn, cross);
    require_finite(cross.allFinite(), "add: the kernel entries of the new point are not finite");
    remove_at(eviction_index(cross, prior_var_sum(wn)));
    ++evicted_;
  }
  reserve(n_ + 1);
  const int n = n_;
  X_.row(n) = x.transpose();
  if (weighted_)
    W_.row(n) = w.transpose();
  else
    W_.row(n).setOnes();
  y_[n] = y;
  for (int p = 0; p < n_parts(); ++p) Xs_[p].col(n) = x.array() / parts_[p].length_scales().array();
  Eigen::VectorXd cross(n);
  cross_sum(x, W_.row(n).transpose(), cross);
  const double diag = prior_var_sum(W_.row(n).transpose()) + noise_std_ * noise_std_ + jitter_;
  require_finite(cross.allFinite() && std::isfinite(diag),
                 "add: the kernel entries of the new point are not finite (signal variance x weights^2 overflows)");
  if (chol_.append(cross, diag, policy_.min_pivot_rel * diag)) {
    const auto L = chol_.L();
    white_[n] = (y - L.row(n).head(n).dot(white_.head(n))) / L(n, n);
    n_ = n + 1;
    invalidate_alpha();
    return;
  }
  // The appended pivot was numerically zero: escalate jitter over the whole matrix.
  n_ = n + 1;
  try {
    factor_with_policy();
  } catch (...) {
    n_ = n;
    factor_with_policy();  // restores the previous factor (its jitter worked before)
    update_weights();
    throw;
  }
  update_weights();
}

void StructuredGP::remove(int i) {
  const FlushSubnormals fp_mode;
  if (i < 0 || i >= n_)
    throw std::out_of_range("remove: index " + std::to_string(i) + " out of range for " + std::to_string(n_) +
                            " training points");
  const auto lease = write_lease("remove");
  remove_at(i);
}

void StructuredGP::remove_at(int i) {
  const int tail = n_ - i - 1;
  if (tail > 0) {
    X_.middleRows(i, tail) = X_.middleRows(i + 1, tail).eval();
    W_.middleRows(i, tail) = W_.middleRows(i + 1, tail).eval();
    y_.segment(i, tail) = y_.segment(i + 1, tail).eval();
    for (auto& Xs : Xs_) Xs.middleCols(i, tail) = Xs.middleCols(i + 1, tail).eval();
  }
  chol_.remove(i);
  --n_;
  update_weights();
}

void StructuredGP::set_budget(int budget, BudgetPolicy policy) {
  require(budget >= 0, "set_budget: the budget must be >= 0 (0: unbounded)");
  require(policy == BudgetPolicy::Oldest || policy == BudgetPolicy::Nearest, "set_budget: unknown policy");
  const auto lease = write_lease("set_budget");
  require(budget == 0 || budget >= n_, "set_budget: the GP holds " + std::to_string(n_) + " points, more than " +
                                           std::to_string(budget) + "; remove points or fit fewer first");
  if (budget > 0) reserve(budget);
  budget_ = budget;
  budget_policy_ = policy;
}

int StructuredGP::eviction_index(const Eigen::Ref<const Eigen::VectorXd>& cross, double new_prior) const {
  if (budget_policy_ == BudgetPolicy::Oldest || n_ <= 1) return 0;  // points are kept in insertion order
  // Nearest: the largest correlation k(x_i, x) / sqrt(k(x_i, x_i) k(x, x)) (ties: the oldest)
  int best = 0;
  double best_rho = -1.0;
  for (int i = 0; i < n_; ++i) {
    const double prior_i = prior_var_sum(W_.row(i).transpose());
    const double denom = std::sqrt(prior_i * new_prior);
    const double rho = denom > 0.0 ? std::abs(cross[i]) / denom : 0.0;
    if (rho > best_rho) {
      best_rho = rho;
      best = i;
    }
  }
  return best;
}

void StructuredGP::refactor() {
  const FlushSubnormals fp_mode;
  const auto lease = write_lease("refactor");
  StructuredGP backup = *this;  // a failure (or Ctrl-C) leaves the factor and its jitter as they were
  try {
    jitter_ = 0.0;
    rescale_inputs();
    if (n_ > 0)
      factor_with_policy();
    else
      chol_.clear();
    update_weights();
  } catch (...) {
    *this = std::move(backup);
    throw;
  }
}

void StructuredGP::predict(const Eigen::Ref<const RowMatrixXd>& Xq, const Eigen::Ref<const RowMatrixXd>& Wq,
                           Eigen::VectorXd& mean, Eigen::VectorXd* var, Eigen::MatrixXd* cov) const {
  const FlushSubnormals fp_mode;
  const auto lease = guard_.shared("StructuredGP.predict");
  const int M = static_cast<int>(Xq.rows());
  require(Xq.cols() == dim(),
          "predict: X has " + std::to_string(Xq.cols()) + " columns, expected " + std::to_string(dim()));
  require(Xq.allFinite(), "predict: X contains NaN or Inf");
  if (weighted_) {
    require(Wq.rows() == M && Wq.cols() == n_parts(),
            "predict: weights must be " + std::to_string(M) + " x " + std::to_string(n_parts()));
    require(Wq.allFinite(), "predict: weights contain NaN or Inf");
  }
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(n_parts());
  auto wrow = [&](int j) -> Eigen::VectorXd { return weighted_ ? Eigen::VectorXd(Wq.row(j).transpose()) : ones; };
  Eigen::MatrixXd Ks(n_, M);
  for (int j = 0; j < M; ++j) cross_sum(Xq.row(j).transpose(), wrow(j), Ks.col(j));
  mean = (n_ > 0) ? Eigen::VectorXd(Ks.transpose() * alpha()) : Eigen::VectorXd::Zero(M);
  require_finite(mean.allFinite(), "predict: the posterior mean is not finite (weights x kernel overflow)");
  if (!var && !cov) return;
  // Ks becomes V = L^{-1} K(X, Xq). Eigen's blocked matrix solve is slow for a few columns, so
  // those are solved in one pass over L.
  if (n_ > 0 && M <= 8) {
    chol_.solve_lower_columns(Ks);
  } else if (n_ > 0) {
    chol_.solve_lower_in_place(Ks);
  }
  if (var) {
    var->resize(M);
    for (int j = 0; j < M; ++j) {
      const double prior = prior_var_sum(wrow(j));
      (*var)[j] = posterior_variance(prior, prior - (n_ > 0 ? Ks.col(j).squaredNorm() : 0.0), "predict");
    }
  }
  if (cov) {
    cov->resize(M, M);
    for (int a = 0; a < M; ++a)
      for (int b = 0; b <= a; ++b) {
        double k = 0.0;
        for (int p = 0; p < n_parts(); ++p) {
          const double wa = weighted_ ? Wq(a, p) : 1.0, wb = weighted_ ? Wq(b, p) : 1.0;
          if (wa != 0.0 && wb != 0.0) k += wa * wb * parts_[p](Xq.row(a).transpose(), Xq.row(b).transpose());
        }
        (*cov)(a, b) = (*cov)(b, a) = k;
      }
    const Eigen::VectorXd prior = cov->diagonal();
    if (n_ > 0) cov->noalias() -= Ks.transpose() * Ks;
    for (int a = 0; a < M; ++a) (*cov)(a, a) = posterior_variance(prior[a], (*cov)(a, a), "predict");
    require_finite(cov->allFinite(), "predict: the posterior covariance is not finite");
  }
}

void StructuredGP::predict_one(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& w,
                               double& mean, double& var) const {
  const FlushSubnormals fp_mode;
  check_point(x, w, "predict");
  const auto lease = guard_.shared("StructuredGP.predict_one");
  const Eigen::VectorXd ones = Eigen::VectorXd::Ones(n_parts());
  const Eigen::Ref<const Eigen::VectorXd> ww = weighted_ ? w : Eigen::Ref<const Eigen::VectorXd>(ones);
  if (n_ == 0) {
    mean = 0.0;
    var = posterior_variance(prior_var_sum(ww), prior_var_sum(ww), "predict");
    return;
  }
  scratch_.resize(n_);
  cross_sum(x, ww, scratch_);
  mean = scratch_.dot(alpha());
  require_finite(std::isfinite(mean), "predict: the posterior mean is not finite (weights x kernel overflow)");
  chol_.solve_lower_columns(scratch_);
  const double prior = prior_var_sum(ww);
  var = posterior_variance(prior, prior - scratch_.squaredNorm(), "predict");
}

void StructuredGP::parts_cross(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::MatrixXd& C,
                               Eigen::VectorXd& mean) const {
  const int P = n_parts();
  if (x.size() != dim())  // the message only on failure: this runs at every step of an episode
    require(false, "posterior: x has " + std::to_string(x.size()) + " entries, expected " + std::to_string(dim()));
  require(x.allFinite(), "posterior: x contains NaN or Inf");
  mean = Eigen::VectorXd::Zero(P);
  if (n_ == 0) return;
  C.resize(n_, P);
  for (int p = 0; p < P; ++p) {
    const Eigen::VectorXd qs = x.array() / parts_[p].length_scales().array();
    parts_[p].cross_scaled(Xs_[p].leftCols(n_), qs, C.col(p));
    if (weighted_) C.col(p).array() *= W_.col(p).head(n_).array();
  }
  mean = C.transpose() * alpha();
  require_finite(mean.allFinite(), "posterior: the posterior mean is not finite");
}

void StructuredGP::parts_posterior(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::VectorXd& mean,
                                   Eigen::MatrixXd& cov, Eigen::MatrixXd* cross) const {
  const FlushSubnormals fp_mode;
  const auto lease = guard_.shared("StructuredGP.parts_posterior");
  const int P = n_parts();
  Eigen::MatrixXd C;
  parts_cross(x, C, mean);
  if (cross) *cross = C;
  cov = Eigen::MatrixXd::Zero(P, P);
  for (int p = 0; p < P; ++p) cov(p, p) = parts_[p].variance();
  if (n_ == 0) return;
  chol_.solve_lower_columns(C);
  cov.noalias() -= C.transpose() * C;
  for (int p = 0; p < P; ++p) cov(p, p) = posterior_variance(parts_[p].variance(), cov(p, p), "posterior");
  require_finite(cov.allFinite(), "posterior: the posterior covariance is not finite");
}

void StructuredGP::parts_mean(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::VectorXd& mean) const {
  const FlushSubnormals fp_mode;
  const auto lease = guard_.shared("StructuredGP.parts_mean");
  Eigen::MatrixXd C;
  parts_cross(x, C, mean);
}

void StructuredGP::parts_mean_of_cross(const Eigen::MatrixXd& C, Eigen::VectorXd& mean) const {
  const FlushSubnormals fp_mode;
  const auto lease = guard_.shared("StructuredGP.parts_mean_of_cross");
  const int P = n_parts();
  if (n_ == 0) {
    mean = Eigen::VectorXd::Zero(P);
    return;
  }
  if (C.rows() != n_ || C.cols() != P)
    require(false, "parts_mean_of_cross: C must be " + std::to_string(n_) + " x " + std::to_string(P) + ", got " +
                       std::to_string(C.rows()) + " x " + std::to_string(C.cols()));
  mean = C.transpose() * alpha();  // as parts_cross computes it
  require_finite(mean.allFinite(), "posterior: the posterior mean is not finite");
}

Eigen::MatrixXd StructuredGP::factor() const {
  const auto lease = guard_.shared("StructuredGP.factor");
  if (n_ == 0) return Eigen::MatrixXd(0, 0);
  return chol_.L().triangularView<Eigen::Lower>();
}

Eigen::VectorXd StructuredGP::alpha_vector() const {
  const auto lease = guard_.shared("StructuredGP.alpha");
  if (n_ == 0) return Eigen::VectorXd(0);
  return alpha();
}

bool StructuredGP::same_posterior_covariance(const StructuredGP& other) const {
  if (&other == this) return true;
  const auto mine = guard_.shared("StructuredGP.same_posterior_covariance");
  const auto theirs = other.guard_.shared("StructuredGP.same_posterior_covariance");
  if (n_ != other.n_ || weighted_ != other.weighted_ || n_parts() != other.n_parts() || dim() != other.dim())
    return false;
  for (int p = 0; p < n_parts(); ++p) {
    const SEKernel &a = parts_[p], &b = other.parts_[p];
    if (a.signal_std() != b.signal_std() || (a.length_scales().array() != b.length_scales().array()).any())
      return false;
    if ((Xs_[p].leftCols(n_).array() != other.Xs_[p].leftCols(n_).array()).any()) return false;
  }
  if (weighted_ && (W_.topRows(n_).array() != other.W_.topRows(n_).array()).any()) return false;
  if (n_ == 0) return true;
  const auto La = chol_.L(), Lb = other.chol_.L();
  for (int c = 0; c < n_; ++c)
    if ((La.col(c).tail(n_ - c).array() != Lb.col(c).tail(n_ - c).array()).any()) return false;
  return true;
}

double StructuredGP::log_marginal_likelihood() const {
  const auto lease = guard_.shared("StructuredGP.log_marginal_likelihood");
  const auto wv = white_.head(n_);
  return -0.5 * wv.squaredNorm() - 0.5 * chol_.log_det() - 0.5 * n_ * kLog2Pi;
}

Eigen::VectorXd StructuredGP::lml_gradient() const {
  const FlushSubnormals fp_mode;
  const auto lease = guard_.shared("StructuredGP.lml_gradient");
  Eigen::VectorXd grad = Eigen::VectorXd::Zero(n_params());
  if (n_ == 0) return grad;
  Eigen::MatrixXd Kinv = Eigen::MatrixXd::Identity(n_, n_);
  chol_.solve_lower_in_place(Kinv);
  chol_.solve_upper_in_place(Kinv);
  const Eigen::VectorXd& a = alpha();
  Eigen::MatrixXd M = a * a.transpose() - Kinv;  // d lml / dK = M / 2
  int o = 0;
  const int d = dim();
  for (int p = 0; p < n_parts(); ++p) {
    const auto& k = parts_[p];
    const auto Xs = Xs_[p].leftCols(n_);
    const double sf2 = k.variance();
    Eigen::VectorXd g = Eigen::VectorXd::Zero(k.n_params());
    Eigen::VectorXd s2(d);
    for (int j = 0; j < n_; ++j) {
      if (j % 64 == 0) poll_interrupt();
      const double wj = W_(j, p);
      // diagonal: only the signal variance contributes
      g[d] += 0.5 * M(j, j) * wj * wj * 2.0 * sf2;
      for (int i = j + 1; i < n_; ++i) {
        const double ww = W_(i, p) * wj;
        if (ww == 0.0) continue;
        s2 = (Xs.col(i) - Xs.col(j)).array().square().matrix();
        const double kij = sf2 * std::exp(-0.5 * s2.sum());
        const double c = M(i, j) * ww * kij;  // 2 (symmetry) * 1/2
        g.head(d) += c * s2;
        g[d] += 2.0 * c;
      }
    }
    grad.segment(o, k.n_params()) = g;
    o += k.n_params();
  }
  grad[o] = M.trace() * noise_std_ * noise_std_;
  return grad;
}

}  // namespace gpsafe
