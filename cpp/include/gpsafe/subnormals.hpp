// Subnormal numbers flushed to zero for the duration of a GP computation.
//
// The SE kernel between far-apart points underflows through the subnormal range (below about
// 2.2e-308), and the forward substitutions of a posterior then run on subnormal operands, which
// x86 cores handle in microcode: a posterior at n = 300 measured 3-35x slower on real ACC data
// than on well-spread data. A subnormal is below every tolerance the GP uses (variance
// resolution, jitter, pivots) by hundreds of orders of magnitude, so treating it as 0 changes
// no result that can be trusted. The mode is set per call and restored on exit (exceptions
// included), so numpy and the rest of the process keep IEEE gradual underflow.
#pragma once

#if defined(__SSE2__) || defined(_M_X64)
#include <xmmintrin.h>
#endif

namespace gpsafe {

class FlushSubnormals {
 public:
#if defined(__SSE2__) || defined(_M_X64)
  FlushSubnormals() : saved_(_mm_getcsr()) { _mm_setcsr(saved_ | kFlushToZero | kDenormalsAreZero); }
  ~FlushSubnormals() { _mm_setcsr(saved_); }
#else
  FlushSubnormals() = default;  // other architectures: IEEE gradual underflow (correct, slower)
#endif
  FlushSubnormals(const FlushSubnormals&) = delete;
  FlushSubnormals& operator=(const FlushSubnormals&) = delete;

 private:
#if defined(__SSE2__) || defined(_M_X64)
  static constexpr unsigned kFlushToZero = 0x8000;       // MXCSR.FTZ: subnormal results -> 0
  static constexpr unsigned kDenormalsAreZero = 0x0040;  // MXCSR.DAZ: subnormal operands read as 0
  unsigned saved_;
#endif
};

}  // namespace gpsafe
