"""5. Whole-step time against the number of extra inequality rows (JointAccelerationBounds)."""

from __future__ import annotations

from _common import row, setup

from biped_slide.bench.scaling import bench_scaling

args, model, equations, provider, recordings = setup(__doc__)
result = bench_scaling(
    model, recordings[0], provider, n_ticks=500 if args.quick else 2000, rounds=1 if args.quick else 3
)
for e in result["rows"]:
    for variant in ("compiled", "compiled_proxsuite_every_tick", "general"):
        print(row(f"{e['extra_rows']} rows, {variant}", e[variant]))
