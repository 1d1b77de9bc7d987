"""Scenario files (YAML; JSON is valid YAML), format of ARCHITECTURE.md.

Parsing checks structure and types and names the key of every error (every number finite and
within the float range); the values themselves (distinct waypoints, positive radius, within the
request limits, ...) are checked by `search.validate.validate_request`, the same checks the
planner node applies to a WaypointList.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from needle_planner.model.objective import MOST_WEIGHT, CostWeights
from needle_planner.model.plan import MODES, InputError, PlanRequest, Vector3
from needle_planner.model.yaml_files import load_yaml_file, shown, shown_key, yaml_number

TOP_KEYS = {"needle", "entry", "waypoints", "obstacles", "margin", "calibration", "cost", "mode"}
REQUIRED_TOP_KEYS = ("needle", "entry", "waypoints")


@dataclass(frozen=True)
class Scenario:
    request: PlanRequest
    weights: CostWeights = field(default_factory=CostWeights)
    calibration: Path | None = None


def _number(value: object, key: str) -> float:
    return yaml_number(value, key, InputError)


def _vector(value: object, key: str, dimensions: int | None) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) not in (2, 3):
        raise InputError(f"{key}: expected [x, y] or [x, y, z], got {shown(value)}")
    if dimensions is not None and len(value) != dimensions:
        raise InputError(f"{key}: expected {dimensions} coordinates like the entry position")
    return tuple(_number(v, f"{key}[{i}]") for i, v in enumerate(value))


def _mapping(value: object, key: str, allowed: set[str], required: tuple[str, ...]) -> dict:
    if not isinstance(value, dict):
        raise InputError(f"{key}: expected a mapping, got {shown(value)}")
    for name in value:
        if name not in allowed:
            prefix = f"{key}." if key else ""
            raise InputError(f"{prefix}{shown_key(name)}: unknown key")
    for name in required:
        if name not in value:
            prefix = f"{key}." if key else ""
            raise InputError(f"{prefix}{name}: missing key")
    return value


def _to_3d(vector: tuple[float, ...]) -> Vector3:
    return (vector[0], vector[1], vector[2] if len(vector) == 3 else 0.0)


def parse_scenario(data: object, base_dir: Path | None = None) -> Scenario:
    """A Scenario from parsed YAML; raises InputError naming the offending key."""
    if not isinstance(data, dict):
        raise InputError(
            f"scenario: expected a mapping with keys {', '.join(REQUIRED_TOP_KEYS)}, got "
            f"{shown(data)}"
        )
    top = _mapping(data, "", TOP_KEYS, REQUIRED_TOP_KEYS)
    needle = _mapping(top["needle"], "needle", {"min_radius"}, ("min_radius",))
    entry = _mapping(top["entry"], "entry", {"position", "direction"}, ("position", "direction"))
    position = _vector(entry["position"], "entry.position", None)
    dimensions = len(position)
    direction = _vector(entry["direction"], "entry.direction", dimensions)
    waypoints = top["waypoints"]
    if not isinstance(waypoints, list):
        raise InputError(f"waypoints: expected a list of points, got {shown(waypoints)}")
    points = tuple(
        _to_3d(_vector(p, f"waypoints[{i}]", dimensions)) for i, p in enumerate(waypoints)
    )
    obstacles = top.get("obstacles", [])  # absent: none; 0, false, '' or null are errors
    if not isinstance(obstacles, list):
        raise InputError(f"obstacles: expected a list of obstacles, got {shown(obstacles)}")
    hulls = []
    for i, obstacle in enumerate(obstacles):
        key = f"obstacles[{i}]"
        vertices = _mapping(obstacle, key, {"vertices"}, ("vertices",))["vertices"]
        if not isinstance(vertices, list):
            raise InputError(f"{key}.vertices: expected a list of points")
        hulls.append(
            tuple(
                _to_3d(_vector(v, f"{key}.vertices[{j}]", dimensions))
                for j, v in enumerate(vertices)
            )
        )
    mode = top.get("mode", "anytime")
    if mode not in MODES:
        raise InputError(f"mode: expected one of {', '.join(MODES)}, got {shown(mode)}")
    weights = CostWeights()
    if "cost" in top:
        cost = _mapping(top["cost"], "cost", {"insertion_force", "curvature_change", "twist"}, ())
        values = {name: _number(value, f"cost.{name}") for name, value in cost.items()}
        for name, value in values.items():
            if not 0.0 <= value <= MOST_WEIGHT:
                raise InputError(f"cost.{name}: must lie in [0, {MOST_WEIGHT:g}], got {value:g}")
        weights = CostWeights(**values)
    calibration = None
    if "calibration" in top:
        if not isinstance(top["calibration"], str):
            raise InputError(f"calibration: expected a file path, got "
                             f"{shown(top['calibration'])}")
        calibration = Path(top["calibration"])
        if base_dir is not None and not calibration.is_absolute():
            calibration = base_dir / calibration
    request = PlanRequest(
        entry_position=_to_3d(position),
        entry_direction=_to_3d(direction),
        waypoints=points,
        min_radius=_number(needle["min_radius"], "needle.min_radius"),
        margin=_number(top.get("margin", 0.0), "margin"),
        obstacles=tuple(hulls),
        dimensions=dimensions,
        mode=mode,
    )
    return Scenario(request, weights, calibration)


def load_scenario(path: str | Path) -> Scenario:
    """Read and parse a scenario file; raises InputError naming the file and key."""
    path = Path(path)
    return parse_scenario(load_yaml_file(path, InputError, "the scenario"), path.parent)
