// A CasADi-generated C function loaded from a shared library (dlopen), callable from C++
// without Python: the plant right-hand sides the integrator needs, and later the barrier terms
// and filters of a whole episode. Uses CasADi's standard calling convention
//   int fn(const double** arg, double** res, casadi_int* iw, double* w, int mem)
// with casadi_int = long long (CasADi's default).
#pragma once

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "gpsafe/use_guard.hpp"

namespace gpsafe {

// Compressed-column sparsity as CasADi stores it.
struct Sparsity {
  long long rows = 0, cols = 0;
  std::vector<long long> colind, row;
  long long nnz() const { return colind.empty() ? 0 : colind.back(); }
  bool dense() const { return nnz() == rows * cols; }
};

// Threading: call() uses one work buffer per instance, so it refuses (ConcurrentUse) a call from a
// second thread while one runs; load one instance per thread for parallel use.
class CompiledFunction {
 public:
  // Throws std::runtime_error naming the library or symbol when loading fails or a sparsity
  // pattern the library reports is malformed.
  CompiledFunction(const std::string& library, const std::string& name);
  ~CompiledFunction();
  CompiledFunction(const CompiledFunction&) = delete;
  CompiledFunction& operator=(const CompiledFunction&) = delete;

  const std::string& name() const { return name_; }
  int n_in() const { return static_cast<int>(in_.size()); }
  int n_out() const { return static_cast<int>(out_.size()); }
  const Sparsity& sparsity_in(int i) const { return in_.at(i); }
  const Sparsity& sparsity_out(int i) const { return out_.at(i); }
  long long numel_in(int i) const { return in_.at(i).rows * in_.at(i).cols; }
  long long numel_out(int i) const { return out_.at(i).rows * out_.at(i).cols; }

  // Throws std::invalid_argument naming `role` unless the function has exactly in.size()
  // inputs and out.size() outputs with these numbers of entries (-1: any size). Callers that
  // hand raw arrays to call() check their shapes with this first.
  void require_shape(const std::string& role, const std::vector<long long>& in,
                     const std::vector<long long>& out) const;

  // Inputs must be dense (checked at load). arg must hold n_in() arrays of numel_in(i) entries
  // and res n_out() pointers (each may be null) to numel_out(i) entries: output i is written
  // dense, column-major. Throws ConcurrentUse when called from two threads at once.
  void call(const double* const* arg, double* const* res) const;

 private:
  using Eval = int (*)(const double**, double**, long long*, double*, int);
  std::string name_;
  std::shared_ptr<void> handle_;
  Eval eval_ = nullptr;
  void (*release_)(int) = nullptr;
  int mem_ = 0;
  std::vector<Sparsity> in_, out_;
  mutable std::vector<const double*> arg_;
  mutable std::vector<double*> res_;
  mutable std::vector<long long> iw_;
  mutable std::vector<double> w_;
  mutable std::vector<std::vector<double>> nz_;  // nonzeros of sparse outputs before scattering
  mutable std::atomic_flag busy_ = ATOMIC_FLAG_INIT;
};

}  // namespace gpsafe
