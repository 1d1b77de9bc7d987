"""Human-readable tables of plans (mm and degrees for people; the data stays SI)."""

from __future__ import annotations

import math

from needle_planner.model.plan import Plan
from needle_planner.model.yaml_files import shortened


def _heading_deg(orientation: tuple[float, float, float, float]) -> float:
    x, y, z, w = orientation
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def plan_table(plan: Plan, title: str = "", detour_ratio: float | None = None) -> str:
    """The plan's segments and metrics as an aligned text table; a last line warns of a detour
    when the plan is over `detour_ratio` times its waypoint polyline."""
    lines = [title] if title else []
    if not plan.ok:
        lines.append(f"  {plan.status}: {plan.reason}")
        return "\n".join(lines)
    lines.append(
        f"  {'#':>2}  {'start x mm':>10} {'start y mm':>10} {'start z mm':>10} {'heading':>8}"
        f"  {'curvature 1/m':>13} {'radius mm':>9} {'length mm':>9} {'twist deg':>9}"
    )
    for i, s in enumerate(plan.segments):
        radius = f"{1e3 / abs(s.curvature):9.1f}" if s.curvature else f"{'line':>9}"
        lines.append(
            f"  {i:>2}  {s.position[0] * 1e3:10.3f} {s.position[1] * 1e3:10.3f}"
            f" {s.position[2] * 1e3:10.3f} {_heading_deg(s.orientation):7.1f}°"
            f"  {s.curvature:13.3f} {radius} {s.length * 1e3:9.3f} {math.degrees(s.twist):9.2f}"
        )
    m = plan.metrics
    clearance = "n/a" if m.min_clearance is None else f"{m.min_clearance * 1e3:.3f} mm"
    lines.append(
        f"  length {m.length * 1e3:.2f} mm, {m.curvature_changes} curvature changes,"
        f" {m.twists} twists, work {m.work:.4f} J, max |curvature| {m.max_curvature:.2f} 1/m,"
        f" clearance {clearance}, {m.polyline_ratio:.2f} times the waypoint polyline,"
        f" planned in {m.planning_time_s * 1e3:.2f} ms"
    )
    if plan.calibration_id:
        source = shortened(plan.calibration_source, 120) or "no source"
        lines.append(f"  calibration {shortened(plan.calibration_id, 40)} ({source})")
    if detour_ratio is not None and m.polyline_ratio > detour_ratio:
        lines.append(f"  WARNING: a detour: {m.polyline_ratio:.2f} times the waypoint polyline "
                     f"(over {detour_ratio:g})")
    return "\n".join(lines)
