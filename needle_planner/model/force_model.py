"""The calibrated curvature-force model of the ribbon: k = a F^2 + b F + c.

Curvature k in 1/m, tendon force F in N. The fit is valid only on the force range it was made on;
a curvature outside the range it maps to is an error, never an extrapolation. A straight segment
(k = 0) needs no tendon force.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from needle_planner.model.yaml_files import load_yaml_file, shown, yaml_number

REQUIRED_KEYS = ("a", "b", "c", "force_range", "max_force", "source")
# The least curvature (1/m) a calibration must reach, and a needle's bound allow: a bending
# radius of 1 km. Below it an arc is a line to within the planner's tolerances over the
# workspace, and the constructions' arithmetic (an arc's length 2 alpha / k) loses its meaning.
LEAST_CURVATURE = 1e-3
OPTIONAL_KEYS = ("example", "fit")
SOURCE_LINE = 120  # characters of a calibration's source carried with its identity


class CalibrationError(ValueError):
    """A calibration file or value that cannot be used; the message names the key."""


class CurvatureOutOfRange(ValueError):
    """A curvature that the calibrated model does not cover."""


@dataclass(frozen=True)
class ForceModel:
    """k = a F^2 + b F + c, monotonic increasing on [force_min, force_max].

    a: 1/(m N^2), b: 1/(m N), c: 1/m, forces in N. `max_force` (N) is the largest force ever
    commanded; it lies inside the fitted range.
    """

    a: float
    b: float
    c: float
    force_min: float
    force_max: float
    max_force: float
    source: str = ""
    example: bool = False

    def __post_init__(self) -> None:
        for name in ("a", "b", "c", "force_min", "force_max", "max_force"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise CalibrationError(f"{name}: must be a finite number, got {value!r}")
        if not 0.0 <= self.force_min < self.force_max:
            raise CalibrationError(
                f"force_range: need 0 <= min < max, got [{self.force_min}, {self.force_max}]"
            )
        if not self.force_min < self.max_force <= self.force_max:
            raise CalibrationError(
                f"max_force: {self.max_force} N must lie inside the fitted force_range "
                f"({self.force_min}, {self.force_max}] N"
            )
        for force in (self.force_min, self.max_force):
            if self.slope(force) <= 0.0:
                raise CalibrationError(
                    f"a, b: the model is not increasing at {force} N (dk/dF = "
                    f"{self.slope(force):.4g}); a fit must be monotonic over its force range"
                )
        if self.curvature(self.max_force) <= 0.0:
            raise CalibrationError("a, b, c: the model gives no positive curvature in range")
        if self.curvature(self.max_force) < LEAST_CURVATURE:
            raise CalibrationError(
                f"a, b, c: the largest curvature in range, {self.curvature(self.max_force):.6g} "
                f"1/m, is below {LEAST_CURVATURE:g} 1/m (a bending radius of "
                f"{1.0 / LEAST_CURVATURE:g} m)")

    @functools.cached_property
    def identity(self) -> str:
        """What names this calibration in plans, recordings and CAN logs: a hash of the values
        that decide every force (a, b, c, the force range, max_force), so two files with the
        same fit have the same identity whatever their comments, and any change of a value
        gives another."""
        values = [self.a, self.b, self.c, self.force_min, self.force_max, self.max_force]
        text = json.dumps([float(v).hex() for v in values])
        return "sha256:" + hashlib.sha256(text.encode("ascii")).hexdigest()[:16]

    @property
    def source_line(self) -> str:
        """The first line of the calibration's `source`, at most SOURCE_LINE characters (a
        label for messages; the identity is what is compared)."""
        first = self.source.strip().splitlines()[0] if self.source.strip() else ""
        return first if len(first) <= SOURCE_LINE else first[:SOURCE_LINE - 3] + "..."

    def slope(self, force: float) -> float:
        """dk/dF (1/(m N)) at `force` (N)."""
        return 2.0 * self.a * force + self.b

    def curvature(self, force: float) -> float:
        """Curvature (1/m) the model predicts for a tendon force (N)."""
        return (self.a * force + self.b) * force + self.c

    # Cached: tendon_force asks for both on every piece the planner costs.
    @functools.cached_property
    def curvature_min(self) -> float:
        """Smallest non-zero |curvature| (1/m) the model covers (0 when it reaches zero)."""
        return max(0.0, self.curvature(self.force_min))

    @functools.cached_property
    def curvature_max(self) -> float:
        """Largest |curvature| (1/m) reachable with at most max_force."""
        return self.curvature(self.max_force)

    def tendon_force(self, curvature: float) -> float:
        """Tendon force (N, >= 0) that bends the ribbon to |curvature| (1/m); 0 when straight.

        Inverts the quadratic as in seed eq. 4, with the root inside the fitted range.
        Raises CurvatureOutOfRange outside [curvature_min, curvature_max].
        """
        k = abs(curvature)
        if k == 0.0:
            return 0.0
        low, high = self.curvature_min, self.curvature_max
        tolerance = 1e-9 * high
        if not low - tolerance <= k <= high + tolerance:
            raise CurvatureOutOfRange(
                f"|curvature| {k:.6g} 1/m is outside the calibrated range "
                f"[{low:.6g}, {high:.6g}] 1/m"
            )
        return self.forces(k)

    def forces(self, curvatures):
        """Tendon forces (N) of |curvatures| already known to lie in the calibrated range: a
        float or a numpy array of them (the same formula as tendon_force, elementwise)."""
        # numpy's functions for arrays, the math module's for a float (the planner's hot path).
        arrays = isinstance(curvatures, np.ndarray)
        sqrt, larger, smaller = (np.sqrt, np.maximum, np.minimum) if arrays else (math.sqrt, max,
                                                                                   min)
        k = abs(curvatures)
        if self.a == 0.0:
            force = (k - self.c) / self.b
        else:
            # Numerically stable root of a F^2 + b F + (c - k) = 0 (seed eq. 4).
            root = sqrt(larger(self.b * self.b - 4.0 * self.a * (self.c - k), 0.0))
            if self.b >= 0.0:
                force = 2.0 * (k - self.c) / (self.b + root)
            else:
                force = (root - self.b) / (2.0 * self.a)
        return smaller(larger(force, self.force_min), self.max_force)


def load_calibration(path: str | Path) -> ForceModel:
    """Read a calibration YAML (keys: a, b, c, force_range, max_force, source)."""
    path = Path(path)
    data = load_yaml_file(path, CalibrationError, "the calibration")
    if not isinstance(data, dict):
        raise CalibrationError(f"{path}: a calibration is a mapping of keys {REQUIRED_KEYS}")
    unknown = sorted(map(str, set(data) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS)))
    if unknown:
        raise CalibrationError(f"{path}: unknown key {shown(unknown[0])}")
    missing = [key for key in REQUIRED_KEYS if key not in data]
    if missing:
        raise CalibrationError(f"{path}: missing key {missing[0]!r}")
    force_range = data["force_range"]
    if not (isinstance(force_range, list) and len(force_range) == 2):
        raise CalibrationError(f"{path}: force_range: must be [min, max] in N")
    try:
        numbers = {key: yaml_number(data[key], key, CalibrationError)
                   for key in ("a", "b", "c", "max_force")}
        low, high = (yaml_number(v, f"force_range[{i}]", CalibrationError)
                     for i, v in enumerate(force_range))
        return ForceModel(
            **numbers,
            force_min=low,
            force_max=high,
            source=str(data["source"]),
            example=bool(data.get("example", False)),
        )
    except CalibrationError as error:
        raise CalibrationError(f"{path}: {error}") from None
