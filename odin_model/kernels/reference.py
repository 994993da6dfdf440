"""Samples of the lawnmower reference on Python floats (the LawnmowerReference FMU's hot path).

The same geometry and timing as :meth:`odin_model.reference.Lawnmower.sample` (its
segments, progress and curvature), returning lists instead of arrays.
"""

from __future__ import annotations

import math
from bisect import bisect_right

from ..reference import Lawnmower, LawnmowerParameters


class Sampler:
    """:func:`sample` for one path, the segment ends computed once (a binary search picks
    the segment: the first whose end lies beyond p, as :meth:`Lawnmower.point` does)."""

    def __init__(self, path: Lawnmower):
        self.path = path
        self.segments = path.segments
        self.ends = [sg.p_start + sg.length for sg in path.segments]
        self.depth = path.params.depth

    def __call__(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """eta_d(t), eta_d_dot(t), eta_d_ddot(t) as lists of 6 floats (attitude zero)."""
        path = self.path
        p_arc, p_dot, p_ddot = path.progress(t)
        p_arc = min(max(p_arc, 0.0), path.length)
        segs = self.segments
        seg = segs[min(bisect_right(self.ends, p_arc), len(segs) - 1)]
        q = p_arc - seg.p_start
        if seg.radius == 0.0:
            dx, dy = math.cos(seg.heading), math.sin(seg.heading)
            x, y = seg.start[0] + q * dx, seg.start[1] + q * dy
            ddx = ddy = 0.0
        else:
            R, k = seg.radius, seg.turn
            ang = seg.heading + k * q / R
            ca, sa = math.cos(ang), math.sin(ang)
            x, y = seg.start[0] + R * ca, seg.start[1] + R * sa
            dx, dy = k * -sa, k * ca
            ddx, ddy = -ca / R, -sa / R
        return ([x, y, self.depth, 0.0, 0.0, 0.0],
                [dx * p_dot, dy * p_dot, 0.0, 0.0, 0.0, 0.0],
                [dx * p_ddot + ddx * p_dot * p_dot, dy * p_ddot + ddy * p_dot * p_dot, 0.0, 0.0,
                 0.0, 0.0])


def sample(path: Lawnmower, t: float) -> tuple[list[float], list[float], list[float]]:
    """eta_d(t), eta_d_dot(t), eta_d_ddot(t) as lists of 6 floats (attitude zero)."""
    return Sampler(path)(t)


def region_scale(t: float, params: LawnmowerParameters) -> list[float]:
    """s(t) = s (1 + a sin(2 pi t / T)) as a list (:func:`odin_model.reference.region_scale`)."""
    if params.scale_amplitude == 0.0:
        return [float(x) for x in params.s]
    factor = 1.0 + params.scale_amplitude * math.sin(2.0 * math.pi * t / params.scale_period)
    return [float(x) * factor for x in params.s]
