"""A sweep's specification: a TOML file of base scenarios, engines, a grid, seeded distributions and rules.

The format (``docs/sweeps.md`` has the whole of it)::

    [sweep]
    name = "quick"
    scenarios = ["stand-recovery",       # shipped names or scenario .toml files, or tables
                 { scenario = "sine-friction", set = { release.speed = 0.6 } }]  # with their own overrides
    engines = ["reference", "pybullet"]
    seed = 0                             # seeds the Monte-Carlo samples
    samples = 4                          # samples per grid point (0: the grid alone)
    constraints = ["friction.amplitude <= friction.mean"]

    [duration]                           # each run lasts until settle_s after the predicted stop
    predicted = true
    settle_s = 4.0
    cap_s = 30.0                         # the prediction's horizon

    [success]                            # not fallen, and at the end:
    final_mode = "standing"
    max_final_torso_deg = 5.0

    [set]                                # fixed overrides of every run
    friction.amplitude = 0.0

    [grid]                               # every combination of these values
    release.speed = [0.5, 1.0]
    friction.mean = { linspace = [0.1, 0.2, 3] }

    [random]                             # one draw per sample
    release.perturbation = { uniform = [0.0, 0.01] }
    scenario.seed = { integer = [0, 1000000] }

    [[heatmap]]                          # success maps over two axes
    x = "release.speed"
    y = "friction.mean"

Any scenario key (``release.speed``) or controller key (``sliding.epsilon``)
may be set, gridded or drawn; :func:`load_spec` checks each against the
base scenarios (an unknown key is an error naming it).
"""

from __future__ import annotations

import math
import operator
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from biped_slide.errors import BipedSlideError
from biped_slide.scenario import ENGINES, Scenario, load_scenario, scenario_names


class SweepSpecError(BipedSlideError):
    """A sweep specification that cannot be used (the message names the file and the bad entry)."""


#: Distribution kinds of ``[random]`` and their parameters.
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "integer", "choice")
#: Range kinds of ``[grid]`` besides a plain list.
RANGES = ("linspace", "range")
_LEAF_KEYS = set(DISTRIBUTIONS) | set(RANGES) | {"weights", "clip"}
_OPS: dict[str, Callable[[Any, Any], bool]] = {
    "<=": operator.le,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    ">": operator.gt,
}
#: Columns other than swept keys that a heat map may use.
EXTRA_AXES = ("scenario", "engine", "predicted_stop_s", "mu_star_jump", "stop_margin_deg")


def sweep_names() -> list[str]:
    """Names of the shipped sweep specifications (``biped_slide/config/sweeps/``)."""
    folder = resources.files("biped_slide.config") / "sweeps"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def spec_path(name_or_path: str | Path) -> Path:
    """A shipped sweep's file by name, or the given file."""
    text = str(name_or_path)
    if text in sweep_names():
        return Path(str(resources.files("biped_slide.config") / "sweeps" / f"{text}.toml"))
    path = Path(text)
    if not path.is_file():
        raise SweepSpecError(f"unknown sweep {text!r}; the shipped ones are {sweep_names()}, or give a .toml file")
    return path


# ---------------------------------------------------------------------------- distributions
@dataclass(frozen=True)
class Distribution:
    """One ``[random]`` entry: ``kind`` with its ``args`` (for ``choice``, the options, each a value or a Distribution).

    Draws use a :class:`numpy.random.Generator`; each draw consumes the
    same number of generator calls for the same outcome, so samples are
    reproducible from the seed.
    """

    kind: str
    args: tuple
    weights: tuple[float, ...] | None = None
    clip: tuple[float, float] | None = None

    def draw(self, rng: np.random.Generator) -> Any:
        """One value (Python float, int, str or bool)."""
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(self.args[0]), math.log(self.args[1]))))
        if self.kind == "normal":
            x = float(rng.normal(self.args[0], self.args[1]))
            return x if self.clip is None else float(min(max(x, self.clip[0]), self.clip[1]))
        if self.kind == "integer":
            return int(rng.integers(self.args[0], self.args[1], endpoint=True))
        k = int(rng.choice(len(self.args), p=None if self.weights is None else np.array(self.weights)))
        option = self.args[k]
        return option.draw(rng) if isinstance(option, Distribution) else option

    def representative(self) -> Any:
        """A value in the support (for checking the key against a scenario)."""
        if self.kind in ("uniform", "loguniform", "integer"):
            return self.args[0]
        if self.kind == "normal":
            return self.args[0] if self.clip is None else min(max(self.args[0], self.clip[0]), self.clip[1])
        first = self.args[0]
        return first.representative() if isinstance(first, Distribution) else first

    def leaves(self) -> list[Any]:
        """Every value the check should try: the ends of a range, each option of a choice."""
        if self.kind in ("uniform", "loguniform", "integer"):
            return [self.args[0], self.args[1]]
        if self.kind == "normal":
            return [self.representative()]
        out: list[Any] = []
        for option in self.args:
            out += option.leaves() if isinstance(option, Distribution) else [option]
        return out


