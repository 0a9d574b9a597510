"""Shared bits of the benchmark programs: arguments, the model, its terms, the recorded inputs, a table printer."""

from __future__ import annotations

import argparse

from biped_slide.bench.inputs import Recording, recorded_inputs
from biped_slide.config import load_config
from biped_slide.equations import ModeEquations, resolve_mode_equations
from biped_slide.model import BipedModel
from biped_slide.providers import LibraryProvider, compiled_provider


def setup(
    description: str,
) -> tuple[argparse.Namespace, BipedModel, ModeEquations, LibraryProvider, list[Recording]]:
    """Parse ``--quick``; build the model, the configured equations and their compiled terms; record the inputs."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--quick", action="store_true", help="short inputs, few repeats")
    args = parser.parse_args()
    model = BipedModel()
    equations = resolve_mode_equations(load_config(), model)
    return args, model, equations, compiled_provider(model, equations.unique()), recorded_inputs(args.quick)


def row(label: str, stats: dict | None) -> str:
    """One line: label, median / p99 / max (us)."""
    if not stats:
        return f"{label:60s} -"
    return f"{label:60s} {stats['median_us']:9.2f} {stats['p99_us']:9.2f} {stats['max_us']:9.1f}"
