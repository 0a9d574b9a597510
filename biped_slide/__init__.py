"""biped_slide: balance control of a point-foot biped sliding on low-friction ground.

Implements Lu, Gao, Shi, Tian and Liu, "Sliding Balance Control of a
Point-Foot Biped Robot Based on a Dual-Objective Convergent Equation" (2021).
The data flow follows the package layout, each layer importing only those
before it:

model (Pinocchio) -> symbolic (CasADi mirror) -> convergence (E, U, P) ->
codegen and providers (compiled C, named terms) -> controller (friction,
torso, PD, QP formulation and solvers) -> sim (engines, closed loop) ->
scenario -> analysis (log, metrics, figures, report) -> cli.

What a researcher uses is importable from here (``from biped_slide import
BalanceController``); the names load on first use, so ``import biped_slide``
itself stays cheap.
"""

from __future__ import annotations

from biped_slide.lazy import lazy_exports
from biped_slide.version import __version__

#: Public name -> the module that defines it.
_EXPORTS: dict[str, str] = {
    # the robot and its terms
    "BipedModel": "biped_slide.model",
    "SymbolicModel": "biped_slide.symbolic",
    "ModelTerms": "biped_slide.terms",
    "EquationTerms": "biped_slide.terms",
    "PinocchioProvider": "biped_slide.providers",
    "LibraryProvider": "biped_slide.providers",
    "compiled_provider": "biped_slide.providers",
    "casadi_provider": "biped_slide.providers",
    # convergence equations
    "ConvergenceEquation": "biped_slide.convergence",
    "Contact": "biped_slide.convergence",
    "PostureSymbols": "biped_slide.convergence",
    "VerificationReport": "biped_slide.convergence",
    "sliding_equation": "biped_slide.convergence",
    "standing_equation": "biped_slide.convergence",
    "shipped_equations": "biped_slide.convergence",
    # the controller
    "BalanceController": "biped_slide.controller",
    "TickRecord": "biped_slide.controller",
    "Mode": "biped_slide.controller",
    "Constraint": "biped_slide.controller",
    "Variable": "biped_slide.controller",
    "QPProblem": "biped_slide.controller",
    "QPSolution": "biped_slide.controller",
    "make_solver": "biped_slide.controller",
    "ControllerConfig": "biped_slide.config",
    "load_config": "biped_slide.config",
    # scenarios and engines
    "Scenario": "biped_slide.scenario",
    "ScenarioRun": "biped_slide.scenario",
    "load_scenario": "biped_slide.scenario",
    "run_scenario": "biped_slide.scenario",
    "scenario_names": "biped_slide.scenario",
    "Engine": "biped_slide.sim",
    "ReferenceSimulator": "biped_slide.sim",
    "PyBulletWorld": "biped_slide.sim.pybullet_world",
    "MuJoCoWorld": "biped_slide.sim.mujoco_world",
    "FaultConfig": "biped_slide.sim.faults",
    "RunLog": "biped_slide.sim",
    "run_closed_loop": "biped_slide.sim",
    "Terrain": "biped_slide.sim",
    "Friction": "biped_slide.sim",
    # results
    "log_columns": "biped_slide.analysis.log",
    "compute_metrics": "biped_slide.analysis.metrics",
    "simulate": "biped_slide.analysis.report",
    "reproduce": "biped_slide.analysis.report",
    "load_spec": "biped_slide.sweep",
    "run_sweep": "biped_slide.sweep",
    # errors
    "BipedSlideError": "biped_slide.errors",
}

__all__ = ["__version__", *sorted(_EXPORTS)]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
