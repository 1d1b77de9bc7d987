"""Where the bundled configuration files are: config/ of the source tree, or
share/needle_planner/config of an installed package (colcon's install tree)."""

from __future__ import annotations

from pathlib import Path

PACKAGE = "needle_planner"


def config_path(name: str) -> Path:
    """The bundled file `name` of config/ (for example "calibration.yaml"): the source tree's
    when this module runs from one, else the installed package's; the source tree's path when
    neither has it, so an error names where it was looked for."""
    package = Path(__file__).resolve().parents[1]  # needle_planner/
    candidates = [package.parent / "config" / name]
    # <prefix>/lib/python3.X/site-packages/needle_planner -> <prefix>/share/needle_planner
    if len(package.parents) > 3:
        candidates.append(package.parents[3] / "share" / PACKAGE / "config" / name)
    for candidate in candidates:
        if candidate.exists():
            return candidate
    return candidates[0]


def default_calibration_path() -> Path:
    """The bundled calibration (config/calibration.yaml: example values, not a device's)."""
    return config_path("calibration.yaml")


def default_dbc_path() -> Path:
    """The bundled CAN database (config/needle_can.dbc)."""
    return config_path("needle_can.dbc")


def scenarios_dir() -> Path:
    """The bundled scenario files (config/scenarios/)."""
    return config_path("scenarios")
