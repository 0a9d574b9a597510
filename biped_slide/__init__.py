"""biped_slide: balance control of a point-foot biped sliding on low-friction ground.

Implements Lu, Gao, Shi, Tian and Liu, "Sliding Balance Control of a
Point-Foot Biped Robot Based on a Dual-Objective Convergent Equation" (2021).
The data flow follows the package layout: :mod:`biped_slide.model`
(Pinocchio) -> :mod:`biped_slide.symbolic` (CasADi mirror) ->
:mod:`biped_slide.convergence` (E, U, P) -> :mod:`biped_slide.codegen`
(compiled C).
"""

__version__ = "0.1.0"
