"""The ``biped-slide`` command line.

Subcommands
-----------
codegen
    Generate, compile and describe (manifest.json) the controller's C terms;
    with --controller, the whole controller tick as a self-contained C library.
verify
    Check the identity dE/dt = U P (Eq. 1) of the configured convergence
    equations (the paper's, or a researcher's by --set) at random states
    against the model's dynamics.
simulate
    Run one scenario (Sections 4.1-4.3) and write its log, metrics, figures
    and, with --video, an animated GIF; with --html, a replay page.
reproduce
    Run the three scenarios in every engine, and the other robots', and write report.md.
compare
    Two run folders side by side: metrics and overlaid figures.
bench
    Time the 1 kHz loop stage by stage, its code paths and QP solvers.
sweep
    Run a grid and/or seeded Monte-Carlo samples of any scenario or
    controller key in both engines, locally or on Ray; write the runs table,
    the summary (success rate, causes, worst cases) and success maps.

Bad input gives one line on standard error and exit status 2.
"""

from __future__ import annotations

import argparse
import hashlib
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from biped_slide.errors import BipedSlideError
from biped_slide.version import __version__

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message (no usage dump)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _build_parser() -> _Parser:
    from biped_slide.scenario import ENGINES

    parser = _Parser(
        prog="biped-slide",
        description="Sliding and standing balance control of a point-foot biped (Lu et al. 2021).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    model_opts = _Parser(add_help=False)
    model_opts.add_argument(
        "--robot",
        default=None,
        metavar="NAME|PATH",
        help="robot description: a shipped one (point_foot_biped, biped_with_arm, child_biped) or a description "
        ".toml (default: point_foot_biped, the Table 1 biped)",
    )
    model_opts.add_argument(
        "--urdf",
        type=Path,
        default=None,
        metavar="PATH",
        help="a bare URDF instead of a description (its joints' roles inferred: see biped_slide.model.BipedModel)",
    )
    model_opts.add_argument(
        "--foot-frame", default=None, metavar="NAME", help="frame at the centre of the foot sphere (default: foot)"
    )
    model_opts.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="override a controller key, e.g. standing.equation=mymodule:factory; repeatable",
    )

    cg = sub.add_parser(
        "codegen",
        parents=[model_opts],
        help="generate and compile the controller's C terms",
        description=(
            "Write CasADi-generated C sources and a header for the model terms (D, C qd, G, J, Jdot qd, "
            "relative CoM, its Jacobian and drift, L_c) and for each convergence equation (E, U, J_E, J_U, "
            "drift terms, affine P), compile them into one shared library, and write DIR/manifest.json with "
            "function names, input/output shapes, source and library hashes and compiler flags. The output "
            "is reproducible: the same model and equations give the same files."
        ),
    )
    cg.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (created if needed)")
    cg.add_argument("--cc", default=None, metavar="CC", help="C compiler (default: $CC, else cc)")
    cg.add_argument(
        "--cflags",
        default=" ".join(("-O2", "-fPIC", "-shared")),
        metavar="FLAGS",
        help="compiler flags as one quoted string (default: '-O2 -fPIC -shared')",
    )
    cg.add_argument("--no-compile", action="store_true", help="write sources, header and manifest only")
    cg.add_argument(
        "--check",
        action="store_true",
        help="do not write: check that DIR holds what this command would write (exit 1 if not)",
    )
    cg.add_argument(
        "--controller",
        action="store_true",
        help=(
            "write the whole controller tick as a self-contained C library instead (bs_tick.h API, the binding, its "
            "QP solver, the control law traced from its Python, the configured parameters, the CasADi terms, an "
            "example main.c, a Makefile, manifest.json; docs/embedded.md)"
        ),
    )
    cg.add_argument(
        "--generated-only",
        action="store_true",
        help=(
            "with --controller: write only the generated files (not the copies of the hand-written C of "
            "biped_slide/controller; the manifest names them), as the committed codegen/controller holds"
        ),
    )

    vf = sub.add_parser(
        "verify",
        parents=[model_opts],
        help="check dE/dt = U P (Eq. 1) of the configured equations",
        description=(
            "Check the dual-objective identity dE/dt = U P (Eq. 1) of the equations the controller parameters "
            "name (sliding.equation, standing.equation: the paper's sliding, Eqs. 10-12, and standing, Eqs. "
            "18-20, unless --set names others) at seeded random states against the model's own dynamics; exit 1 "
            "if a residual exceeds the tolerance."
        ),
    )
    sim_opts = _Parser(add_help=False)
    sim_opts.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="overrides",
        help="override a scenario key (release.speed=4.0) or a controller one (sliding.epsilon=0.03); repeatable",
    )
    sim_opts.add_argument(
        "--duration", type=_positive_float, default=None, metavar="S", help="simulated time in s (default: scenario's)"
    )

    sm = sub.add_parser(
        "simulate",
        parents=[sim_opts],
        help="run one scenario and write its results",
        description=(
            "Run a scenario (trapezoid, sine-friction, stand-recovery, or a scenario .toml file) in closed loop and "
            "write into DIR: log.npz and log.csv (one row per tick, units in the column names), metrics.json, "
            "scenario.json, the PNG figures of the paper's Figs. 6-18, with --video video.gif and with --html "
            "replay.html (a self-contained page: the run animated, with a time slider)."
        ),
    )
    sm.add_argument("scenario", metavar="SCENARIO", help="a shipped scenario name or a scenario .toml file")
    sm.add_argument("--config", type=Path, default=None, metavar="FILE", help="TOML file of overrides (same tables)")
    sm.add_argument("--engine", choices=list(ENGINES), default="pybullet", help="simulator (default: pybullet)")
    sm.add_argument("--out", type=Path, default=None, metavar="DIR", help="output directory (default: runs/SCENARIO)")
    sm.add_argument(
        "--video", action="store_true", help="also write video.gif (640x360: links in colour, ground, time, mode, mu)"
    )
    sm.add_argument(
        "--html", action="store_true", help="also write replay.html (the run in the browser, with a time slider)"
    )
    sm.add_argument("--gui", action="store_true", help="show PyBullet's GUI while running (needs a display)")

    rp = sub.add_parser(
        "reproduce",
        parents=[sim_opts],
        help="run the paper's three experiments and write report.md",
        description=(
            "Run trapezoid, sine-friction and stand-recovery in each engine into DIR/<scenario>/<engine>/ and "
            "write DIR/report.md: every number the paper reports, ours beside it, the figures, and the engines' "
            "agreement per scenario; then the other shipped robots' experiments into DIR/robots/."
        ),
    )
    rp.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    rp.add_argument(
        "--robot",
        action="append",
        default=None,
        dest="robots",
        metavar="NAME",
        help="another robot to run (repeatable; default: every shipped one; 'none' for the paper's alone)",
    )
    rp.add_argument(
        "--engine",
        action="append",
        choices=list(ENGINES),
        default=None,
        dest="engines",
        help="engine to run (repeatable; default: every installed one, mujoco with the mujoco extra)",
    )

    cp = sub.add_parser(
        "compare",
        help="two runs side by side: metrics and overlaid figures",
        description="Read two folders written by 'biped-slide simulate' and write DIR/compare.md (what each run "
        "was, every metric of both and their difference) and DIR/compare_*.png (U and U_ref, E, the torso "
        "angle and F_y of both runs).",
    )
    cp.add_argument("a", type=Path, metavar="A", help="the first run folder")
    cp.add_argument("b", type=Path, metavar="B", help="the second run folder")
    cp.add_argument("--out", type=Path, default=Path("compare"), metavar="DIR", help="output folder (default: compare)")
    cp.add_argument(
        "--label", action="append", default=None, dest="labels", metavar="NAME", help="names of A and B (twice)"
    )

    bn = sub.add_parser(
        "bench",
        help="benchmark the 1 kHz loop",
        description="Time a tick stage by stage, the term code paths, QP solvers, scaling and whole runs; "
        "write DIR/bench.json and DIR/bench.md.",
    )
    bn.add_argument("--out", type=Path, default=Path("bench"), metavar="DIR", help="output directory (default: bench)")
    bn.add_argument("--quick", action="store_true", help="few samples (seconds, for CI); numbers are rough")

    sp = sub.add_parser(
        "stop-plan",
        help="can the robot still stop and stand from a run's state? an offline plan of the stop",
        description="From the state a 'biped-slide simulate' folder logged at --time, search torques and contact "
        "forces (the robot's own dynamics, IPOPT) for a slide that ends and a stance that comes to rest with the "
        "torso near upright, on the ground and friction the log records under the foot; write DIR/plan.json and "
        "DIR/plan.npz. A plan found shows a stop exists; none found is evidence, not proof, that none does.",
    )
    sp.add_argument("run", type=Path, metavar="RUN", help="a folder written by 'biped-slide simulate'")
    sp.add_argument("--time", type=float, required=True, metavar="S", help="the state's time in the run [s]")
    sp.add_argument("--torso-max", type=_positive_float, default=80.0, metavar="DEG",
                    help="|torso angle| bound along the way (default: 80)")  # fmt: skip
    sp.add_argument("--end-torso", type=_positive_float, default=5.0, metavar="DEG",
                    help="|torso angle| bound at rest (default: 5)")  # fmt: skip
    sp.add_argument("--slide-knots", type=int, default=40, metavar="N", help="knots of the slide (default: 40)")
    sp.add_argument("--stick-knots", type=int, default=50, metavar="N", help="knots of the stance (default: 50)")
    sp.add_argument("--out", type=Path, default=Path("stop-plan"), metavar="DIR",
                    help="output folder (default: stop-plan)")  # fmt: skip

    sw = sub.add_parser(
        "sweep",
        help="the operating envelope: a grid and seeded samples of any key, in both engines",
        description=(
            "Expand SPEC (a shipped sweep, envelope or quick, or a sweep .toml: docs/sweeps.md) into runs, run them "
            "on a local process pool or on Ray and write into DIR: runs.parquet and runs.csv (one row per run: "
            "every parameter, every metric, the log digest, the command that repeats it), timings.csv, "
            "summary.md and summary.json (the success rate with its 95 %% interval, the causes of failure, the "
            "worst cases), and heat maps of the success rate. Each finished run goes to DIR/journal.jsonl at "
            "once: the same command on the same DIR resumes an interrupted sweep."
        ),
    )
    sw.add_argument("spec", metavar="SPEC", help="a shipped sweep name (envelope, quick) or a sweep .toml file")
    sw.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory (an existing one resumes)")
    sw.add_argument("--backend", choices=["local", "ray"], default="local", help="local process pool (default) or Ray")
    sw.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="processes, or a local Ray's CPUs (default: the machine's cores)",
    )
    sw.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="a Ray cluster to join (default: RAY_ADDRESS, else a Ray started here)",
    )
    sw.add_argument(
        "--samples",
        type=_positive_int,
        default=None,
        metavar="N",
        help="Monte-Carlo samples per grid point instead "
        "of the spec's (a smaller sweep: its runs are among the full one's)",
    )
    sw.add_argument("--quiet", action="store_true", help="no progress bar")

    vf.add_argument("--states", type=_positive_int, default=200, metavar="N", help="random states (default: 200)")
    vf.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    vf.add_argument(
        "--tolerance", type=_positive_float, default=1e-9, metavar="TOL", help="relative residual bound (default: 1e-9)"
    )
    return parser


