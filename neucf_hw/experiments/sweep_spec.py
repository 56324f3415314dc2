"""A parameter sweep's grid file, and NeuCF parameters set by dotted name.

Grid file (YAML or JSON)::

    scenarios: [static_1, stop]        # names or scenario files (default: the five of the paper)
    setups: [A]                        # optional: only these setups
    seeds: 3                           # repeats 1..3 (each repeat has its own seed), or a list [1, 4]
    controllers: [neucf, polynomial]   # optional (default both; the first sets the pace)
    grid:                              # every combination of these values...
      initiation_threshold: [0.85, 0.9]
      reach.sigma_exc: [4.0, 5.0]
    sets:                              # ...and/or these parameter sets as they are
      - {governor.rate_accel_cm_s2: 2.0}
    metrics: [error_norm_cm, path_length_cm]   # plotted against each swept parameter

Parameter names are NeuCFParams' fields, nested ones with dots (``reach.sigma_exc``,
``governor.rate_accel_cm_s2``); an unknown name, a value of the wrong type or a combination
NeuCFParams.validate refuses is a SweepError naming it.
"""
from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional

from ..datafile import read_data_file
from ..neucf import NeuCFParams
from .scenarios import Scenario, load_builtin, load_scenario

DEFAULT_SCENARIOS = ("static_1", "static_2", "stop", "switch_1", "switch_2")
DEFAULT_METRICS = ("error_norm_cm", "path_length_cm", "operating_time_s")
KEYS = {"scenarios", "setups", "seeds", "controllers", "grid", "sets", "metrics"}


class SweepError(ValueError):
    """A grid file that cannot be run; the message names the field."""


def _fields(cls) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def parameter_names(cls=NeuCFParams, prefix: str = "") -> list[str]:
    """Every settable (numeric or boolean) parameter, dotted."""
    out = []
    for name, hint in _fields(cls).items():
        if dataclasses.is_dataclass(hint):
            out += parameter_names(hint, f"{prefix}{name}.")
        elif _scalar_kind(hint) is not None:
            out.append(prefix + name)
    return out


def _scalar_kind(hint) -> Optional[tuple[type, bool]]:
    """(float|int|bool, None allowed) for a scalar field, else None."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        base, optional = (args[0] if len(args) == 1 else None), True
    else:
        base, optional = hint, False
    return (base, optional) if base in (float, int, bool) else None


def _coerce(name: str, hint, value: Any) -> Any:
    kind = _scalar_kind(hint)
    if kind is None:
        raise SweepError(f"parameter {name!r} is not a number or a flag; settable: see `neucf sweep --list-params`")
    base, optional = kind
    if value is None and optional:
        return None
    if base is bool:
        if isinstance(value, bool):
            return value
        raise SweepError(f"parameter {name!r} takes true or false, got {value!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise SweepError(f"parameter {name!r} takes a finite number, got {value!r}")
    if base is int:
        if float(value) != int(value):
            raise SweepError(f"parameter {name!r} takes a whole number, got {value!r}")
        return int(value)
    return float(value)


def _set_one(obj, path: list[str], full: str, value: Any):
    fields = _fields(type(obj))
    head = path[0]
    if head not in fields:
        known = [n for n in parameter_names() if n.startswith(full[: len(full) - len(".".join(path))])]
        close = difflib.get_close_matches(full, parameter_names(), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else f"; known: {', '.join(known[:12])} ..."
        raise SweepError(f"unknown NeuCF parameter {full!r}{hint}")
    if len(path) == 1:
        if dataclasses.is_dataclass(fields[head]):
            subs = ", ".join(parameter_names(fields[head], f"{full}.")[:8])
            raise SweepError(f"{full!r} is a group of parameters; name one of them: {subs} ...")
        return dataclasses.replace(obj, **{head: _coerce(full, fields[head], value)})
    inner = getattr(obj, head)
    if not dataclasses.is_dataclass(inner):
        raise SweepError(f"unknown NeuCF parameter {full!r}: {head!r} has no fields")
    return dataclasses.replace(obj, **{head: _set_one(inner, path[1:], full, value)})


def neucf_params(overrides: Mapping[str, Any], base: NeuCFParams = NeuCFParams()) -> NeuCFParams:
    """``base`` with the dotted-name overrides, validated."""
    params = base
    for name, value in overrides.items():
        if not isinstance(name, str) or not name:
            raise SweepError(f"parameter name {name!r} is not a dotted name")
        params = _set_one(params, name.split("."), name, value)
    try:
        params.validate()
    except ValueError as exc:
        raise SweepError(f"parameters {dict(overrides)}: {exc}") from None
    return params


@dataclass(frozen=True)
class SweepSpec:
    scenarios: list[Scenario]
    setups: Optional[set[str]]
    repeats: list[int]
    controllers: tuple[str, ...]
    sets: list[dict[str, Any]]  # dotted name -> value, one dict per parameter set
    metrics: list[str]

    @property
    def swept(self) -> list[str]:
        """The parameter names that take more than one value across the sets."""
        names = sorted({n for s in self.sets for n in s})
        return [n for n in names if len({repr(s.get(n)) for s in self.sets}) > 1]


def metric_names() -> list[str]:
    """The numeric fields of a run's record (what can be plotted), from a record of a made-up run."""
    from .records import Trajectory, TrialResult, record_of

    traj = Trajectory()
    for i in range(40):
        traj.add(0.1 * i, (10.0 + 0.5 * i, 10.0 + 0.3 * i + 0.01 * (i % 3)), (5.0, 3.0), (5.0, 3.0), "moving")
    run = TrialResult("s", "A", 1, "neucf", traj, (30.0, 22.0), False, 0.0, 3.9, [], 0.0, 1, 0.0)
    record = record_of(run, "made-up.csv")
    return sorted(k for k, v in record.items()
                  if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in ("repeat", "reached_id"))


