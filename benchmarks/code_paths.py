"""2. Code paths of the generated functions: compiled direct call, casadi.Function, the NumPy path."""

from __future__ import annotations

from _common import row, setup

from biped_slide.bench.code_paths import bench_code_paths

args, model, equations, provider, recordings = setup(__doc__)
for name, e in bench_code_paths(model, recordings, equations, n_states=100 if args.quick else 1000).items():
    print(f"-- {name}: casadi / compiled {e['ratio_casadi']:.1f}x, agrees {e['agrees']}")
    print(row("compiled, direct", e["compiled_direct"]))
    print(row("casadi.Function", e["casadi"]))
    print(row(e["numpy_label"] or "no NumPy path", e["numpy"]))
