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
a_c = |mu*| F_y / m), while the QP keeps the *sliding* contact model
(F_x = -mu* F_y, Eqs. 39-42 and 49).  In the decelerating foot frame the
standing identity carries the extra moment m y_com a_foot; the standing
target pulls the CoM forward, and friction and that moment build up the
negative (forward) E_st that the standing controller needs at the stop.
When the foot stops, only the contact model changes.
"""

from __future__ import annotations

import math

from biped_slide.config import StoppingParams


def time_to_stop(foot_speed: float, decel: float) -> float:
    """Predicted time until the foot stops, |v| / a_c (inf without deceleration)."""
    if not (math.isfinite(foot_speed) and math.isfinite(decel)) or decel <= 0.0:
        return math.inf
    return abs(foot_speed) / decel


def should_prepare_stop(params: StoppingParams, foot_speed: float, decel: float) -> bool:
    """True when the slide is predicted to end within ``params.duration``."""
    return params.enabled and time_to_stop(foot_speed, decel) <= params.duration
