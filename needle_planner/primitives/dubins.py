"""Dubins' six words (Dubins 1957): the shortest paths of bounded curvature between two planar
poses are of the form CSC or CCC, arcs (C) of the tightest curvature and a line (S). Each word's
closed form, for floats or for whole numpy grids of poses at once.

Angles in rad, lengths normalised by the turning radius (multiply by 1/k for metres).
"""

from __future__ import annotations

import contextlib
import math

import numpy as np

from needle_planner.geometry.frames import TAU

WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
# Turns of a Dubins word within this (rad) of a full turn are rounding (a heading 1e-18 rad to
# the wrong side of the chord), not loops: they are taken as no turn, which moves the leg's end
# by 1e-10 of the radius, inside the leg builder's end check.
TURN_EPS = 1e-10


class _Scalar:
    """numpy's functions used below, for plain floats (numpy's are slow on scalars), and the
    turn of a Dubins word wrapped to [0, 2 pi)."""

    sin, cos, arctan2 = staticmethod(math.sin), staticmethod(math.cos), staticmethod(math.atan2)

    @staticmethod
    def sqrt(x):
        return math.sqrt(x) if x >= 0.0 else math.nan

    @staticmethod
    def arccos(x):
        return math.acos(x) if -1.0 <= x <= 1.0 else math.nan

    @staticmethod
    def wrap(x):
        x %= TAU
        return 0.0 if x > TAU - TURN_EPS else x

    @staticmethod
    def errstate(**_):
        return contextlib.nullcontext()


class Arrays:
    """The same for numpy arrays (NaN outside sqrt's and arccos' domains); `wrap` is used on
    grids of headings too."""

    sin, cos, arctan2, sqrt, arccos = np.sin, np.cos, np.arctan2, np.sqrt, np.arccos
    errstate = np.errstate

    @staticmethod
    def wrap(x):
        """x wrapped as _Scalar.wrap does (numpy's floor-mod % is ten times slower)."""
        x = x - TAU * np.floor(x * (1.0 / TAU))
        return np.where(x > TAU - TURN_EPS, 0.0, x)


def dubins_words(alpha, beta, d, only=WORDS):
    """Normalised Dubins words (t, p, q: arrays, or floats for float input; NaN where a word
    does not exist) for a start heading alpha and goal heading beta relative to the chord,
    chord length d in radii; the words in `only` (all six by default)."""
    xp = _Scalar if isinstance(alpha, float) else Arrays
    sa, sb, ca, cb = xp.sin(alpha), xp.sin(beta), xp.cos(alpha), xp.cos(beta)
    cab = ca * cb + sa * sb  # cos(alpha - beta), from the factors (cheaper on a grid)
    wrap = xp.wrap
    out = {}
    with xp.errstate(invalid="ignore"):
        if "LSL" in only:
            p_sq = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb)
            t1 = xp.arctan2(cb - ca, d + sa - sb)
            out["LSL"] = (wrap(t1 - alpha), xp.sqrt(p_sq), wrap(beta - t1))
        if "RSR" in only:
            p_sq = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa)
            t1 = xp.arctan2(ca - cb, d - sa + sb)
            out["RSR"] = (wrap(alpha - t1), xp.sqrt(p_sq), wrap(t1 - beta))
        if "LSR" in only:
            p = xp.sqrt(-2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb))
            t2 = xp.arctan2(-ca - cb, d + sa + sb) - xp.arctan2(-2.0, p)
            out["LSR"] = (wrap(t2 - alpha), p, wrap(t2 - beta))
        if "RSL" in only:
            p = xp.sqrt(d * d - 2.0 + 2.0 * cab - 2.0 * d * (sa + sb))
            t2 = xp.arctan2(ca + cb, d - sa - sb) - xp.arctan2(2.0, p)
            out["RSL"] = (wrap(alpha - t2), p, wrap(beta - t2))
        if "RLR" in only:
            p = wrap(TAU - xp.arccos((6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0))
            t = wrap(alpha - xp.arctan2(ca - cb, d - sa + sb) + p / 2.0)
            out["RLR"] = (t, p, wrap(alpha - beta - t + p))
        if "LRL" in only:
            p = wrap(TAU - xp.arccos((6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0))
            t = wrap(-alpha - xp.arctan2(ca - cb, d + sa - sb) + p / 2.0)
            out["LRL"] = (t, p, wrap(beta - alpha - t + p))
    return out
