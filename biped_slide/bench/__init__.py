"""Benchmarks of the 1 kHz loop: where each microsecond of a tick goes, against the alternatives.

:func:`run_bench` measures, on recorded closed-loop states (:mod:`biped_slide.bench.inputs`):

1. a tick stage by stage and the whole :meth:`BalanceController.step`, for
   the compiled path and the general path (:mod:`~biped_slide.bench.tick`);
2. the code paths of the generated functions: compiled direct call,
   ``casadi.Function``, and the NumPy path (Pinocchio, the equations' NumPy
   twins, the constraint objects), with an agreement check
   (:mod:`~biped_slide.bench.code_paths`);
3. the QP solvers of :mod:`biped_slide.controller.solvers` on the same
   recorded QPs, through the controller's own solver call
   (:mod:`~biped_slide.bench.solvers`);
4. the simulation's realtime factor, through the optional ``realtime``
   callable (:func:`biped_slide.analysis.throughput.realtime_factors`);
5. how the tick grows with extra inequality rows (:mod:`~biped_slide.bench.scaling`).

Times are ``time.perf_counter_ns`` around each call, after a warm-up pass,
in microseconds: median, 99th percentile and maximum.  The machine is shared
and has two cores, so p99 and max carry the neighbours' noise (the load
average is recorded).  It writes ``bench.json`` (every number) and
``bench.md`` (:mod:`~biped_slide.bench.report`).  This subpackage imports
what it measures and keeps no copy of it.
"""

from biped_slide.bench.run import run_bench

__all__ = ["run_bench"]
