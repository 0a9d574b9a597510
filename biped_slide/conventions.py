"""The paper's sagittal plane inside the URDF's 3-D world frame.

The paper works in a plane with x forward and y up; angles and angular
momenta are positive counter-clockwise in that plane.  A URDF lives in 3-D.
biped_slide maps (see ``docs/conventions.md``):

* paper x  = URDF +x (``FORWARD``),
* paper y  = URDF +z (``UP``),
* paper counter-clockwise rotation = rotation about ``NORMAL = FORWARD x UP``,
  which is URDF -y.  The shipped URDF therefore declares every revolute axis
  as ``0 -1 0`` so that a positive joint angle is counter-clockwise.
"""

from __future__ import annotations

import numpy as np

#: Number of leading prismatic base coordinates q_b = [x_b, y_b]; q = [q_b, q_p] (Section 2.1).
N_BASE = 2

FORWARD: np.ndarray = np.array([1.0, 0.0, 0.0])
UP: np.ndarray = np.array([0.0, 0.0, 1.0])
NORMAL: np.ndarray = np.cross(FORWARD, UP)

#: 2x3 projection from URDF world coordinates onto the paper's (x, y).
PLANE: np.ndarray = np.vstack([FORWARD, UP])

FORWARD.setflags(write=False)
UP.setflags(write=False)
NORMAL.setflags(write=False)
PLANE.setflags(write=False)