def _list(data: Mapping[str, Any], key: str, where: str) -> Optional[list]:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, (str, int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise SweepError(f"{where}: {key} must be a non-empty list")
    return value


def _scenarios(data, where: str, folder: Path) -> list[Scenario]:
    out = []
    for name in _list(data, "scenarios", where) or list(DEFAULT_SCENARIOS):
        if not isinstance(name, str):
            raise SweepError(f"{where}: scenarios: {name!r} is not a name or a file")
        try:
            if name.endswith((".yaml", ".yml", ".json")):
                path = Path(name) if Path(name).is_absolute() else folder / name
                out.append(load_scenario(path))
            else:
                out.append(load_builtin(name))
        except (OSError, ValueError) as exc:
            raise SweepError(f"{where}: scenarios: {exc}") from None
    return out


def _repeats(data, where: str) -> list[int]:
    seeds = data.get("seeds", 1)
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        if seeds < 1:
            raise SweepError(f"{where}: seeds must be at least 1, got {seeds}")
        return list(range(1, seeds + 1))
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1
                                                           for s in seeds) or len(set(seeds)) != len(seeds):
        raise SweepError(f"{where}: seeds must be a count or a list of distinct repeat numbers >= 1, got {seeds!r}")
    return list(seeds)


def _parameter_sets(data, where: str) -> list[dict[str, Any]]:
    grid = data.get("grid") or {}
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: grid must map parameter names to lists of values")
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}: grid: {name} must be a non-empty list of values")
    sets = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())] if grid else []
    extra = data.get("sets") or []
    if not isinstance(extra, list) or not all(isinstance(s, dict) for s in extra):
        raise SweepError(f"{where}: sets must be a list of mappings (parameter name: value)")
    sets += [dict(s) for s in extra]
    if not sets:
        raise SweepError(f"{where}: give grid (values to combine) and/or sets (parameter sets)")
    for i, s in enumerate(sets):
        try:
            neucf_params(s)
        except SweepError as exc:
            raise SweepError(f"{where}: parameter set {i + 1}: {exc}") from None
    return sets


def _controllers(data, where: str) -> tuple[str, ...]:
    from ..control import make_controller

    names = tuple(_list(data, "controllers", where) or ("neucf", "polynomial"))
    for name in names:
        try:
            make_controller(str(name))
        except ValueError as exc:
            raise SweepError(f"{where}: controllers: {exc}") from None
    return names


def parse_sweep(data: Any, where: str = "<sweep>", folder: Path = Path(".")) -> SweepSpec:
    if not isinstance(data, dict):
        raise SweepError(f"{where}: expected a mapping with {', '.join(sorted(KEYS))}")
    unknown = set(data) - KEYS
    if unknown:
        raise SweepError(f"{where}: unknown key(s) {', '.join(sorted(map(str, unknown)))}; known: {', '.join(sorted(KEYS))}")
    scenarios = _scenarios(data, where, folder)
    setups = _list(data, "setups", where)
    if setups is not None:
        known = {su.name for sc in scenarios for su in sc.setups}
        bad = sorted(set(map(str, setups)) - known)
        if bad:
            raise SweepError(f"{where}: setups: unknown {', '.join(bad)}; the scenarios have {', '.join(sorted(known))}")
    metrics = [str(m) for m in _list(data, "metrics", where) or DEFAULT_METRICS]
    bad = sorted(set(metrics) - set(metric_names()))
    if bad:
        raise SweepError(f"{where}: metrics: unknown {', '.join(bad)}; known: {', '.join(metric_names())}")
    return SweepSpec(scenarios, set(map(str, setups)) if setups else None, _repeats(data, where),
                     _controllers(data, where), _parameter_sets(data, where), metrics)


def load_sweep(path: str | Path) -> SweepSpec:
    path = Path(path)
    return parse_sweep(read_data_file(path, "sweep grid", SweepError), str(path), path.parent)
