"""1. The tick stage by stage, compiled and general path (us: median, p99, max)."""

from __future__ import annotations

from _common import row, setup

from biped_slide.bench.tick import STAGES, bench_tick

args, model, equations, provider, recordings = setup(__doc__)
result = bench_tick(model, recordings, provider, repeats=1 if args.quick else 3)
for path, r in result.items():
    print(f"-- {path} path (hot start {100 * r['hot_start_fraction']:.1f}% of ticks)")
    for stage in STAGES:
        print(row(stage, r["stages"][stage]))
    print(row("whole step", r["step"]))
