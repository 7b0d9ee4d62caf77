"""Planar poses: a point and a heading theta, measured clockwise from the x2 axis (eq 3).

The frame of a pose has its axial axis along the tangent (sin theta, cos theta) and its lateral axis
along the right-hand normal (cos theta, -sin theta), so a curve starting at the pose with local
orientation theta(u) has local displacement int (sin theta, cos theta) du, exactly eq 12. Names
follow pytransform3d's habit: what is expressed in which frame.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["wrap_angle", "relative_pose", "frame_to_world"]


def wrap_angle(a):
    """Angle wrapped to (-pi, pi]."""
    return math.pi - (math.pi - a) % (2 * math.pi)


def relative_pose(p0, th0, p1, th1):
    """Pose 1 in the frame of pose 0: (lateral, axial) shape (2,) and dtheta wrapped to (-pi, pi]."""
    d = np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)
    lat = d[0] * math.cos(th0) - d[1] * math.sin(th0)
    ax = d[0] * math.sin(th0) + d[1] * math.cos(th0)
    return np.array([lat, ax]), wrap_angle(th1 - th0)


def frame_to_world(p0, th0, local, xp=np):
    """World coordinates of local (lateral, axial) displacements from pose (p0, th0).

    ``xp`` is the array module (numpy, or casadi for symbolic expressions).
    """
    c, s = xp.cos(th0), xp.sin(th0)
    return p0[0] + local[0] * c + local[1] * s, p0[1] - local[0] * s + local[1] * c
