"""The child-size biped's description carries every dimensional controller value at its own size (Froude
similarity, docs/robots.md): read from the units the shipped parameter files write beside each value."""

from __future__ import annotations

import math
import re

import pytest

from biped_slide.config import default_path
from biped_slide.description import load_description
from biped_slide.model import BipedModel

_UNIT = re.compile(r"\[([^\]]+)\][^\[]*$")
_BASE = {"kg": (0, 1, 0), "m": (1, 0, 0), "s": (0, 0, 1), "N": (1, 1, -2), "rad": (0, 0, 0)}


def _dimension(unit: str) -> tuple[int, int, int] | None:
    """(length, mass, time) powers of a unit such as 'm s / (kg m^2)' or '1/s^2'; None if it is not one."""
    total = [0, 0, 0]
    for sign, part in zip((1, -1), unit.split("/", 1), strict=False):
        for token in part.replace("(", " ").replace(")", " ").split():
            name, _, power = token.partition("^")
            if name == "1":
                continue
            if name not in _BASE or (power and not power.isdigit()):
                return None
            for k, d in enumerate(_BASE[name]):
                total[k] += sign * d * int(power or 1)
    return total[0], total[1], total[2]


def _dimensional_values(path, prefix: str = "") -> dict[str, tuple[float, tuple[int, int, int]]]:
    """Every number of a shipped TOML file whose line comment ends with its unit, by dotted key."""
    found, table = {}, ""
    for line in path.read_text().splitlines():
        text = line.split("#", 1)[0].strip()
        if text.startswith("["):
            table = text.strip("[]").strip()
            table = "" if table == "departures" else table
            continue
        key, eq, value = text.partition("=")
        unit = _UNIT.search(line.split("#", 1)[1]) if "#" in line and eq else None
        if unit is None:
            continue
        dimension = _dimension(unit.group(1))
        try:
            number = float(value)
        except ValueError:
            continue
        if dimension is not None:
            name = key.strip().strip('"')
            found[name if "." in name else prefix + (f"{table}." if table else "") + name] = (number, dimension)
    return found


def test_the_childs_description_scales_every_dimensional_controller_value() -> None:
    """Each value of controller.toml, sliding.toml, standing.toml and departures.toml with a unit (read from its
    comment) is the child's, in its description, times lambda^L mu^M tau^T; a value the scaling leaves as it is
    (dimensionless, an acceleration) or zero needs no entry.  lambda and mu from the two robots themselves."""
    adult, child = load_description("point_foot_biped"), load_description("child_biped")
    lam = child.roles.foot_radius / adult.roles.foot_radius
    mass = (
        BipedModel.from_description("child_biped").total_mass
        / BipedModel.from_description("point_foot_biped").total_mass
    )
    scale = (lam, mass, math.sqrt(lam))
    assert lam == pytest.approx(0.7) and mass == pytest.approx(0.5)
    own = {
        "controller": (_dimensional_values(default_path("controller"), "controller."), child.controller),
        "sliding": (_dimensional_values(default_path("sliding"), "sliding."), child.controller),
        "standing": (_dimensional_values(default_path("standing"), "standing."), child.controller),
        "departures": (_dimensional_values(default_path("departures")), child.departures or {}),
    }
    checked = 0
    for source, (values, scaled) in own.items():
        assert len(values) >= 5, source  # the comments carry the units
        for key, (value, dimension) in values.items():
            factor = math.prod(s**d for s, d in zip(scale, dimension, strict=True))
            if value == 0.0 or math.isclose(factor, 1.0):
                continue
            assert key in scaled, f"{source}: {key} = {value} [{dimension}] is not scaled for the child"
            assert scaled[key] == pytest.approx(value * factor, rel=1e-5), (source, key)
            checked += 1
    assert checked >= 50
