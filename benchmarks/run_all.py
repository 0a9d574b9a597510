"""Every benchmark of the 1 kHz loop, the realtime factors included: writes DIR/bench.json and DIR/bench.md."""

from __future__ import annotations

import argparse
from pathlib import Path

from biped_slide.analysis.throughput import realtime_factors
from biped_slide.bench import run_bench


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("bench-out"), help="output directory")
    parser.add_argument("--quick", action="store_true", help="short inputs, few repeats (CI)")
    args = parser.parse_args()
    result = run_bench(args.out, args.quick, progress=print, realtime=realtime_factors)
    print(
        f"tick median {result['tick_median_us']:.1f} us, p99 {result['tick_p99_us']:.1f} us; wrote {args.out}/bench.md"
    )


if __name__ == "__main__":
    main()
