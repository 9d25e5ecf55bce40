"""What a campaign is: a grid of tasks, each with a stable key.

A **task** is one closed-loop episode of one method on one scenario for one seed with one set of
open-choice values (the options of its scenario family, :mod:`gpsafe.campaign.families`). Its spec is a JSON object; its **key** is the sha256
of the canonical JSON (sorted keys, no spaces) of the full spec, package version included, so the
same task always has the same key and a changed option or a new release is a new task.

Tasks that share a plant, a seed and the options share their data collection and GP fit: they form
one **group**, the unit of work a Dask worker runs (:func:`gpsafe.campaign.pipeline.run_group`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import operator
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "Campaign",
    "Group",
    "campaign_seeds",
    "canonical_json",
    "scenario_info",
    "task_key",
]


def scenario_info(name: str) -> tuple[str, bool]:
    """``(plant, faulted)`` of a scenario, from the registered family serving it (``ValueError``
    for a scenario no registered family serves)."""
    from gpsafe.campaign.families import family_of

    return family_of(name).scenario_info(name)


def canonical_json(obj: Any) -> str:
    """Sorted keys, no whitespace, floats as Python writes them (round-trip exact); NaN refused."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def task_key(spec: Mapping[str, Any]) -> str:
    """sha256 (hex) of the canonical JSON of a full task spec."""
    return hashlib.sha256(canonical_json(dict(spec)).encode()).hexdigest()


def _version() -> str:
    from gpsafe import __version__

    return __version__


@dataclass(frozen=True)
class Group:
    """Tasks sharing plant, seed and options: one data collection, one GP fit, several episodes."""

    plant: str
    seed: int
    options: dict[str, Any]
    tasks: tuple[dict[str, Any], ...]  # full task specs (each with its "key")

    @property
    def keys(self) -> list[str]:
        return [t["key"] for t in self.tasks]

    def only(self, keys: Iterable[str]) -> Group:
        """The same group restricted to the tasks whose key is in ``keys``."""
        keep = set(keys)
        return Group(self.plant, self.seed, self.options, tuple(t for t in self.tasks if t["key"] in keep))


@dataclass
class Campaign:
    """A grid: scenarios × methods × seeds × every combination of the ``grid`` option values.

    ``methods``: one list for every scenario, or a dict scenario -> list; ``None`` = the Chapter 6
    defaults (clean: every method of Fig. 6.2/6.4, faulted: those of Fig. 6.3/6.5).
    ``seeds``: an int N (seeds 0..N-1) or explicit distinct seeds, integers in ``[0, 2**31 - 1]``.
    A scenario, a method of a scenario or a seed given twice is refused (it would run the same tasks
    again), as is a methods dict leaving a scenario without a method. ``options``: fixed option values;
    ``grid``: option -> list of values swept (each combination is a separate cell).
    ``rho``: the violation probability to certify against (per method × scenario cell); ``None``
    (default): the ``ρ`` each method's ``ψ`` implies where defined, else 0.05
    (:func:`gpsafe.campaign.certify.cell_target`).
    """

    name: str = "campaign"
    scenarios: Sequence[str] = ()
    methods: Sequence[str] | Mapping[str, Sequence[str]] | None = None
    seeds: int | Sequence[int] = 10
    options: Mapping[str, Any] = field(default_factory=dict)
    grid: Mapping[str, Sequence[Any]] = field(default_factory=dict)
    rho: float | None = None

    def __post_init__(self) -> None:
        from gpsafe.campaign.families import family_name, get_family

        if isinstance(self.scenarios, (str, bytes)):
            raise ValueError(f"scenarios must be a list of scenario names, got the string {self.scenarios!r}")
        self.scenarios = list(self.scenarios)
        if not self.scenarios:
            raise ValueError("a campaign needs at least one scenario")
        _refuse_repeats("scenarios", self.scenarios)
        names = sorted({family_name(sc) for sc in self.scenarios})
        if len(names) > 1:
            raise ValueError(f"one campaign runs scenarios of one family, got {', '.join(names)}")
        self.family = get_family(names[0])
        for sc in self.scenarios:
            self.family.scenario_info(sc)  # ValueError for an unknown one
            self.family.check_scenario(sc)  # e.g. a user plant importable: here, not on a worker
        self.seeds = campaign_seeds(self.seeds)
        if self.rho is not None:
            if isinstance(self.rho, bool) or not (0.0 < float(self.rho) < 1.0):
                raise ValueError(f"rho must be in (0, 1), got {self.rho!r}")
            self.rho = float(self.rho)
        known = self.family.all_options()
        for k in list(self.options) + list(self.grid):
            if k not in known:
                raise ValueError(f"unknown option {k!r}; known: {', '.join(known)}")
        for k, vals in self.grid.items():
            if isinstance(vals, (str, bytes)) or not list(vals):
                raise ValueError(f"grid option {k!r} needs a non-empty list of values")
        self.option_sets()  # every value checked now, not on a worker
        self._check_methods()

    def _check_methods(self) -> None:
        """Every scenario has at least one method, none twice, each one runnable there."""
        if isinstance(self.methods, (str, bytes)):
            raise ValueError(f"methods must be a list of method names, got the string {self.methods!r}")
        if isinstance(self.methods, Mapping):
            extra = [sc for sc in self.methods if sc not in self.scenarios]
            if extra:
                raise ValueError(
                    f"methods names scenario(s) not in the campaign: {', '.join(map(repr, extra))} "
                    f"(scenarios: {', '.join(self.scenarios)})"
                )
        for sc in self.scenarios:
            methods = self.methods_for(sc)
            if not methods:
                raise ValueError(f"methods: scenario {sc!r} has no method (give at least one)")
            _refuse_repeats(f"methods of scenario {sc!r}", methods)
            for m in methods:
                self.family.check_method(sc, m)

    def methods_for(self, scenario: str) -> list[str]:
        if self.methods is None:
            return self.family.default_methods(scenario)
        if isinstance(self.methods, Mapping):
            return list(self.methods.get(scenario, []))
        return list(self.methods)

    def defaults(self) -> dict[str, Any]:
        """Every option of the campaign's family at its default."""
        return {k: o.default for k, o in self.family.all_options().items()}

    def option_sets(self) -> list[dict[str, Any]]:
        """Every combination of the grid values over the fixed options and the defaults."""
        fam = self.family
        base = {k: o.default for k, o in fam.options.items()}
        base.update({k: fam.normalise(k, v) for k, v in self.options.items()})
        names = sorted(self.grid)
        combos = itertools.product(*[list(self.grid[n]) for n in names]) if names else [()]
        out = []
        for combo in combos:
            opts = dict(base)
            opts.update({n: fam.normalise(n, v) for n, v in zip(names, combo, strict=True)})
            for k, o in fam.added_options.items():  # at its default an added option is not in the key
                if k in opts and opts[k] == o.default:
                    del opts[k]
            out.append(opts)
        return out

    def tasks(self) -> list[dict[str, Any]]:
        """Every task spec with its key, in a fixed order (options, seed, scenario, method)."""
        return [t for g in self.groups() for t in g.tasks]

    def groups(self) -> list[Group]:
        """The tasks grouped by (options, seed, plant), seeds in order (the order of submission)."""
        version = _version()
        out = []
        plants = list(dict.fromkeys(self.family.scenario_info(sc)[0] for sc in self.scenarios))
        for opts in self.option_sets():
            for seed in self.seeds:
                for plant in plants:
                    tasks = []
                    for sc in self.scenarios:
                        if self.family.scenario_info(sc)[0] != plant:
                            continue
                        for method in self.methods_for(sc):
                            spec = {
                                "scenario": sc,
                                "plant": plant,
                                "method": method,
                                "seed": int(seed),
                                "options": dict(opts),
                                "version": version,
                            }
                            tasks.append({**spec, "key": task_key(spec)})
                    if tasks:
                        out.append(Group(plant, int(seed), dict(opts), tuple(tasks)))
        return out

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "family": self.family.name,
            "scenarios": list(self.scenarios),
            "methods": {sc: self.methods_for(sc) for sc in self.scenarios},
            "seeds": list(self.seeds) if len(self.seeds) <= 20 else f"{len(self.seeds)} seeds",
            "options": dict(self.options),
            "grid": {k: list(v) for k, v in self.grid.items()},
            "rho": self.rho,
        }


