// Refusing, not racing: a guard that makes concurrent use of one object from two threads a clear
// error instead of a data race (use-after-free when a GP reallocates under a running episode,
// two episodes interleaving one integrator).
//
// exclusive(): one thread at a time; re-entrant in the thread that holds it (an episode holds
// its plant and still calls the plant's own methods). shared(): any number of readers while no
// other thread holds the object exclusively. A request that conflicts throws ConcurrentUse at
// once; nothing ever blocks. Copying an object copies no lease: the copy starts unused.
#pragma once

#include <mutex>
#include <stdexcept>
#include <string>
#include <string_view>
#include <thread>

namespace gpsafe {

class ConcurrentUse : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

class UseGuard {
 public:
  UseGuard() = default;
  UseGuard(const UseGuard&) {}
  UseGuard& operator=(const UseGuard&) { return *this; }

  // Releases its lease when destroyed.
  class Lease {
   public:
    Lease() = default;
    Lease(Lease&& o) noexcept : g_(o.g_), shared_(o.shared_) { o.g_ = nullptr; }
    Lease& operator=(Lease&& o) noexcept {
      if (this != &o) {
        release();
        g_ = o.g_;
        shared_ = o.shared_;
        o.g_ = nullptr;
      }
      return *this;
    }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    ~Lease() { release(); }

   private:
    friend class UseGuard;
    Lease(const UseGuard* g, bool shared) : g_(g), shared_(shared) {}
    void release() {
      if (g_) g_->release(shared_);
      g_ = nullptr;
    }
    const UseGuard* g_ = nullptr;
    bool shared_ = false;
  };

  // `what` names the object and the operation for the error message (only read when refusing,
  // so a literal costs no allocation on the fast path).
  Lease exclusive(std::string_view what) const {
    std::lock_guard<std::mutex> lock(m_);
    const auto me = std::this_thread::get_id();
    if (readers_ > 0 || (depth_ > 0 && owner_ != me))
      throw ConcurrentUse(std::string(what) + ": the object is in use by another thread" +
                          (readers_ > 0 ? " (a running native episode reads it)" : "") +
                          "; use one object per thread, or wait until the other call has returned");
    owner_ = me;
    ++depth_;
    return Lease(this, false);
  }
  Lease shared(std::string_view what) const {
    std::lock_guard<std::mutex> lock(m_);
    if (depth_ > 0 && owner_ != std::this_thread::get_id())
      throw ConcurrentUse(std::string(what) +
                          ": the object is being modified or run by another thread; use one object per "
                          "thread, or wait until the other call has returned");
    ++readers_;
    return Lease(this, true);
  }

 private:
  void release(bool shared) const {
    std::lock_guard<std::mutex> lock(m_);
    if (shared)
      --readers_;
    else
      --depth_;
  }
  mutable std::mutex m_;
  mutable int readers_ = 0, depth_ = 0;
  mutable std::thread::id owner_;
};

}  // namespace gpsafe
