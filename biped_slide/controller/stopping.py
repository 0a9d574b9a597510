"""Stopping strategy: enter standing balance before the foot stops.

The paper leaves the sliding-to-standing switch to future work.  Balanced
sliding keeps the CoM at x_com = -mu* y_com (U_sl = 0, Eq. 11), about 7.6 cm
behind the foot for mu = 0.15, with the robot at rest relative to the foot.
When the foot sticks, friction stops decelerating the robot at once; with
the CoM that far behind and nothing moving, the standing controller cannot
recover (the paper recovers 2 cm).

The standing controller converges when U_st = -x_com tracks
-epsilon_st E_st (Eq. 2 with Eqs. 18-19), that is when x_com = epsilon_st E_st,
E_st being the angular momentum about the contact point.  So biped_slide
runs the *standing* equation, PD and torso parameters for the last
``duration`` seconds of the slide (predicted time to stop |v_foot| / a_c,
a_c = |mu*| g), while the QP keeps the *sliding* contact model
(F_x = -mu* F_y, Eqs. 39-42 and 49).  In the decelerating foot frame the
standing identity carries the extra moment m y_com a_foot; the standing
target pulls the CoM forward, and friction and that moment build up the
negative (forward) E_st that the standing controller needs at the stop.
When the foot stops, only the contact model changes.  With ``pace_shift``
the standing target is held back towards sliding balance while the slide
lasts (:func:`paced_target`).
"""

from __future__ import annotations

import math

from biped_slide.config import StoppingParams


def time_to_stop(foot_speed: float, decel: float) -> float:
    """Predicted time until the foot stops, |v| / a_c (inf without deceleration)."""
    if not (math.isfinite(foot_speed) and math.isfinite(decel)) or decel <= 0.0:
        return math.inf
    return abs(foot_speed) / decel


def should_prepare_stop(
    params: StoppingParams, foot_speed: float, decel: float, stopping: bool = False, com_speed: float = math.nan
) -> bool:
    """True when the slide is predicted to end within ``params.duration``.

    With ``params.pace_shift``, a stopping phase already under way (``stopping``)
    lasts while the CoM is predicted to stop within ``params.exit_duration``
    (|com_speed| / decel): the paced target holds sliding balance anyway, and
    the foot's speed, which the shift itself changes, no longer decides.
    """
    if not params.enabled:
        return False
    if stopping and params.pace_shift:
        return time_to_stop(com_speed, decel) <= params.exit_duration
    return time_to_stop(foot_speed, decel) <= params.duration


def paced_target(
    params: StoppingParams,
    U_ref: float,
    mu: float,
    y_com: float,
    com_speed: float,
    foot_speed: float,
    decel: float,
) -> float:
    """The stopping phase's U target: no further forward than the slide allows.

    While the foot slides, the centroidal angular momentum changes at
    -F_y U_sl (the contact force passes U_sl = x_com + mu y_com in front of
    the CoM), so a CoM shifted forward while the foot still slides pitches
    the robot forward for the rest of the slide.  With

        s = clamp(T_com / duration, 0, 1),   T_com = |v_com| / a_c,

    the time until the CoM stops (it decelerates at a_c whatever the joints
    do, unlike the foot, whose speed the shift itself changes), the target
    U_st may not pass s U_bal, U_bal = mu y_com being U_st at sliding balance
    (U_sl = 0): the target is max(U_ref, s U_bal) for mu > 0 (min for a
    backward slide).  It applies only while friction opposes a foot faster
    than ``params.pace_speed``: slower, the shift's own relative velocity
    arrests the foot, and mu* of a (nearly) stuck foot is not the kinetic
    friction.  ``U_ref`` is returned unchanged otherwise or when
    ``params.pace_shift`` is off.
    """
    if not params.pace_shift:
        return U_ref
    if not (mu * foot_speed > 0.0 and abs(foot_speed) > params.pace_speed):  # not sliding
        return U_ref
    s = min(time_to_stop(com_speed, decel) / params.duration, 1.0)
    floor = s * mu * y_com
    return max(U_ref, floor) if mu > 0.0 else min(U_ref, floor)