def _load_model(args: argparse.Namespace):
    from biped_slide.model import BipedModel

    if args.urdf is not None and args.robot is not None:
        raise BipedSlideError("give --robot or --urdf, not both")
    if args.urdf is not None:
        return BipedModel(args.urdf, foot_frame=args.foot_frame)
    model = BipedModel.from_description(args.robot or "point_foot_biped")
    return model if args.foot_frame is None else BipedModel(model.urdf_path, args.foot_frame, roles=model.roles)


def _controller_config(args: argparse.Namespace, model):
    """The controller parameters with the robot's own values and the command line's --set (controller keys)."""
    from biped_slide.config import load_config
    from biped_slide.scenario import parse_assignment

    overrides = dict(parse_assignment(text) for text in args.overrides)
    description = model.description
    if description is None:
        return load_config(overrides=overrides)
    return load_config(
        overrides=overrides, robot_values=description.controller, robot_departures=description.departures
    )


def _cmd_codegen(args: argparse.Namespace) -> int:
    from biped_slide import codegen
    from biped_slide.controller.compiled_qp import controller_functions

    model = _load_model(args)
    if args.controller:
        return _codegen_tick(args, model)
    functions = controller_functions(model, _controller_config(args, model))
    urdf_hash = hashlib.sha256(model.urdf_path.read_bytes()).hexdigest()
    try:
        cflags = shlex.split(args.cflags)
    except ValueError as exc:
        raise BipedSlideError(f"cannot parse --cflags {args.cflags!r}: {exc}") from None
    if args.check:
        problems = codegen.check_library(args.out, functions, require_library=False)  # the .so is a build output
        if problems:
            print(f"{args.out}: " + "; ".join(problems), file=sys.stderr)
            return 1
        print(f"{args.out}: up to date")
        return 0
    manifest = codegen.generate(
        args.out, functions, urdf_sha256=urdf_hash, compile=not args.no_compile, cc=args.cc, cflags=cflags
    )
    names = ", ".join(f["name"] for f in manifest["functions"])
    built = f"library {manifest['library']['file']}" if manifest["library"] else "no library (--no-compile)"
    print(f"wrote {args.out}: {names}; {built}")
    return 0


