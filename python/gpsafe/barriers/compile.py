"""Pack several barriers and a CLF into ONE CasADi Function of ONE packed input.

The input is ``z = [x; p]``: the state followed by every parameter (system parameters first, then
the barriers' and CLF's own parameters in order).  Two Functions are built once:

* ``function``: ``z -> (one output per term)``, named ``"<barrier>.<term>"`` — for composing into a
  symbolic filter program;
* ``packed``: ``z -> out``, all terms stacked in one vector (``layout`` gives the slices).

Calling :class:`CompiledTerms` uses CasADi's ``FunctionBuffer`` on preallocated numpy arrays, which
skips CasADi's per-call argument conversion (about 0.4 us instead of tens of us for ``F(z)``).  The
returned array and the :meth:`CompiledTerms.view` arrays are overwritten by the next call; copy them
if they must be kept.  One instance is not thread-safe.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import casadi as ca
import numpy as np

from gpsafe._checks import real_vector
from gpsafe._interrupt import interrupt_safe
from gpsafe.barriers.clf import CLF
from gpsafe.barriers.hocbf import HOCBF
from gpsafe.systems.control_affine import ControlAffineSystem
from gpsafe.systems.symbolic import ParameterSet

__all__ = ["CompiledTerms", "compile_terms", "compile_true_terms"]


class CompiledTerms:
    """Terms of several barriers/CLF evaluated in one call on a packed ``[x; p]``."""

    def __init__(self, name: str, x: ca.SX, params: ParameterSet, terms: Mapping[str, ca.SX]) -> None:
        self.name = name
        self.n_x = x.numel()
        self.params = params
        z = ca.vertcat(x, params.symbols)
        names, outs, self.shapes, self.layout = [], [], {}, {}
        offset = 0
        for key, expr in terms.items():
            e = ca.densify(ca.SX(expr))
            shape: tuple[int, ...] = () if e.numel() == 1 else (e.numel(),)
            names.append(key)
            outs.append(e)
            self.shapes[key] = shape
            self.layout[key] = slice(offset, offset + e.numel())
            offset += e.numel()
        self.n_out = offset
        self.function = ca.Function(name, [z], outs, ["z"], names)
        flat = ca.vertcat(*[ca.vec(e) for e in outs]) if outs else ca.SX(0, 1)
        self.packed = ca.Function(f"{name}_packed", [z], [flat], ["z"], ["out"])
        self.z = np.zeros(z.numel())
        self.z[self.n_x :] = params.defaults
        self.out = np.zeros(self.n_out)
        self._buf, self._trigger = self.packed.buffer()
        self._buf.set_arg(0, memoryview(self.z))
        self._buf.set_res(0, memoryview(self.out))
        self._views = {k: self.out[s].reshape(self.shapes[k]) for k, s in self.layout.items()}

    # -- parameters -----------------------------------------------------------------------------
    @property
    def param_names(self) -> tuple[str, ...]:
        return self.params.names

    def set_params(self, values: Mapping[str, float] | None = None, **kw: float) -> None:
        """Set parameter values by name (finite numbers only) in the packed input."""
        merged = {**(values or {}), **kw}
        vec = self.params.vector({**dict(zip(self.param_names, self.z[self.n_x :], strict=True)), **merged})
        self.z[self.n_x :] = vec

    def pack(self, x: Any, params: Mapping[str, float] | None = None) -> np.ndarray:
        """A fresh packed input ``[x; p]`` (defaults, overridden by ``params``)."""
        xv = real_vector(x, self.n_x, "state")
        return np.concatenate([xv, self.params.vector(params)])

    # -- evaluation -----------------------------------------------------------------------------
    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Fast path: write ``x`` into the packed input, evaluate, return the (reused) output buffer."""
        self.z[: self.n_x] = x
        self._trigger()
        return self.out

    def trigger(self) -> np.ndarray:
        """Evaluate on the current contents of ``z`` (fastest; write into ``z`` in place —
        rebinding ``self.z`` to a new array would detach it from the CasADi buffer)."""
        self._trigger()
        return self.out

    def view(self, key: str) -> np.ndarray:
        """Live view of one term in the output buffer (updated in place by every call)."""
        return self._views[key]

    def __getitem__(self, key: str) -> np.ndarray:
        return self._views[key]

    def evaluate(self, x: Any, params: Mapping[str, float] | None = None) -> dict[str, np.ndarray]:
        """Checked, allocating evaluation: a dict of copies (state/parameters validated; a term
        that is not finite at the state is a ``ValueError`` naming it)."""
        z = self.pack(
            x, params if params is not None else dict(zip(self.param_names, self.z[self.n_x :], strict=True))
        )
        if not np.isfinite(z[: self.n_x]).all():
            raise ValueError(f"state contains non-finite values: {z[: self.n_x]}")
        out = np.asarray(self.packed(z)).reshape(-1)
        bad = [k for k, s in self.layout.items() if not np.isfinite(out[s]).all()]
        if bad:  # e.g. a state of 1e300: its squares overflow
            raise ValueError(
                f"{self.name}: the term(s) {', '.join(bad)} are not finite at the state "
                f"{z[: self.n_x].tolist()} (the model overflows there)"
            )
        return {k: out[s].reshape(self.shapes[k]).copy() for k, s in self.layout.items()}

    def __repr__(self) -> str:
        return f"CompiledTerms({self.name!r}, n_x={self.n_x}, params={self.param_names}, terms={list(self.layout)})"


