#include "gpsafe/compiled_function.hpp"

#include <dlfcn.h>

#include <algorithm>
#include <stdexcept>

namespace gpsafe {

namespace {

template <typename T>
T symbol(void* handle, const std::string& library, const std::string& name, bool required = true) {
  dlerror();
  void* p = dlsym(handle, name.c_str());
  if (!p && required) throw std::runtime_error("symbol '" + name + "' not found in " + library);
  return reinterpret_cast<T>(p);
}

constexpr long long kMaxEntries = 1LL << 31;  // per input/output: beyond this a library is not sane
constexpr long long kMaxArgs = 1 << 16;

// CasADi's compact encoding: [rows, cols, 1] for a dense pattern, else [rows, cols, colind.., row..]
// (colind[0] = 0, so the third entry tells the two apart). Every entry is checked: a malformed
// pattern would make call() read or write out of bounds.
Sparsity decode(const long long* sp, const std::string& what) {
  auto bad = [&](const std::string& why) { return std::runtime_error(what + ": malformed sparsity (" + why + ")"); };
  if (!sp) throw bad("null pattern");
  Sparsity s;
  s.rows = sp[0];
  s.cols = sp[1];
  if (s.rows < 0 || s.cols < 0 || (s.cols > 0 && s.rows > kMaxEntries / s.cols))
    throw bad(std::to_string(s.rows) + " x " + std::to_string(s.cols));
  if (sp[2] == 1) {
    for (long long c = 0; c <= s.cols; ++c) s.colind.push_back(c * s.rows);
    for (long long c = 0; c < s.cols; ++c)
      for (long long r = 0; r < s.rows; ++r) s.row.push_back(r);
    return s;
  }
  s.colind.assign(sp + 2, sp + 2 + s.cols + 1);
  if (s.colind.front() != 0 || s.nnz() > s.rows * s.cols) throw bad("column pointers");
  for (long long c = 0; c < s.cols; ++c)
    if (s.colind[c + 1] < s.colind[c]) throw bad("column pointers decrease");
  s.row.assign(sp + 2 + s.cols + 1, sp + 2 + s.cols + 1 + s.nnz());
  for (long long c = 0; c < s.cols; ++c)
    for (long long k = s.colind[c]; k < s.colind[c + 1]; ++k)
      if (s.row[k] < 0 || s.row[k] >= s.rows || (k > s.colind[c] && s.row[k] <= s.row[k - 1]))
        throw bad("row index " + std::to_string(s.row[k]) + " in column " + std::to_string(c));
  return s;
}

}  // namespace

CompiledFunction::CompiledFunction(const std::string& library, const std::string& name) : name_(name) {
  void* h = dlopen(library.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!h) throw std::runtime_error("cannot load compiled model " + library + ": " + dlerror());
  handle_ = std::shared_ptr<void>(h, [](void* p) { dlclose(p); });
  eval_ = symbol<Eval>(h, library, name_);
  using Count = long long (*)();
  using Sp = const long long* (*)(long long);
  using Work = int (*)(long long*, long long*, long long*, long long*);
  const long long n_in = symbol<Count>(h, library, name_ + "_n_in")();
  const long long n_out = symbol<Count>(h, library, name_ + "_n_out")();
  const auto sp_in = symbol<Sp>(h, library, name_ + "_sparsity_in");
  const auto sp_out = symbol<Sp>(h, library, name_ + "_sparsity_out");
  if (n_in < 0 || n_out < 0 || n_in > kMaxArgs || n_out > kMaxArgs)
    throw std::runtime_error(name_ + ": implausible numbers of inputs/outputs (" + std::to_string(n_in) + ", " +
                             std::to_string(n_out) + ")");
  for (long long i = 0; i < n_in; ++i) {
    in_.push_back(decode(sp_in(i), name_ + " input " + std::to_string(i)));
    if (!in_.back().dense()) throw std::runtime_error(name_ + ": input " + std::to_string(i) + " is sparse");
  }
  for (long long i = 0; i < n_out; ++i) out_.push_back(decode(sp_out(i), name_ + " output " + std::to_string(i)));
  long long sz_arg = n_in, sz_res = n_out, sz_iw = 0, sz_w = 0;
  if (symbol<Work>(h, library, name_ + "_work")(&sz_arg, &sz_res, &sz_iw, &sz_w) != 0)
    throw std::runtime_error(name_ + "_work failed");
  if (sz_arg < 0 || sz_res < 0 || sz_iw < 0 || sz_w < 0 || sz_iw > kMaxEntries || sz_w > kMaxEntries)
    throw std::runtime_error(name_ + "_work reported implausible work sizes");
  arg_.resize(std::max(sz_arg, n_in));
  res_.resize(std::max(sz_res, n_out));
  iw_.resize(sz_iw);
  w_.resize(sz_w);
  nz_.resize(n_out);
  for (long long i = 0; i < n_out; ++i)
    if (!out_[i].dense()) nz_[i].resize(out_[i].nnz());
  if (auto incref = symbol<void (*)()>(h, library, name_ + "_incref", false)) incref();
  if (auto checkout = symbol<int (*)()>(h, library, name_ + "_checkout", false)) mem_ = checkout();
  release_ = symbol<void (*)(int)>(h, library, name_ + "_release", false);
}

CompiledFunction::~CompiledFunction() {
  if (release_) release_(mem_);
}

void CompiledFunction::require_shape(const std::string& role, const std::vector<long long>& in,
                                     const std::vector<long long>& out) const {
  auto describe = [](const std::vector<long long>& v) {
    std::string s = "(";
    for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + (v[i] < 0 ? std::string("*") : std::to_string(v[i]));
    return s + ")";
  };
  std::vector<long long> have_in, have_out;
  for (int i = 0; i < n_in(); ++i) have_in.push_back(numel_in(i));
  for (int i = 0; i < n_out(); ++i) have_out.push_back(numel_out(i));
  bool ok = have_in.size() == in.size() && have_out.size() == out.size();
  for (size_t i = 0; ok && i < in.size(); ++i) ok = in[i] < 0 || in[i] == have_in[i];
  for (size_t i = 0; ok && i < out.size(); ++i) ok = out[i] < 0 || out[i] == have_out[i];
  if (!ok)
    throw std::invalid_argument(role + " '" + name_ + "' must take inputs of sizes " + describe(in) +
                                " and return outputs of sizes " + describe(out) + "; it takes " + describe(have_in) +
                                " and returns " + describe(have_out));
}

void CompiledFunction::call(const double* const* arg, double* const* res) const {
  if (busy_.test_and_set(std::memory_order_acquire))
    throw ConcurrentUse(name_ +
                        ": called from two threads at once (one work buffer per CompiledFunction); load "
                        "one instance per thread");
  struct Release {
    std::atomic_flag& f;
    ~Release() { f.clear(std::memory_order_release); }
  } release{busy_};
  for (int i = 0; i < n_in(); ++i) arg_[i] = arg[i];
  for (int i = 0; i < n_out(); ++i) res_[i] = (res[i] && !out_[i].dense()) ? nz_[i].data() : res[i];
  if (eval_(arg_.data(), res_.data(), iw_.data(), w_.data(), mem_) != 0)
    throw std::runtime_error(name_ + ": evaluation failed");
  for (int i = 0; i < n_out(); ++i) {
    if (!res[i] || out_[i].dense()) continue;
    const Sparsity& s = out_[i];
    std::fill(res[i], res[i] + s.rows * s.cols, 0.0);
    for (long long c = 0; c < s.cols; ++c)
      for (long long k = s.colind[c]; k < s.colind[c + 1]; ++k) res[i][c * s.rows + s.row[k]] = nz_[i][k];
  }
}

}  // namespace gpsafe
