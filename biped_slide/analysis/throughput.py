"""Whole-simulation throughput: simulated seconds per wall-clock second and peak memory, per scenario and engine.

Each run is a fresh Python process, so its peak resident memory (the
process image's ``VmHWM``; ``ru_maxrss`` would include the parent's, which
Linux carries over fork and exec) is that run's alone and no state is
shared between runs.
The simulation loop alone is timed (model loading and term compilation are
not), the same clock as ``realtime_factor`` in ``metrics.json``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence

from biped_slide.scenario import available_engines, scenario_names

_CHILD = """
import json, resource, sys
from biped_slide.scenario import load_scenario, run_scenario
name, engine, duration = sys.argv[1], sys.argv[2], float(sys.argv[3])
run = run_scenario(load_scenario(name), engine, duration=duration)
sim = len(run.log.records) * run.scenario["scenario.dt"]
try:  # this process image's own high-water mark (ru_maxrss would carry the parent's over fork + exec)
    with open("/proc/self/status") as fh:
        rss_kib = next(int(line.split()[1]) for line in fh if line.startswith("VmHWM:"))
except (OSError, StopIteration):
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"simulated_s": sim, "wall_s": run.wall_time_s, "realtime_factor": sim / run.wall_time_s,
                  "peak_memory_MiB": rss_kib / 1024.0, "fell": run.log.fall_reason is not None}))
"""


def realtime_factors(
    quick: bool = False,
    scenarios: Sequence[str] | None = None,
    engines: Sequence[str] | None = None,
    duration: float | None = None,
) -> dict[str, dict[str, dict[str, float]]]:
    """``{scenario: {engine: {realtime_factor, simulated_s, wall_s, peak_memory_MiB, fell}}}``.

    ``quick`` runs 1 s of each scenario instead of its full duration (10 s);
    ``duration`` (s) sets another length; ``engines`` defaults to every installed one.
    """
    engines = available_engines() if engines is None else engines
    out: dict[str, dict[str, dict[str, float]]] = {}
    for name in scenarios or scenario_names():
        for engine in engines:
            length = duration if duration is not None else (1.0 if quick else 10.0)
            proc = subprocess.run(
                [sys.executable, "-c", _CHILD, name, engine, str(length)],
                capture_output=True,
                text=True,
                check=False,
            )
            if proc.returncode != 0:
                tail = proc.stderr.strip().splitlines()[-1:] or ["no output"]
                raise RuntimeError(f"throughput run {name}/{engine} failed: {tail[0]}")
            out.setdefault(name, {})[engine] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out
