"""k barriers of one form ``h(x, θ_i)``, built once, their data ``θ_i`` set at run time.

A field of obstacles, the pairs of an arm's self-collision check or the other agents of a swarm are
many barriers that differ only in their numbers (a centre, a radius).  Writing them as k separate
expressions builds k HOCBFs (k Lie-derivative chains, k relative-degree tests) and bakes the numbers
into the program, so a moved obstacle means a rebuild.  :class:`HOCBFFamily` builds the HOCBF
terms of ``h(x, θ)`` ONCE with a symbolic ``θ`` (d entries) and maps that one Function over the k
data rows; the rows are inputs of the compiled step (the controller's run-time values), so a moving
obstacle set costs no rebuild::

    fam = HOCBFFamily(system, lambda x, c: (x[0] - c[0])**2 + (x[1] - c[1])**2 - c[2]**2, data)

``data`` is ``(k, d)``: one row per barrier.  The relative degree is detected once, at the first
row's data (the family's form decides it, not its numbers; give ``relative_degree=`` to fix it).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

from gpsafe.barriers.hocbf import HOCBF
from gpsafe.systems.control_affine import ControlAffineSystem
from gpsafe.systems.symbolic import ParameterSet

__all__ = ["HOCBFFamily", "family_data"]


def family_data(value: Any, name: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """``value`` as a finite ``(k, d)`` float array (1-D: ``d = 1``), or ``ValueError`` naming
    ``name`` (and the first row holding NaN/Inf); with ``shape`` the size is fixed (the number of
    barriers and of data per barrier are the built program's)."""
    if isinstance(value, (str, bytes)) or isinstance(value, dict):
        raise ValueError(f"{name} must be a (k, d) array of real numbers, got {value!r}")
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged rows
        raise ValueError(f"{name} must be a (k, d) array of real numbers, got {value!r}") from exc
    if a.dtype.kind not in "iuf":
        raise ValueError(
            f"{name} must be a (k, d) array of real numbers, got dtype {a.dtype} ({value!r:.80})"
        )
    a = a.astype(float)
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name} must be a (k, d) array (one row per barrier), got shape {a.shape}")
    if shape is not None and a.shape != tuple(shape):
        raise ValueError(
            f"{name} must have shape {tuple(shape)} (the number of barriers and of data per barrier "
            f"are fixed when the filter is built), got {a.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{name} contains NaN or Inf (row {i}: {a[i].tolist()}; {bad.size} row(s) in all): "
            "every barrier needs finite data"
        )
    return a


class HOCBFFamily:
    """k HOCBFs ``h(x, θ_i)``, one form, one set of terms mapped over the rows of ``data``.

    Parameters
    ----------
    system:
        The nominal :class:`~gpsafe.systems.ControlAffineSystem`.
    h:
        ``h(x, theta) -> SX`` (scalar): the barrier of one member, ``theta`` a column of ``d``
        symbols (one row of ``data``).
    data:
        ``(k, d)`` finite numbers, one row per barrier (the initial run-time values).
    alphas, relative_degree, rd_options:
        As for :class:`~gpsafe.barriers.HOCBF` (one set for every member).
    params:
        Further parameters of ``h`` (their defaults are used, as for an HOCBF in a controller).
    name:
        The family's name; member ``i`` is ``"<name>[i]"``.
    """

    def __init__(
        self,
        system: ControlAffineSystem,
        h: Callable[[ca.SX, ca.SX], Any],
        data: Any,
        alphas: Any = None,
        *,
        relative_degree: int | None = None,
        params: ParameterSet | Any = None,
        name: str = "family",
        rd_options: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(system, ControlAffineSystem):
            raise TypeError(f"system must be a ControlAffineSystem, got {type(system).__name__}")
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"barrier family name must be an identifier, got {name!r}")
        if not callable(h) or isinstance(h, ca.SX):
            raise TypeError(
                f"barrier family {name!r}: h must be a callable h(x, theta) -> SX (theta: one row of data), "
                f"got {type(h).__name__}"
            )
        self.system, self.name = system, name
        self.data = family_data(data, f"barrier family {name!r}: data")
        self.k, self.d = self.data.shape
        theta = ca.SX.sym(f"{name}_theta", self.d)
        tset = ParameterSet()
        for j in range(self.d):
            tset.add_symbol(theta[j], float(self.data[0, j]))
        extra = ParameterSet.coerce(params)
        try:
            hx = h(system.x, theta)
        except Exception as exc:
            raise TypeError(
                f"barrier family {name!r}: h(x, theta) failed on CasADi symbols (x: {system.n}, "
                f"theta: {self.d} = the columns of data): {exc}"
            ) from exc
        #: the member HOCBF with a symbolic theta (its relative degree tested at data[0])
        self.barrier = HOCBF(
            system,
            hx,
            alphas,
            relative_degree=relative_degree,
            params=extra.merged(tset),
            name=name,
            rd_options=rd_options,
        )
        self.r = self.barrier.r
        self.theta = theta
        # every other parameter (system, extra) at its default, as a controller reads them at build
        others = system.params.merged(extra)
        subst = (others.symbols, ca.SX(ca.DM(others.defaults))) if len(others) else None
        outs = [
            self.barrier.h,
            self.barrier.beta,
            self.barrier.a,
            ca.vec(self.barrier.b),
            self.barrier.Lf_beta,
        ]
        if subst is not None:
            outs = [ca.substitute(e, subst[0], subst[1]) for e in outs]
        #: ``(x, theta) -> (h, beta, a, b, Lf_beta)`` of ONE member: the function mapped over the data
        self.function = ca.Function(
            f"{name}_member",
            [system.x, theta],
            [ca.densify(e) for e in outs],
            ["x", "theta"],
            ["h", "beta", "a", "b", "Lf_beta"],
        )
        self.mapped = self.function.map(self.k, "serial")

    @property
    def member_names(self) -> tuple[str, ...]:
        """``"<name>[i]"`` for each row of the data."""
        return tuple(f"{self.name}[{i}]" for i in range(self.k))

    def terms(self, x: Any, columns: Any) -> tuple[Any, Any, Any, Any, Any]:
        """``(h (1×k), beta (r×k), a (1×k), b (m×k), Lf_beta (1×k))`` at ``x`` for the data
        ``columns`` (d×k): the one member function applied to every column (SX or MX arguments)."""
        X = ca.repmat(x, 1, self.k)
        return tuple(self.mapped(X, columns))  # type: ignore[return-value]

    def __repr__(self) -> str:
        return f"HOCBFFamily(name={self.name!r}, k={self.k}, d={self.d}, r={self.r})"
