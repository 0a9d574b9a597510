"""Initial postures: the balanced release posture of Sections 4.1-4.3."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.optimize import brentq

from biped_slide.conventions import N_BASE
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel


def release_joints(model: BipedModel, theta: float, joints: Mapping[str, float] | None = None) -> np.ndarray:
    """q_p before the balance joint is solved: the torso at ``theta``, the posture task's joints at their
    references (the knee at -90 degrees for the paper's biped), ``joints`` (name -> value) over both, zero elsewhere.

    Raises
    ------
    BipedSlideError
        For a name in ``joints`` that is not a posture coordinate of the robot.
    """
    qp = np.zeros(model.n_posture)
    qp[0] = theta
    for j, ref in zip(model.posture_joints, model.posture_references, strict=True):
        qp[j - N_BASE] = ref
    names = model.coordinate_names
    for name, value in (joints or {}).items():
        if name not in names[N_BASE:]:
            raise BipedSlideError(
                f"release joint {name!r} is not a posture joint of {model.name}; they are {names[N_BASE:]}"
            )
        qp[names.index(name) - N_BASE] = float(value)
    return qp


def balanced_posture(
    model: BipedModel,
    theta: float,
    x_offset: float,
    mu: float = 0.0,
    joints: Mapping[str, float] | None = None,
    bracket: tuple[float, float] = (-1.5, 1.5),
) -> np.ndarray:
    """Posture q_p with the balance joint (the hip) solved for the CoM target.

    The other coordinates come from :func:`release_joints`.  Solves
    x_com + mu y_com = x_offset for the balance joint (relative CoM,
    Eqs. 6-20): with ``x_offset = 0`` and the sliding mu this is
    U_sl(q_p) = 0 (Eq. 11); with ``mu = 0`` it places the CoM ``x_offset``
    ahead of the contact point (U_st = -x_offset, Section 4.3).
    """
    qp = release_joints(model, theta, joints)
    k = model.balance_joint - N_BASE
    q = np.zeros(model.nq)

    def residual(angle: float) -> float:
        qp[k] = angle
        q[N_BASE:] = qp
        x, y = model.com_relative(q)
        return x + mu * y - x_offset

    lo, hi = bracket
    if residual(lo) * residual(hi) > 0:
        name = model.coordinate_names[model.balance_joint]
        raise BipedSlideError(
            f"no {name} angle in {bracket} rad puts the CoM at x + {mu} y = {x_offset} m (theta={theta}, "
            f"the other joints {dict(zip(model.coordinate_names[N_BASE:], qp.tolist(), strict=True))})"
        )
    qp[k] = brentq(residual, lo, hi, xtol=1e-14)
    return qp.copy()


def release_state(model: BipedModel, posture: np.ndarray, speed: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) with the contact point on the ground at x = 0 and every link moving at ``speed`` (m/s)."""
    q = np.zeros(model.nq)
    q[N_BASE:] = posture
    pc = model.contact_point(q)
    q[:N_BASE] = -pc
    v = np.zeros(model.nq)
    v[0] = speed
    return q, v
