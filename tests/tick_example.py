"""Build the C tick's example (codegen/controller, ``make``) and compare its torques with a recorded log.

Used by tests/test_ctick.py and by .ci/run (``python -m tests.tick_example``): the example replays
tests/data/tick_log_input.csv from the start in tests/data/tick_log_start.txt, and every torque and mode must
equal the Python controller's (tests/data/tick_log_torques.csv, written by tests/data/record_tick_log.py).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
FOLDER = REPO / "codegen" / "controller"
DATA = REPO / "tests" / "data"
#: |tau_C - tau_Python| allowed at every tick, N m.
TOLERANCE = 1e-9


def complete_folder(work: Path, folder: Path = FOLDER) -> None:
    """Copy ``folder`` into ``work`` with the hand-written files its manifest omits (``--generated-only``: the
    committed folder holds each generated file once, the hand-written C stays in biped_slide/controller)."""
    import json

    for p in folder.iterdir():
        shutil.copy(p, work / p.name)
    omitted = json.loads((folder / "manifest.json").read_text()).get("omitted") or {}
    for name, source in omitted.items():
        shutil.copy(REPO / source, work / name)


def build_example(work: Path, folder: Path = FOLDER, make_args: tuple[str, ...] = ()) -> Path:
    """Copy ``folder`` into ``work`` (:func:`complete_folder`), run ``make`` there; the example's path."""
    complete_folder(work, folder)
    proc = subprocess.run(["make", *make_args], cwd=work, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"make failed in {work}: {proc.stderr.strip()}")
    return work / "bs_tick_example"


def replay(example: Path, work: Path, repeats: int = 1) -> tuple[np.ndarray, dict]:
    """Run the example on the recorded input; (its output rows, its timing line)."""
    mode, mu = (DATA / "tick_log_start.txt").read_text().split()
    out = work / "torques.csv"
    proc = subprocess.run(
        [str(example), str(DATA / "tick_log_input.csv"), str(out), mode, mu, str(repeats)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    import json

    return np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2), json.loads(proc.stdout)


def compare(rows: np.ndarray) -> tuple[float, int]:
    """(largest torque difference from the recorded log, number of ticks whose mode differs)."""
    want = np.loadtxt(DATA / "tick_log_torques.csv", delimiter=",", skiprows=1, ndmin=2)
    n_act = want.shape[1] - 2
    if rows.shape[0] != want.shape[0]:
        raise AssertionError(f"{rows.shape[0]} output rows for {want.shape[0]} recorded ticks")
    diff = float(np.max(np.abs(rows[:, 1 : 1 + n_act] - want[:, 1 : 1 + n_act])))
    modes = int(np.sum(rows[:, 1 + n_act] != want[:, 1 + n_act]))
    return diff, modes


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        rows, _ = replay(build_example(work), work)
        diff, modes = compare(rows)
    ok = diff <= TOLERANCE and modes == 0
    print(f"C tick example on the recorded log: {rows.shape[0]} ticks, largest torque difference {diff:.3g} N m, "
          f"{modes} mode differences: {'ok' if ok else 'FAILED'}")  # fmt: skip
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
