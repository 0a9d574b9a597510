"""``biped-slide sweep``: expand a spec, skip the runs the folder's journal holds, run the rest, write the results.

:func:`run_sweep` is the whole command: the runs of :func:`~biped_slide.sweep.expand.expand`,
the journal of :mod:`biped_slide.sweep.journal` (resume), a backend of
:mod:`biped_slide.sweep.backends`, a progress bar with an estimate of the
time left, and the outputs of :mod:`biped_slide.sweep.outputs`.  An
interrupted sweep (Ctrl-C, a killed process) keeps every finished run in
the journal; the same command on the same folder goes on where it stopped.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from biped_slide.files import prepare_output_dir
from biped_slide.sweep.backends import Runner, check_backend, execute
from biped_slide.sweep.expand import expand
from biped_slide.sweep.journal import Journal
from biped_slide.sweep.outputs import write_outputs
from biped_slide.sweep.run import outcome, run_task
from biped_slide.sweep.spec import SweepSpec


def _clock(seconds: float) -> str:
    seconds = max(round(seconds), 0)
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class SweepProgress:
    """A progress bar of runs with the elapsed time and an estimate of the time left.

    The estimate is the mean time per run finished in this session (runs
    resumed from the journal do not count) times the runs left.  On a
    terminal the bar redraws in place; elsewhere (a log file) it writes a
    line at every 5 % and at the end.
    """

    def __init__(
        self, total: int, done: int = 0, label: str = "sweep", stream: TextIO | None = None, width: int = 30
    ) -> None:
        self.total, self.done, self.label, self.width = total, done, label, width
        self.stream = stream or sys.stderr
        self.failed = 0
        self._resumed = done
        self._start = time.perf_counter()
        self._last_pct = -1

    def eta_s(self) -> float | None:
        """Seconds left, estimated; None before the first run of this session has finished."""
        ran = self.done - self._resumed
        if ran <= 0:
            return None
        return (time.perf_counter() - self._start) / ran * (self.total - self.done)

    def line(self) -> str:
        """The bar as text."""
        pct = 100 * self.done // max(self.total, 1)
        filled = self.width * self.done // max(self.total, 1)
        eta = self.eta_s()
        return (
            f"{self.label} [{'#' * filled}{'.' * (self.width - filled)}] {self.done}/{self.total} runs {pct:3d}% "
            f"{self.failed} failed, elapsed {_clock(time.perf_counter() - self._start)}, "
            f"ETA {'?' if eta is None else _clock(eta)}"
        )

    def update(self, succeeded: bool | None = None) -> None:
        """One more run finished (``succeeded`` False counts it as failed)."""
        self.done += 1
        self.failed += succeeded is False
        self.draw()

    def draw(self) -> None:
        pct = 100 * self.done // max(self.total, 1)
        tty = self.stream.isatty()
        if not tty and pct // 5 == self._last_pct // 5 and self.done < self.total:
            return
        self._last_pct = pct
        self.stream.write(("\r" if tty else "") + self.line() + ("" if tty and self.done < self.total else "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.stream.isatty() and self.done < self.total:
            self.stream.write("\n")
            self.stream.flush()


@dataclass
class SweepResult:
    """What a sweep did.

    Attributes
    ----------
    out : Path
    total : int
        Runs in the sweep.
    resumed : int
        Runs found finished in the journal.
    ran : int
        Runs executed now.
    summary : dict
        ``summary.json``.
    """

    out: Path
    total: int
    resumed: int
    ran: int
    summary: dict[str, Any]


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    backend: str = "local",
    workers: int | None = None,
    samples: int | None = None,
    address: str | None = None,
    runner: Runner = run_task,
    progress: bool = True,
    stream: TextIO | None = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
) -> SweepResult:
    """Run every run of ``spec`` not yet in ``out``'s journal, then write the outputs into ``out``.

    Parameters
    ----------
    spec : SweepSpec
    out : path
        The output folder (created if needed; an existing one resumes).
    backend : str
        ``local`` (a process pool) or ``ray``.
    workers : int, optional
        Processes (local) or CPUs of a Ray started here (default: the machine's cores).
    samples : int, optional
        Monte-Carlo samples per grid point instead of the spec's.
    address : str, optional
        A Ray cluster to join.
    runner : callable
        The function of one run (a module-level function, for pickling).
    progress : bool
        Draw the progress bar on ``stream`` (standard error by default).
    on_result : callable, optional
        Called with each result after it is in the journal.
    """
    check_backend(backend, address)
    folder = prepare_output_dir(out)
    tasks = expand(spec, samples)
    journal = Journal(folder)
    finished = journal.read()
    ids = {t.run_id for t in tasks}
    done = ids & set(finished)
    todo = [t for t in tasks if t.run_id not in done]
    spec_json = {**spec.as_dict(), "runs": len(tasks), "samples_used": samples if samples is not None else spec.samples}
    (folder / "spec.json").write_text(json.dumps(spec_json, indent=2, sort_keys=True) + "\n")
    bar = SweepProgress(len(tasks), len(done), f"sweep {spec.name}", stream) if progress else None
    if bar is not None:
        bar.failed = sum(not outcome(finished[i]["row"], spec.success)[0] for i in done)
        if done:
            bar.stream.write(f"resuming: {len(done)} of {len(tasks)} runs already in {journal.path}\n")
        bar.draw()
    ran = 0
    journal.open()
    try:
        results = execute(backend, todo, workers, runner, address) if todo else iter(())
        try:
            for result in results:
                journal.append(result)
                finished[result["run_id"]] = result
                ran += 1
                if bar is not None:
                    bar.update(outcome(result["row"], spec.success)[0])
                if on_result is not None:
                    on_result(result)
        finally:
            close = getattr(results, "close", None)
            if close is not None:
                close()  # stops the backend's workers at once on an interruption
    finally:
        journal.close()
        if bar is not None:
            bar.close()
    summary = write_outputs(folder, spec, [finished[t.run_id] for t in tasks])
    return SweepResult(folder, len(tasks), len(done), ran, summary)
