"""Ctrl-C is never lost inside gpsafe's public entry points that build CasADi graphs.

Python raises ``KeyboardInterrupt`` in whatever Python code runs when SIGINT is handled, and C
extensions drop exceptions raised in the Python code they call: CasADi's SWIG wrappers call Python
helpers (``casadi.DM_from_array``, ``.shape``, ...) while resolving the overloads of ``MX``/``SX``
operations and clear any error they raise ("argument does not convert"). A Ctrl-C landing there —
likely while a barrier's, filter's or controller's graph is built — vanished: a user's script went
on and exited 0.

:func:`interrupt_safe` (a decorator) and :class:`InterruptGuard` (a context manager) close that
hole for the duration of a call: their SIGINT handler raises an :class:`Interrupt` whose
destruction before the call has seen it propagate delivers the Ctrl-C again (from a helper thread,
``_thread.interrupt_main``: the main thread takes it at its next bytecode boundary); and if the call
returns normally although a Ctrl-C arrived during it, the call raises ``KeyboardInterrupt`` on its
way out. Guards nest (the outermost one owns the handler); they are installed only in the main
thread and only over Python's default handler (a caller's own SIGINT handler is left alone), and
the previous handler is restored on exit, so nothing is re-delivered once the call is over.
"""

from __future__ import annotations

import _thread
import functools
import signal
import sys
import threading
import time
import types
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["Interrupt", "InterruptGuard", "interrupt_cause", "interrupt_safe"]

F = TypeVar("F", bound=Callable[..., Any])

_ACTIVE: list[InterruptGuard] = []  # the installed outermost guard (main thread only)


class Interrupt(KeyboardInterrupt):
    """The ``KeyboardInterrupt`` a Ctrl-C raises under a guard. If it is destroyed before the guard
    has seen it propagate (swallowed on the way), the guard delivers the Ctrl-C again."""

    def __init__(self, guard: InterruptGuard | None = None) -> None:
        super().__init__()
        self._guard = guard

    def __del__(self) -> None:
        if self._guard is not None:
            self._guard.dropped()


def interrupt_cause(exc: BaseException | None) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` behind ``exc``, if any: Ctrl-C inside a C extension can surface as
    ``SystemError: <built-in function ...> returned a result with an exception set`` (or another
    wrapper) whose cause/context is the interrupt; it must stop the run, not read as a failure."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def handling_interrupt() -> bool:
    """Whether the running code handles (``except``/``finally``/``__exit__``) an interrupt."""
    return interrupt_cause(sys.exc_info()[1]) is not None


class InterruptGuard:
    """Ctrl-C during the ``with`` block is never lost (see the module doc); ``what`` names the call
    in the ``KeyboardInterrupt`` raised when the block returned although a Ctrl-C arrived."""

    def __init__(self, what: str = "gpsafe") -> None:
        self.what = what
        self.installed = False
        self.settled = False
        self.fired = False
        self.redelivered = 0  # re-deliveries issued and not yet seen by the handler
        self._lock = threading.Lock()
        self._previous: object = None
        self._nested = False

    def __enter__(self) -> InterruptGuard:
        if _ACTIVE:
            self._nested = True  # the outermost guard owns the handler and the exit check
        elif (
            threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler
        ):
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
            self.installed = True
            _ACTIVE.append(self)
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        if not self.installed:
            return
        interrupted = interrupt_cause(exc) is not None
        with self._lock:
            self.settled = True  # no new re-delivery from here on
        deadline = time.monotonic() + 1.0
        while self.redelivered > 0 and time.monotonic() < deadline:
            time.sleep(0)  # let the handler take a re-delivery already on its way (it is ignored now)
        self.installed = False
        _ACTIVE.remove(self)
        signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]
        if self.fired and not interrupted:  # a Ctrl-C arrived and was swallowed: say so now
            raise KeyboardInterrupt(f"interrupted (Ctrl-C during {self.what})") from exc

    def settle(self) -> None:
        """The interrupt has reached the code that handles it: stop re-delivering."""
        with self._lock:
            self.settled = True

    def dropped(self) -> None:
        """An :class:`Interrupt` was destroyed: if it was swallowed, deliver the Ctrl-C again
        (from another thread: raised inside ``__del__`` it would only be printed)."""
        with self._lock:
            if self.installed and not self.settled:
                self.redelivered += 1
                _thread.start_new_thread(self._redeliver, ())

    def _redeliver(self) -> None:
        with self._lock:
            if self.installed and not self.settled:
                _thread.interrupt_main(signal.SIGINT)
            else:
                self.redelivered = max(0, self.redelivered - 1)

    def _on_sigint(self, signum: int, frame: types.FrameType | None) -> None:
        redelivery = self.redelivered > 0
        self.redelivered = max(0, self.redelivered - 1)
        if redelivery and (self.settled or handling_interrupt()):
            return  # the interrupt is already on its way up
        self.fired = True
        if _in_destructor(frame):  # raised here it would be printed and lost
            self.dropped()
            return
        raise Interrupt(self)


def _in_destructor(frame: types.FrameType | None) -> bool:
    while frame is not None:
        if frame.f_code is Interrupt.__del__.__code__:
            return True
        frame = frame.f_back
    return False


def interrupt_safe(fn: F) -> F:
    """Run ``fn`` under an :class:`InterruptGuard` (for entry points that build CasADi graphs)."""
    what = getattr(fn, "__qualname__", getattr(fn, "__name__", "gpsafe"))

    @functools.wraps(fn)
    def guarded(*args: Any, **kwargs: Any) -> Any:
        with InterruptGuard(what):
            return fn(*args, **kwargs)

    return guarded  # type: ignore[return-value]
