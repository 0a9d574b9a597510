"""Shared bits of the benchmark programs: arguments, inputs, a table printer."""

from __future__ import annotations

import argparse

from biped_slide.bench import Recording, recorded_inputs
from biped_slide.codegen import TermLibrary, load_terms
from biped_slide.model import BipedModel


def setup(description: str) -> tuple[argparse.Namespace, BipedModel, TermLibrary, list[Recording]]:
    """Parse ``--quick``, build the model and terms, record the inputs."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--quick", action="store_true", help="short inputs, few repeats")
    args = parser.parse_args()
    model = BipedModel()
    return args, model, load_terms(model), recorded_inputs(args.quick)


def row(label: str, stats: dict | None) -> str:
    """One line: label, median / p99 / max (us)."""
    if not stats:
        return f"{label:60s} -"
    return f"{label:60s} {stats['median_us']:9.2f} {stats['p99_us']:9.2f} {stats['max_us']:9.1f}"
