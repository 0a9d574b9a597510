"""A sweep's runs: every base scenario x grid point x Monte-Carlo sample x engine, each with a stable id.

A run's id is a hash of what defines it (base scenario, engine, every
override, the duration rule), so the same spec gives the same ids in any
order, on any machine, and a resumed sweep knows which runs are done.  The
samples of a grid point are drawn from a generator seeded by the spec's
``seed`` and the grid point's own values: adding a value to the grid, or
raising ``samples``, leaves the runs already drawn as they were (the first
``n`` samples of a point are the same for any larger ``n``).  Every engine
runs the same parameter sets.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from biped_slide.sweep.spec import SweepSpec, SweepSpecError, base_overrides, base_scenario

#: Draws tried per accepted sample before the constraints are judged unsatisfiable.
MAX_REJECTIONS = 1000


@dataclass(frozen=True)
class RunTask:
    """One run of a sweep, as plain data (sent to worker processes and Ray tasks).

    Attributes
    ----------
    run_id : str
        16 hex digits of the SHA-256 of the run's definition.
    scenario : str
        The base scenario (shipped name or file).
    engine : str
    overrides : dict
        Every dotted key set on the base scenario: ``[set]``, the grid point, the sample.
    duration : dict
        The :class:`~biped_slide.sweep.spec.DurationRule` as a dict.
    point : int
        Index of the grid point (in the spec's order).
    sample : int
        Index of the sample at that point (-1 without ``[random]``).
    """

    run_id: str
    scenario: str
    engine: str
    overrides: dict[str, Any] = field(default_factory=dict)
    duration: dict[str, Any] = field(default_factory=dict)
    point: int = 0
    sample: int = -1


def canonical(data: Any) -> str:
    """JSON with sorted keys and exact floats (``repr``): the text a run id hashes."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True)


def run_id(scenario: str, engine: str, overrides: dict[str, Any], duration: dict[str, Any]) -> str:
    """The id of a run: 16 hex digits of SHA-256 over its canonical definition."""
    text = canonical({"scenario": scenario, "engine": engine, "overrides": overrides, "duration": duration})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _rng(seed: int, point: dict[str, Any]) -> np.random.Generator:
    digest = hashlib.sha256(canonical(point).encode()).digest()
    words = [int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4)]
    return np.random.default_rng([seed, *words])


def _normalise(value: Any, template: Any) -> Any:
    """An int given for a float key as that float (``1`` and ``1.0`` are the same run)."""
    if isinstance(template, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def grid_points(spec: SweepSpec) -> list[dict[str, Any]]:
    """The grid's points in order (the last key varying fastest; keys in the file's order)."""
    keys = list(spec.grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(spec.grid[k] for k in keys))]


def expand(spec: SweepSpec, samples: int | None = None) -> list[RunTask]:
    """Every run of ``spec``, in a deterministic order, without repeats.

    Parameters
    ----------
    spec : SweepSpec
    samples : int, optional
        Monte-Carlo samples per grid point instead of the spec's (a smaller
        sweep whose runs are a subset of the full one's).

    Raises
    ------
    SweepSpecError
        When the constraints reject every draw at a grid point (or every grid point).
    """
    n_samples = spec.samples if samples is None else int(samples)
    if spec.random and n_samples < 1:
        raise SweepSpecError(f"sweep spec {spec.source!r}: samples must be >= 1 with [random], got {n_samples}")
    duration = {"predicted": spec.duration.predicted, "settle_s": spec.duration.settle_s, "cap_s": spec.duration.cap_s}
    tasks: list[RunTask] = []
    seen: set[str] = set()
    points = grid_points(spec)
    keys = sorted(spec.random)
    for base in spec.scenarios:
        scenario = base.scenario
        template = base_scenario(spec, base).values
        fixed = {k: _normalise(v, template.get(k)) for k, v in base_overrides(spec, base).items()}
        for index, raw_point in enumerate(points):
            point = {k: _normalise(v, template.get(k)) for k, v in raw_point.items()}
            draws: list[tuple[int, dict[str, Any]]] = []
            if spec.random:
                rng = _rng(spec.seed, point)
                for j in range(n_samples):
                    for _attempt in range(MAX_REJECTIONS):
                        sample = {k: _normalise(spec.random[k].draw(rng), template.get(k)) for k in keys}
                        if _accepted(spec, {**template, **fixed, **point, **sample}):
                            break
                    else:
                        raise SweepSpecError(
                            f"sweep spec {spec.source!r}: the constraints rejected "
                            f"{MAX_REJECTIONS} draws in a row at grid point {point}"
                        )
                    draws.append((j, sample))
            elif _accepted(spec, {**template, **fixed, **point}):
                draws.append((-1, {}))
            for j, sample in draws:
                overrides = dict(sorted({**fixed, **point, **sample}.items()))
                for engine in spec.engines:
                    rid = run_id(scenario, engine, overrides, duration)
                    if rid in seen:
                        continue
                    seen.add(rid)
                    tasks.append(RunTask(rid, scenario, engine, overrides, duration, index, j))
    if not tasks:
        raise SweepSpecError(f"sweep spec {spec.source!r}: no run is left (the constraints reject every grid point)")
    return tasks


def _accepted(spec: SweepSpec, values: dict[str, Any]) -> bool:
    return all(c.holds(values) for c in spec.constraints)
