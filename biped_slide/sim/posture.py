"""Initial postures: the balanced release posture of Sections 4.1-4.3."""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel


def balanced_posture(
    model: BipedModel,
    theta: float,
    q2: float,
    x_offset: float,
    mu: float = 0.0,
    bracket: tuple[float, float] = (-1.5, 1.5),
) -> np.ndarray:
    """Posture q_p = [theta, q1, q2] with the hip angle solved for the CoM target.

    Solves x_com + mu y_com = x_offset for q1 (relative CoM, Eqs. 6-20): with
    ``x_offset = 0`` and the sliding mu this is U_sl(q_p) = 0 (Eq. 11); with
    ``mu = 0`` it places the CoM ``x_offset`` ahead of the contact point
    (U_st = -x_offset, Section 4.3).
    """

    def residual(q1: float) -> float:
        q = np.zeros(model.nq)
        q[N_BASE:] = (theta, q1, q2)
        x, y = model.com_relative(q)
        return x + mu * y - x_offset

    lo, hi = bracket
    if residual(lo) * residual(hi) > 0:
        raise BipedSlideError(
            f"no hip angle in {bracket} rad puts the CoM at x + {mu} y = {x_offset} m (theta={theta}, q2={q2})"
        )
    q1 = brentq(residual, lo, hi, xtol=1e-14)
    return np.array([theta, q1, q2])


def release_state(model: BipedModel, posture: np.ndarray, speed: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(q, v) with the contact point on the ground at x = 0 and every link moving at ``speed`` (m/s)."""
    q = np.zeros(model.nq)
    q[N_BASE:] = posture
    pc = model.contact_point(q)
    q[:N_BASE] = -pc
    v = np.zeros(model.nq)
    v[0] = speed
    return q, v