def _codegen_tick(args: argparse.Namespace, model) -> int:
    from biped_slide.controller.ctick import check_tick, generate_tick, tick_sources

    config = _controller_config(args, model)
    try:
        cflags = tuple(shlex.split(args.cflags))
    except ValueError as exc:
        raise BipedSlideError(f"cannot parse --cflags {args.cflags!r}: {exc}") from None
    sources = tick_sources(model, config)
    if args.check:
        problems = check_tick(args.out, sources, require_library=False)
        if problems:
            print(f"{args.out}: " + "; ".join(problems), file=sys.stderr)
            return 1
        print(f"{args.out}: up to date")
        return 0
    if args.generated_only and not args.no_compile:
        raise BipedSlideError("--generated-only writes no hand-written source: it needs --no-compile")
    manifest = generate_tick(args.out, model, config, compile=not args.no_compile, cc=args.cc, cflags=cflags,
                             sources=sources, hand_written=not args.generated_only)  # fmt: skip
    built = f"library {manifest['library']['file']}" if manifest["library"] else "no library (--no-compile)"
    print(f"wrote {args.out}: the controller tick of {model.urdf_path.name} ({len(manifest['sources'])} files; "
          f"{built}; make builds the example)")  # fmt: skip
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from biped_slide.convergence import PostureSymbols
    from biped_slide.equations import equation_from_reference, verification_ranges
    from biped_slide.symbolic import SymbolicModel

    model = _load_model(args)
    config = _controller_config(args, model)
    symbols = PostureSymbols(SymbolicModel(model))
    ok = True
    seen: set[str] = set()
    for role in ("sliding", "standing"):
        reference = getattr(config, role).equation
        if reference in seen:
            continue
        seen.add(reference)
        eq = equation_from_reference(reference, symbols, f"{role}.equation")
        ranges = verification_ranges(eq, getattr(config, role).parameters)
        report = eq.verify(model, n_states=args.states, seed=args.seed, tolerance=args.tolerance, params=ranges)
        print(f"{role}.equation = {reference}: {report}")
        ok = ok and report.passed
    return 0 if ok else 1