def _collect(
    system: ControlAffineSystem, barriers: Sequence[HOCBF], clf: CLF | None, params: ParameterSet | None
) -> ParameterSet:
    seen: set[str] = set()
    pset = ParameterSet(system.params)
    for obj in [*barriers, *([clf] if clf is not None else [])]:
        if obj.system is not system:
            raise ValueError(f"{obj!r} was built on a different system than the one being compiled")
        if obj.name in seen:
            raise ValueError(f"two barriers/CLF share the name {obj.name!r}")
        seen.add(obj.name)
        pset = pset.merged(obj.params)
    if params is not None:
        pset = pset.merged(ParameterSet.coerce(params))
    return pset


def _check_list(barriers: Any) -> list[HOCBF]:
    if isinstance(barriers, HOCBF):
        return [barriers]
    blist = list(barriers)
    for b in blist:
        if not isinstance(b, HOCBF):
            raise TypeError(f"barriers must be HOCBF instances, got {type(b).__name__}")
    return blist


@interrupt_safe  # one CasADi Function of every term: a Ctrl-C there is never lost
def compile_terms(
    system: ControlAffineSystem,
    barriers: Sequence[HOCBF] | HOCBF = (),
    clf: CLF | None = None,
    *,
    name: str = "terms",
    params: ParameterSet | None = None,
) -> CompiledTerms:
    """Every nominal term of ``barriers`` (``beta, a, b, S, Lfr_h, Lf_beta``) and ``clf``
    (``V, LfV, LgV, xi``) as one :class:`CompiledTerms` on the packed ``[x; p]``."""
    blist = _check_list(barriers)
    if clf is not None and not isinstance(clf, CLF):
        raise TypeError(f"clf must be a CLF, got {type(clf).__name__}")
    pset = _collect(system, blist, clf, params)
    terms: dict[str, ca.SX] = {}
    for b in blist:
        terms.update({f"{b.name}.{k}": v for k, v in b.terms().items()})
    if clf is not None:
        terms.update({f"{clf.name}.{k}": v for k, v in clf.terms().items()})
    return CompiledTerms(name, system.x, pset, terms)


def compile_true_terms(
    true_system: ControlAffineSystem,
    barriers: Sequence[HOCBF] | HOCBF = (),
    clf: CLF | None = None,
    *,
    name: str = "true_terms",
) -> CompiledTerms:
    """Ground truth for learning: each barrier's ``a_true, b_true, delta_f, delta_g`` and the CLF's
    ``LfV_true, LgV_true, delta_f, delta_g`` on the true model, plus the nominal levels ``beta``.

    The packed input is ``[x; p_nominal; p_true_only]`` (true parameters matched to nominal ones by
    name).  See :meth:`HOCBF.true_terms` for the definitions.
    """
    blist = _check_list(barriers)
    objs = [*blist, *([clf] if clf is not None else [])]
    if not objs:
        raise ValueError("compile_true_terms needs at least one barrier or a CLF")
    nominal = objs[0].system
    pset = _collect(nominal, blist, clf, None)
    terms: dict[str, ca.SX] = {}
    for obj in objs:
        t, merged = obj.true_terms(true_system)
        pset = pset.merged(merged)
        if isinstance(obj, HOCBF):
            terms[f"{obj.name}.beta"] = obj.beta
        terms.update({f"{obj.name}.{k}": v for k, v in t.items()})
    return CompiledTerms(name, nominal.x, pset, terms)
