#include "gpsafe/interrupt.hpp"

namespace gpsafe {

namespace {
InterruptHook g_hook = nullptr;
}  // namespace

void set_interrupt_hook(InterruptHook hook) { g_hook = hook; }

void poll_interrupt() {
  if (g_hook) g_hook();
}

}  // namespace gpsafe