#: seeds are integers in [0, MAX_SEED]: a family derives other seeds from them (``1000 + seed``,
#: ``10_000 + seed``) and every one of those must stay a 32-bit unsigned integer
MAX_SEED = 2**31 - 1


def _seed(value: Any, what: str) -> int:
    if isinstance(value, (bool, str, bytes)) or not hasattr(value, "__index__"):
        raise ValueError(f"{what} must be an integer, got {value!r} ({type(value).__name__})")
    seed = operator.index(value)  # int, numpy integers; never a float (1.5 is not truncated)
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"{what} must be in [0, {MAX_SEED}], got {seed}")
    return int(seed)


def campaign_seeds(seeds: Any) -> list[int]:
    """The seed list of ``seeds``: a count N (seeds 0..N-1) or distinct integers in [0, MAX_SEED]
    (``ValueError`` naming the bad entry otherwise: a float, a string, NaN, a negative or huge one)."""
    if isinstance(seeds, (str, bytes)):
        raise ValueError(f"seeds must be a count or a list of integers, got the string {seeds!r}")
    if not isinstance(seeds, Iterable):
        n = _seed(seeds, "seeds (a count)")
        if n < 1:
            raise ValueError(f"seeds must be >= 1, got {n}")
        return list(range(n))
    out = [_seed(s, f"seeds[{i}]") for i, s in enumerate(seeds)]
    if not out:
        raise ValueError("seeds must not be empty")
    _refuse_repeats("seeds", out)
    return out


def _refuse_repeats(what: str, items: Sequence[Any]) -> None:
    """``ValueError`` naming the entries of ``items`` that occur more than once."""
    seen: set[Any] = set()
    twice = [x for x in items if x in seen or seen.add(x)]  # type: ignore[func-returns-value]
    if twice:
        raise ValueError(
            f"{what}: {', '.join(map(repr, dict.fromkeys(twice)))} given more than once "
            "(each would run its tasks again under the same keys)"
        )


def cell_of(task: Mapping[str, Any]) -> tuple[str, str, str]:
    """The certificate cell of a task: (scenario, method, options as canonical JSON)."""
    return (task["scenario"], task["method"], canonical_json(task["options"]))
