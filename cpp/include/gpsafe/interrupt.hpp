// A hook that long loops in the core poll, so a user can stop them (Ctrl-C). The core itself
// knows nothing of Python: the Python module installs a hook that raises KeyboardInterrupt
// (by throwing) when a signal is pending. Without a hook, polling does nothing.
#pragma once

namespace gpsafe {

using InterruptHook = void (*)();

// Install (or, with nullptr, remove) the hook. Not thread-safe: call once at start-up.
void set_interrupt_hook(InterruptHook hook);
// Calls the hook, which may throw; the caller must leave its object in a valid state.
void poll_interrupt();

}  // namespace gpsafe