def _overrides(args: argparse.Namespace) -> dict:
    from biped_slide.scenario import parse_assignment

    return dict(parse_assignment(text) for text in args.overrides)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from biped_slide.analysis.report import ProgressBar, simulate
    from biped_slide.scenario import load_scenario

    scenario = load_scenario(args.scenario, config=args.config, overrides=_overrides(args))
    out = args.out or Path("runs") / scenario.name
    bar = ProgressBar(f"{scenario.name} ({args.engine})")
    try:
        if args.gui and args.engine != "pybullet":
            raise BipedSlideError("--gui needs --engine pybullet")
        metrics = simulate(
            scenario,
            args.engine,
            out,
            video=args.video,
            duration=args.duration,
            progress=bar,
            gui=args.gui,
            html=args.html,
        )
    finally:
        bar.close()
    status = f"FELL: {metrics['fall_reason']}" if metrics["fell"] else "no fall"
    print(
        f"wrote {out}: {status}; torso max {metrics['max_abs_torso_deg']:.1f} deg; "
        f"QP failures {metrics['qp_failures']}; {metrics['realtime_factor']:.1f}x real time"
    )
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from biped_slide.analysis.report import reproduce

    robots = None if args.robots is None else [r for r in args.robots if r != "none"]
    path = reproduce(
        args.out,
        engines=args.engines,
        duration=args.duration,
        overrides=_overrides(args),
        robots=robots,
    )
    print(f"wrote {path}")
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    from biped_slide.analysis.compare import compare

    labels = args.labels or [args.a.name, args.b.name]
    if len(labels) != 2:
        raise BipedSlideError(f"--label must be given twice (for A and B), got {labels}")
    path = compare(args.a, args.b, args.out, (labels[0], labels[1]))
    print(f"wrote {path}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from biped_slide.analysis.throughput import realtime_factors
    from biped_slide.bench import run_bench

    result = run_bench(
        args.out, quick=args.quick, progress=lambda msg: print(msg, file=sys.stderr), realtime=realtime_factors
    )
    print(
        f"wrote {args.out / 'bench.json'} and {args.out / 'bench.md'}: "
        f"tick median {result['tick_median_us']:.1f} us, p99 {result['tick_p99_us']:.1f} us"
    )
    return 0


def _cmd_stop_plan(args: argparse.Namespace) -> int:
    import math

    from biped_slide.analysis.stop_plan import plan_stop, problem_from_log, write_plan
    from biped_slide.files import prepare_output_dir

    model, problem = problem_from_log(
        args.run, args.time, slide_knots=args.slide_knots, stick_knots=args.stick_knots,
        torso_max=math.radians(args.torso_max), end_torso=math.radians(args.end_torso),
    )  # fmt: skip
    prepare_output_dir(args.out)
    plan = plan_stop(model, problem)
    path = write_plan(plan, problem, args.out)
    outcome = "a stop found" if plan.found else "no stop found"
    print(
        f"wrote {path}: {outcome}; slide {plan.slide_time_s:.3f} s, stance {plan.stance_time_s:.3f} s, "
        f"torso peak {plan.torso_peak_deg:.1f} deg, constraint violation {plan.max_violation:.1e} "
        f"(IPOPT: {plan.status})"
    )
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from biped_slide.files import prepare_output_dir
    from biped_slide.sweep.backends import check_backend
    from biped_slide.sweep.driver import run_sweep
    from biped_slide.sweep.spec import load_spec

    check_backend(args.backend, args.ray_address)  # Ray missing: the one-line message before anything runs
    spec = load_spec(args.spec)
    prepare_output_dir(args.out)
    try:
        result = run_sweep(
            spec, args.out, backend=args.backend, workers=args.workers, samples=args.samples,
            address=args.ray_address, progress=not args.quiet,
        )  # fmt: skip
    except KeyboardInterrupt:
        print(f"biped-slide: interrupted; the finished runs are in {args.out / 'journal.jsonl'}: the same command "
              f"resumes", file=sys.stderr)  # fmt: skip
        return 130
    rate = result.summary["success"]["all"]
    ci = rate["ci95"]
    print(
        f"wrote {result.out}: {result.total} runs ({result.resumed} resumed, {result.ran} run now), "
        f"{rate['succeeded']} succeeded ({100 * rate['rate']:.1f} %, "
        f"95 % interval {100 * ci[0]:.1f}-{100 * ci[1]:.1f} %); "
        f"{result.out / 'summary.md'}"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``biped-slide``; returns the exit status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    commands = {
        "codegen": _cmd_codegen,
        "verify": _cmd_verify,
        "simulate": _cmd_simulate,
        "reproduce": _cmd_reproduce,
        "compare": _cmd_compare,
        "bench": _cmd_bench,
        "sweep": _cmd_sweep,
        "stop-plan": _cmd_stop_plan,
    }
    try:
        return commands[args.command](args)
    except BipedSlideError as exc:
        print(f"biped-slide: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