def _number(where: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise SweepSpecError(f"{where}: expected a finite number, got {x!r}")
    return x


def parse_distribution(where: str, table: Any) -> Distribution:
    """A ``[random]`` value: ``{uniform = [lo, hi]}``, ``{loguniform = [lo, hi]}``, ``{normal = [mean, std]}``
    (optional ``clip = [lo, hi]``), ``{integer = [lo, hi]}`` (both ends included) or ``{choice = [...]}``
    (optional ``weights``; an option may itself be a distribution table, which makes a mixture)."""
    if not isinstance(table, dict):
        raise SweepSpecError(
            f"{where}: expected a distribution table such as {{ uniform = [0.0, 1.0] }}, got {table!r}"
        )
    kinds = [k for k in table if k in DISTRIBUTIONS]
    extra = sorted(set(table) - set(DISTRIBUTIONS) - {"weights", "clip"})
    if len(kinds) != 1 or extra:
        raise SweepSpecError(
            f"{where}: expected exactly one of {list(DISTRIBUTIONS)} (and weights/clip), got {table!r}"
        )
    kind = kinds[0]
    args = table[kind]
    if not isinstance(args, list):
        raise SweepSpecError(f"{where}: {kind} takes a list, got {args!r}")
    if "weights" in table and kind != "choice":
        raise SweepSpecError(f"{where}: weights go with choice only")
    if "clip" in table and kind != "normal":
        raise SweepSpecError(f"{where}: clip goes with normal only")
    if kind == "choice":
        if not args:
            raise SweepSpecError(f"{where}: choice needs at least one option")
        options = tuple(
            parse_distribution(f"{where} option {i}", o) if isinstance(o, dict) else o for i, o in enumerate(args)
        )
        weights = None
        if "weights" in table:
            w = table["weights"]
            if not isinstance(w, list) or len(w) != len(args) or any(_number(where, x) < 0 for x in w) or sum(w) <= 0:
                raise SweepSpecError(f"{where}: weights must be {len(args)} nonnegative numbers, got {w!r}")
            total = float(sum(w))
            weights = tuple(float(x) / total for x in w)
        return Distribution(kind, options, weights)
    if len(args) != 2:
        raise SweepSpecError(f"{where}: {kind} takes two numbers, got {args!r}")
    a, b = (_number(where, x) for x in args)
    if kind == "integer":
        if not all(isinstance(x, int) for x in args) or a > b:
            raise SweepSpecError(f"{where}: integer takes two integers lo <= hi, got {args!r}")
        return Distribution(kind, (int(a), int(b)))
    if kind == "normal":
        if b < 0:
            raise SweepSpecError(f"{where}: normal's standard deviation must be >= 0, got {b!r}")
        clip = None
        if "clip" in table:
            c = table["clip"]
            if not isinstance(c, list) or len(c) != 2 or _number(where, c[0]) > _number(where, c[1]):
                raise SweepSpecError(f"{where}: clip must be [lo, hi] with lo <= hi, got {c!r}")
            clip = (float(c[0]), float(c[1]))
        return Distribution(kind, (float(a), float(b)), clip=clip)
    if a > b or (kind == "loguniform" and a <= 0):
        rule = "0 < lo <= hi" if kind == "loguniform" else "lo <= hi"
        raise SweepSpecError(f"{where}: {kind} takes [lo, hi] with {rule}, got {args!r}")
    return Distribution(kind, (float(a), float(b)))


def parse_grid_values(where: str, value: Any) -> list[Any]:
    """A ``[grid]`` value: a list, ``{linspace = [lo, hi, n]}`` or ``{range = [start, stop, step]}`` (stop included
    when on the grid)."""
    if isinstance(value, list):
        if not value:
            raise SweepSpecError(f"{where}: an empty list of values")
        return list(value)
    if isinstance(value, dict) and len(value) == 1 and next(iter(value)) in RANGES:
        kind, args = next(iter(value.items()))
        if not isinstance(args, list) or len(args) != 3:
            raise SweepSpecError(f"{where}: {kind} takes three numbers, got {args!r}")
        a, b, c = (_number(where, x) for x in args)
        if kind == "linspace":
            if not isinstance(args[2], int) or c < 1:
                raise SweepSpecError(f"{where}: linspace's count must be a positive integer, got {args[2]!r}")
            return [float(x) for x in np.linspace(a, b, int(c))]
        if c <= 0 or b < a:
            raise SweepSpecError(f"{where}: range takes [start, stop, step] with start <= stop and step > 0")
        n = math.floor((b - a) / c + 1e-9) + 1
        if all(isinstance(x, int) for x in args):
            return [int(a + i * c) for i in range(n)]
        return [float(round(a + i * c, 12)) for i in range(n)]
    raise SweepSpecError(
        f"{where}: expected a list of values, {{ linspace = [lo, hi, n] }} or "
        f"{{ range = [start, stop, step] }}, got {value!r}"
    )


# ---------------------------------------------------------------------------- constraints
@dataclass(frozen=True)
class Constraint:
    """``"left op right"``: a key compared with a key or a TOML value (``friction.amplitude <= friction.mean``)."""

    text: str
    left: str
    op: str
    right: Any
    right_is_key: bool

    def holds(self, values: dict[str, Any]) -> bool:
        """True if the constraint holds for these resolved values."""
        right = values[self.right] if self.right_is_key else self.right
        try:
            return bool(_OPS[self.op](values[self.left], right))
        except TypeError:
            raise SweepSpecError(
                f"constraint {self.text!r}: cannot compare {values[self.left]!r} with {right!r}"
            ) from None


_KEY = r"[A-Za-z_][\w-]*(?:\.[A-Za-z_][\w-]*)+"


def parse_constraint(where: str, text: Any) -> Constraint:
    """``"key op key"`` or ``"key op value"``, op one of <=, <, >=, >, ==, !=."""
    if not isinstance(text, str):
        raise SweepSpecError(f'{where}: a constraint is a string such as "friction.amplitude <= friction.mean"')
    m = re.fullmatch(rf"\s*({_KEY})\s*(<=|>=|==|!=|<|>)\s*(.+?)\s*", text)
    if m is None:
        raise SweepSpecError(f"{where}: cannot read constraint {text!r}; write 'key op key' or 'key op value'")
    left, op, right = m.groups()
    if re.fullmatch(_KEY, right):
        return Constraint(text, left, op, right, True)
    try:
        value = tomllib.loads(f"v = {right}")["v"]
    except tomllib.TOMLDecodeError:
        raise SweepSpecError(f"{where}: constraint {text!r}: {right!r} is neither a key nor a TOML value") from None
    return Constraint(text, left, op, value, False)


# ---------------------------------------------------------------------------- the spec
@dataclass(frozen=True)
class BaseScenario:
    """A base scenario of a sweep and the overrides of its own (applied over ``[set]``).

    Attributes
    ----------
    scenario : str
        A shipped name, or a scenario file's absolute path.
    fixed : dict
        Dotted key -> value for this base scenario's runs only.
    """

    scenario: str
    fixed: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class HeatMap:
    """A success map over two axes (``bins`` cells along a continuous axis)."""

    x: str
    y: str
    bins: int = 6


@dataclass(frozen=True)
class SuccessRule:
    """A run succeeds when it has not fallen and, at its end, is in ``final_mode`` with |torso| <= the bound."""

    final_mode: str = "standing"
    max_final_torso_deg: float = 5.0


@dataclass(frozen=True)
class DurationRule:
    """How long each run lasts: ``settle_s`` after the predicted stop (capped at ``cap_s``), or the scenario's."""

    predicted: bool = True
    settle_s: float = 4.0
    cap_s: float = 30.0


@dataclass
class SweepSpec:
    """A parsed sweep specification.

    Attributes
    ----------
    name : str
    source : str
        The file it came from.
    scenarios : list of BaseScenario
        Base scenarios (shipped names or paths, each with its own overrides).
    engines : list of str
    seed : int
    samples : int
        Monte-Carlo samples per grid point (0: the grid points alone).
    fixed : dict
        ``[set]``: dotted key -> value for every run.
    grid : dict
        ``[grid]``: dotted key -> list of values.
    random : dict
        ``[random]``: dotted key -> :class:`Distribution`.
    constraints : list of Constraint
    duration : DurationRule
    success : SuccessRule
    heatmaps : list of HeatMap
    worst : int
        How many worst cases the summary lists.
    """

    name: str
    source: str
    scenarios: list[BaseScenario]
    engines: list[str]
    seed: int = 0
    samples: int = 0
    fixed: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    random: dict[str, Distribution] = field(default_factory=dict)
    constraints: list[Constraint] = field(default_factory=list)
    duration: DurationRule = field(default_factory=DurationRule)
    success: SuccessRule = field(default_factory=SuccessRule)
    heatmaps: list[HeatMap] = field(default_factory=list)
    worst: int = 10

    @property
    def swept_keys(self) -> list[str]:
        """The keys that vary from run to run."""
        return sorted(set(self.grid) | set(self.random))

    def as_dict(self) -> dict:
        """The spec as plain data (for ``spec.json`` beside the results)."""

        def dist(d: Distribution) -> dict:
            args = [dist(a) if isinstance(a, Distribution) else a for a in d.args]
            out: dict[str, Any] = {d.kind: args}
            if d.weights is not None:
                out["weights"] = list(d.weights)
            if d.clip is not None:
                out["clip"] = list(d.clip)
            return out

        return {
            "name": self.name,
            "source": self.source,
            "scenarios": [{"scenario": b.scenario, "set": b.fixed} for b in self.scenarios],
            "engines": self.engines,
            "seed": self.seed,
            "samples": self.samples,
            "set": self.fixed,
            "grid": self.grid,
            "random": {k: dist(v) for k, v in self.random.items()},
            "constraints": [c.text for c in self.constraints],
            "duration": vars(self.duration),
            "success": vars(self.success),
            "heatmap": [vars(h) for h in self.heatmaps],
            "worst": self.worst,
        }


def _flatten(where: str, tree: dict, leaf: Callable[[Any], bool], prefix: str = "") -> dict[str, Any]:
    """Dotted keys of nested tables (``release.speed = [...]`` in TOML is ``{"release": {"speed": [...]}}``)."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not leaf(v):
            out.update(_flatten(where, v, leaf, key + "."))
        else:
            if "." not in key:
                raise SweepSpecError(f"{where}: {key!r} is not a dotted key such as release.speed")
            out[key] = v
    return out


def _table(where: str, data: dict, name: str) -> dict:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise SweepSpecError(f"{where}: [{name}] must be a table")
    return value


def _known(where: str, table: dict, names: tuple[str, ...], label: str) -> None:
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise SweepSpecError(f"{where}: unknown key(s) {unknown} in [{label}]; expected {list(names)}")


def _resolve_scenario(text: Any, folder: Path, where: str) -> str:
    if not isinstance(text, str) or not text:
        raise SweepSpecError(f"{where}: a scenario is a shipped name or a .toml file, got {text!r}")
    if text in scenario_names():
        return text
    path = Path(text)
    if not path.is_absolute() and (folder / path).is_file():
        path = folder / path
    if not path.is_file():
        raise SweepSpecError(
            f"{where}: unknown scenario {text!r}; the shipped ones are {scenario_names()}, or give a .toml file"
        )
    return str(path.resolve())


def load_spec(name_or_path: str | Path, validate: bool = True) -> SweepSpec:
    """Read and check a sweep specification (a shipped name such as ``quick``, or a TOML file).

    Parameters
    ----------
    name_or_path : str or Path
    validate : bool
        Check every key and value against the base scenarios (an unknown key,
        a value of the wrong type); off, only the file's own structure is checked.
    """
    path = spec_path(name_or_path)
    where = f"sweep spec {str(path)!r}"
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SweepSpecError(f"{where} is not valid TOML: {exc}") from None
    except OSError as exc:
        raise SweepSpecError(f"cannot read {where}: {exc.strerror or exc}") from None
    _known(where, data, ("sweep", "duration", "success", "set", "grid", "random", "heatmap", "summary"), "top level")
    head = _table(where, data, "sweep")
    _known(where, head, ("name", "scenarios", "engines", "seed", "samples", "constraints"), "sweep")
    raw = head.get("scenarios")
    raw = [raw] if isinstance(raw, str | dict) else raw
    if not isinstance(raw, list) or not raw:
        raise SweepSpecError(f"{where}: [sweep] scenarios must be a list of scenario names or files")
    scenarios = []
    for entry in raw:
        if isinstance(entry, dict):
            if set(entry) - {"scenario", "set"}:
                raise SweepSpecError(f"{where}: a [sweep] scenarios entry takes scenario and set, got {sorted(entry)}")
            own = entry.get("set", {})
            if not isinstance(own, dict):
                raise SweepSpecError(f"{where}: a scenario's set must be a table of key = value")
            scenarios.append(
                BaseScenario(
                    _resolve_scenario(entry.get("scenario"), path.parent, where),
                    _flatten(f"{where} [sweep] scenarios", own, lambda v: False),
                )
            )
        else:
            scenarios.append(BaseScenario(_resolve_scenario(entry, path.parent, where)))
    engines = head.get("engines", list(ENGINES))
    if isinstance(engines, str):
        engines = [engines]
    if not isinstance(engines, list) or not engines or any(e not in ENGINES for e in engines):
        raise SweepSpecError(f"{where}: [sweep] engines must be a list of {list(ENGINES)}, got {engines!r}")
    if len(set(engines)) != len(engines) or len(set(map(repr, scenarios))) != len(scenarios):
        raise SweepSpecError(f"{where}: [sweep] scenarios and engines must not repeat")
    seed, samples = head.get("seed", 0), head.get("samples", 0)
    for key, value in (("seed", seed), ("samples", samples)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise SweepSpecError(f"{where}: [sweep] {key} must be an integer >= 0, got {value!r}")
    name = head.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise SweepSpecError(f"{where}: [sweep] name must be a string")

    def is_range(v: dict) -> bool:
        return bool(set(v) & set(RANGES))

    def is_distribution(v: dict) -> bool:  # or a table of no tables: a misspelt distribution
        return bool(set(v) & _LEAF_KEYS) or not any(isinstance(x, dict) for x in v.values())

    fixed = _flatten(f"{where} [set]", _table(where, data, "set"), lambda v: False)
    grid = {
        k: parse_grid_values(f"{where} [grid] {k}", v)
        for k, v in _flatten(f"{where} [grid]", _table(where, data, "grid"), is_range).items()
    }
    random = {
        k: parse_distribution(f"{where} [random] {k}", v)
        for k, v in _flatten(f"{where} [random]", _table(where, data, "random"), is_distribution).items()
    }
    if samples and not random:
        raise SweepSpecError(f"{where}: [sweep] samples = {samples} but [random] is empty")
    if random and not samples:
        raise SweepSpecError(f"{where}: [random] needs [sweep] samples >= 1")
    for a, b, la, lb in (
        (fixed, grid, "set", "grid"),
        (fixed, random, "set", "random"),
        (grid, random, "grid", "random"),
    ):
        both = sorted(set(a) & set(b))
        if both:
            raise SweepSpecError(f"{where}: key(s) {both} are in both [{la}] and [{lb}]")
    for b in scenarios:
        both = sorted(set(b.fixed) & (set(grid) | set(random)))
        if both:
            raise SweepSpecError(f"{where}: key(s) {both} of scenario {b.scenario!r}'s set are also swept")
    raw_constraints = head.get("constraints", [])
    if not isinstance(raw_constraints, list):
        raise SweepSpecError(f"{where}: [sweep] constraints must be a list of strings")
    constraints = [parse_constraint(f"{where} [sweep] constraints", c) for c in raw_constraints]

    dur = _table(where, data, "duration")
    _known(where, dur, ("predicted", "settle_s", "cap_s"), "duration")
    duration = DurationRule(
        predicted=dur.get("predicted", True),
        settle_s=float(_number(f"{where} [duration] settle_s", dur.get("settle_s", 4.0))),
        cap_s=float(_number(f"{where} [duration] cap_s", dur.get("cap_s", 30.0))),
    )
    if not isinstance(duration.predicted, bool) or duration.settle_s <= 0 or duration.cap_s <= 0:
        raise SweepSpecError(f"{where}: [duration] predicted must be true/false, settle_s and cap_s positive")
    if duration.predicted:
        if "scenario.duration" in {*fixed, *grid, *random, *(k for b in scenarios for k in b.fixed)}:
            raise SweepSpecError(
                f"{where}: scenario.duration is set by [duration] predicted = true; set it to false "
                f"to give the duration yourself"
            )
    suc = _table(where, data, "success")
    _known(where, suc, ("final_mode", "max_final_torso_deg"), "success")
    success = SuccessRule(
        final_mode=suc.get("final_mode", "standing"),
        max_final_torso_deg=float(
            _number(f"{where} [success] max_final_torso_deg", suc.get("max_final_torso_deg", 5.0))
        ),
    )
    if success.final_mode not in ("standing", "sliding") or success.max_final_torso_deg < 0:
        raise SweepSpecError(f"{where}: [success] final_mode must be standing or sliding, max_final_torso_deg >= 0")

    maps = data.get("heatmap", [])
    maps = [maps] if isinstance(maps, dict) else maps
    if not isinstance(maps, list) or not all(isinstance(m, dict) for m in maps):
        raise SweepSpecError(f"{where}: [[heatmap]] entries must be tables with x and y")
    heatmaps = []
    axes = set(grid) | set(random) | set(EXTRA_AXES)
    for m in maps:
        _known(where, m, ("x", "y", "bins"), "heatmap")
        x, y, bins = m.get("x"), m.get("y"), m.get("bins", 6)
        for axis in (x, y):
            if axis not in axes:
                raise SweepSpecError(f"{where}: heat map axis {axis!r} is not a swept key; choose from {sorted(axes)}")
        if x == y or isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
            raise SweepSpecError(f"{where}: a heat map needs two different axes and bins >= 1")
        heatmaps.append(HeatMap(x, y, bins))
    summ = _table(where, data, "summary")
    _known(where, summ, ("worst",), "summary")
    worst = summ.get("worst", 10)
    if isinstance(worst, bool) or not isinstance(worst, int) or worst < 0:
        raise SweepSpecError(f"{where}: [summary] worst must be an integer >= 0")

    spec = SweepSpec(
        name,
        str(path),
        scenarios,
        engines,
        seed,
        samples,
        fixed,
        grid,
        random,
        constraints,
        duration,
        success,
        heatmaps,
        worst,
    )
    if validate:
        check_keys(spec)
    return spec


def base_overrides(spec: SweepSpec, base: BaseScenario) -> dict[str, Any]:
    """The fixed overrides of a base scenario's runs: ``[set]``, then the scenario's own."""
    return {**spec.fixed, **base.fixed}


def base_scenario(spec: SweepSpec, base: BaseScenario) -> Scenario:
    """A base scenario with its fixed overrides applied."""
    try:
        return load_scenario(base.scenario, overrides=base_overrides(spec, base))
    except BipedSlideError as exc:
        raise SweepSpecError(f"sweep spec {spec.source!r}: [set] on scenario {base.scenario!r}: {exc}") from None


def check_keys(spec: SweepSpec) -> None:
    """Check every swept key against each base scenario (with the ``[set]`` values).

    A key passes when one of its values (a grid's values, a distribution's
    ends and options), set alone on the base scenario, loads; if none does,
    the first one's error is reported, naming the key (an unknown key fails
    for every value).  The values of one key must be of one type.
    Combinations are not tried: one that a scenario refuses (say a friction
    amplitude above its mean) makes that run fail, recorded with its
    traceback; ``[sweep] constraints`` keep such runs out of the sweep.
    """
    keys = spec.swept_keys
    for b in spec.scenarios:
        base, fixed, scenario = base_scenario(spec, b), base_overrides(spec, b), b.scenario
        for key in keys:
            values = spec.grid[key] if key in spec.grid else spec.random[key].leaves()
            kinds = {_kind(v) for v in values}
            if len(kinds) > 1:
                raise SweepSpecError(f"sweep spec {spec.source!r}: key {key!r} mixes values of types {sorted(kinds)}")
            first: BipedSlideError | None = None
            for value in values:
                try:
                    load_scenario(scenario, overrides={**fixed, key: value})
                except BipedSlideError as exc:
                    first = first or exc
                else:
                    first = None
                    break
            if first is not None:
                raise SweepSpecError(f"sweep spec {spec.source!r}: key {key!r} on scenario {scenario!r}: {first}")
        for c in spec.constraints:
            for key in [c.left] + ([c.right] if c.right_is_key else []):
                if key not in keys and key not in base.values and key not in fixed:
                    raise SweepSpecError(f"sweep spec {spec.source!r}: constraint {c.text!r}: unknown key {key!r}")


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int | float):
        return "number"
    return type(value).__name__
