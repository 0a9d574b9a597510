"""Write the recorded log the C tick's example is checked against (tests/data/tick_log_*.csv).

300 ticks of the trapezoid scenario in the reference engine around the end of the slide (sliding, stopping,
standing), replayed through the Python controller from a reset with the logged friction estimate; one force
sample is made a lost sample (NaN) and one state non-finite, so the held force and the fallback are in it.
Run from the repository root: ``python tests/data/record_tick_log.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.ctick import input_columns, output_columns
from biped_slide.scenario import load_scenario, run_scenario

HERE = Path(__file__).parent
INPUT = HERE / "tick_log_input.csv"
EXPECTED = HERE / "tick_log_torques.csv"
#: The example's initial mode and friction estimate (its MODE and MU arguments) are in this file.
START = HERE / "tick_log_start.txt"


def main() -> None:
    scenario = load_scenario("trapezoid", overrides={"controller.backend": "python"})
    run = run_scenario(scenario, "reference", duration=4.5)
    modes = [r.mode for r in run.log.records]
    k = modes.index("stopping")
    a, b = k - 150, k + 150
    q = [x.copy() for x in run.log.q[a:b]]
    v = [x.copy() for x in run.log.v[a:b]]
    f = [x.copy() for x in run.log.force[a:b]]
    t = [float(r.t) for r in run.log.records[a:b]]
    f[40] = np.array([np.nan, np.nan])  # a lost force sample
    q[41] = np.full_like(q[41], np.nan)  # a non-finite state: the fallback
    mu = float(run.log.records[a].mu_est)
    ctrl = BalanceController(run.controller.model, run.controller.config, backend="python")
    ctrl.reset(Mode.SLIDING, mu=mu)
    rows_in, rows_out = [], []
    for i in range(len(t)):
        tau, rec = ctrl.step(q[i], v[i], f[i], t[i])
        rows_in.append([t[i], *q[i], *v[i], *f[i]])
        rows_out.append([t[i], *tau, list(Mode).index(Mode(rec.mode))])
    nq, n_act = run.controller.model.nq, len(ctrl.tau_max)
    fmt = lambda row: ",".join(repr(float(x)) for x in row)  # noqa: E731
    INPUT.write_text(",".join(input_columns(nq)) + "\n" + "".join(fmt(r) + "\n" for r in rows_in))
    head = ",".join([*output_columns(n_act)[: 1 + n_act], "mode"])
    EXPECTED.write_text(head + "\n" + "".join(fmt(r[:-1]) + f",{r[-1]}\n" for r in rows_out))
    START.write_text(f"sliding {mu!r}\n")
    print(f"wrote {INPUT.name}, {EXPECTED.name}, {START.name}: ticks {a}..{b} (modes {sorted(set(modes[a:b]))})")


if __name__ == "__main__":
    main()
