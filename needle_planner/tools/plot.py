"""Figures of plans: waypoints, entry and segments coloured by curvature (matplotlib, no screen)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from needle_planner.collision.polygon import Polygon, convex_hull, offset_corners  # noqa: E402
from needle_planner.collision.polyhedron import polyhedron_hull  # noqa: E402
from needle_planner.geometry.frames import unit_vector  # noqa: E402
from needle_planner.geometry.segments import plan_frame_at, sample_plan  # noqa: E402
from needle_planner.model.plan import Plan, PlanRequest  # noqa: E402

SAMPLE_STEP = 0.0002  # m between drawn points
# Most drawn points of one plan (each segment's ends aside): beyond SAMPLE_STEP x MOST_POINTS
# (1 m) of plan they are spread evenly, so no plan makes a figure slow or large.
MOST_POINTS = 5000


def take_over_point(plan: Plan) -> tuple[float, float, float] | None:
    """Where a continuation takes over from the plan it continues (m), None for a plan from the
    entry (or one without segments)."""
    if plan.splice_depth <= 0.0 or not plan.segments:
        return None
    position, _, _ = plan_frame_at(plan.segments, plan.splice_depth - plan.start_depth)
    return position


def plot_plans(items: list[tuple[str, PlanRequest, Plan]], path: str | Path) -> None:
    """Write one panel per (title, request, plan) to `path` (PNG); axes in mm; a continuation's
    take-over point marked."""
    count = len(items)
    columns = min(count, 3)
    rows = math.ceil(count / columns)
    figure, axes = plt.subplots(rows, columns, figsize=(5.5 * columns, 4.5 * rows), squeeze=False)
    limit = (
        max((abs(s.curvature) for _, _, plan in items for s in plan.segments), default=1.0) or 1.0
    )
    for axis in axes.flat[count:]:
        axis.set_visible(False)
    for index, (title, request, plan) in enumerate(items):
        axis = axes.flat[index]
        if request.dimensions == 3:
            axis.remove()
            axis = figure.add_subplot(rows, columns, index + 1, projection="3d")
            _draw_3d(figure, axis, title, request, plan, limit)
            continue
        lines, colours = _curvature_lines(plan, 2)
        if lines:
            collection = LineCollection(lines, cmap="coolwarm", linewidths=2.5)
            collection.set_array(colours)
            collection.set_clim(-limit, limit)
            axis.add_collection(collection)
            figure.colorbar(collection, ax=axis, label="curvature (1/m)")
        for j, vertices in enumerate(request.obstacles):
            polygon, _ = Polygon.from_vertices(vertices)
            hull = [(x * 1e3, y * 1e3) for x, y in polygon.vertices]
            axis.add_patch(PolygonPatch(hull, closed=True, facecolor="0.55", edgecolor="0.25",
                                        alpha=0.8, label="obstacles" if j == 0 else None))
            if request.margin > 0.0:
                ring = convex_hull(offset_corners(polygon, request.margin))
                axis.add_patch(PolygonPatch([(x * 1e3, y * 1e3) for x, y in ring], closed=True,
                                            fill=False, edgecolor="0.4", linestyle=":",
                                            linewidth=0.8))
        (ex, ey, _) = request.entry_position
        dx, dy = unit_vector(request.entry_direction[:2]) if any(request.entry_direction) \
            else (0.0, 0.0)
        axis.annotate(
            "",
            xy=(ex * 1e3 + 5 * dx, ey * 1e3 + 5 * dy),
            xytext=(ex * 1e3, ey * 1e3),
            arrowprops={"arrowstyle": "->", "color": "black", "lw": 1.5},
        )
        axis.plot([ex * 1e3], [ey * 1e3], "ks", label="entry")
        wx = [p[0] * 1e3 for p in request.waypoints]
        wy = [p[1] * 1e3 for p in request.waypoints]
        axis.plot(wx, wy, "o", color="tab:green", markeredgecolor="black", label="waypoints")
        taken_over = take_over_point(plan)
        if taken_over is not None:
            axis.plot([taken_over[0] * 1e3], [taken_over[1] * 1e3], "kx", ms=10, mew=2,
                      label=f"take-over ({plan.splice_depth * 1e3:.1f} mm)")
        for i, (x, y) in enumerate(zip(wx, wy, strict=True)):
            axis.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
        axis.set_title(f"{title}\n{_subtitle(plan)}", fontsize=9)
        axis.set_xlabel("x (mm)")
        axis.set_ylabel("y (mm)")
        axis.set_aspect("equal", adjustable="datalim")
        axis.autoscale_view()
        axis.grid(True, alpha=0.3)
        axis.legend(loc="best", fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _subtitle(plan: Plan) -> str:
    if not plan.ok:
        return f"{plan.status}: {plan.reason}"
    return (f"{plan.metrics.length * 1e3:.1f} mm, {plan.metrics.curvature_changes} changes, "
            f"{plan.metrics.twists} twists"
            + (f", clearance {plan.metrics.min_clearance * 1e3:.2f} mm"
               if plan.metrics.min_clearance is not None else ""))


def _draw_3d(figure, axis, title: str, request: PlanRequest, plan: Plan, limit: float) -> None:
    """A 3D plan: segments coloured by curvature, twists marked, polyhedra as hull faces."""
    lines, colours = _curvature_lines(plan, 3)
    if lines:
        collection = Line3DCollection(lines, cmap="coolwarm", linewidths=2.5)
        collection.set_array(colours)
        collection.set_clim(-limit, limit)
        axis.add_collection3d(collection)
        # Padded clear of the z axis' label.
        figure.colorbar(collection, ax=axis, label="curvature (1/m)", shrink=0.6, pad=0.12)
    twisted = [s.position for s in plan.segments if s.twist != 0.0]
    if twisted:
        axis.scatter(*[[p[i] * 1e3 for p in twisted] for i in range(3)], marker="^",
                     color="tab:orange", label="twist")
    for j, vertices in enumerate(request.obstacles):
        try:
            solid = polyhedron_hull(vertices)
        except ValueError:
            continue
        faces = [[tuple(c * 1e3 for c in solid.vertices[i]) for i in tri]
                 for tri in solid.triangles]
        axis.add_collection3d(Poly3DCollection(faces, facecolor="0.55", edgecolor="0.3",
                                               alpha=0.5, label="obstacles" if j == 0 else None))
    points = [request.entry_position, *request.waypoints]
    axis.scatter(*[[p[i] * 1e3 for p in points[1:]] for i in range(3)], color="tab:green",
                 edgecolor="black", label="waypoints")
    axis.scatter(*[[points[0][i] * 1e3] for i in range(3)], color="black", marker="s",
                 label="entry")
    taken_over = take_over_point(plan)
    if taken_over is not None:
        axis.scatter(*[[taken_over[i] * 1e3] for i in range(3)], color="black", marker="x",
                     s=60, label=f"take-over ({plan.splice_depth * 1e3:.1f} mm)")
    everything = [tuple(c * 1e3 for c in p) for p in points] + [p for ln in lines for p in ln]
    for vertices in request.obstacles:
        everything += [tuple(c * 1e3 for c in v) for v in vertices]
    # Equal scales on the three axes (a millimetre is as long on each), so bends and
    # clearances look as they are: one cube around everything drawn.
    lows = [min(p[i] for p in everything) for i in range(3)]
    highs = [max(p[i] for p in everything) for i in range(3)]
    half = max(h - lo for lo, h in zip(lows, highs, strict=True)) / 2.0 + 2.0
    for low, high, setter in zip(lows, highs, (axis.set_xlim, axis.set_ylim, axis.set_zlim),
                                 strict=True):
        middle = (low + high) / 2.0
        setter(middle - half, middle + half)
    axis.set_box_aspect((1.0, 1.0, 1.0))
    axis.set_title(f"{title}\n{_subtitle(plan)}", fontsize=9)
    axis.set_xlabel("x (mm)")
    axis.set_ylabel("y (mm)")
    axis.set_zlabel("z (mm)")
    # Below the panel, not over the plan.
    axis.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=4, fontsize=7,
                frameon=False)


def _curvature_lines(plan, dimensions: int):
    """The plan sampled every SAMPLE_STEP (at most MOST_POINTS points) as line pieces in mm
    (x, y or x, y, z), and the curvature of each piece's segment, for a line collection
    coloured by curvature."""
    lines, colours = [], []
    samples = sample_plan(plan.segments, SAMPLE_STEP, MOST_POINTS)
    for segment, (positions, _) in zip(plan.segments, samples, strict=True):
        points = [tuple(p) for p in (positions[:, :dimensions] * 1e3).tolist()]
        lines += list(zip(points, points[1:], strict=False))
        colours += [segment.curvature] * (len(points) - 1)
    return lines, colours


def plot_insertion(request: PlanRequest, planned: Plan, replans: list[Plan], executed,
                   open_loop, path: str | Path, title: str) -> None:
    """One figure of an insertion (axes in mm; x-y, or 3D for a 3D request): the plan from the
    entry, the plans that took over from a measured pose (each from its start, the take-over
    points marked), the executed tip path and, for comparison, where the tip went open loop
    (`executed`, `open_loop`: (n, 3) arrays of m)."""
    figure = plt.figure(figsize=(7.5, 6.0))
    spatial = request.dimensions == 3
    axis = figure.add_subplot(projection="3d") if spatial else figure.add_subplot()

    def draw(points, *style, **options):
        coordinates = [points[:, i] * 1e3 for i in range(3 if spatial else 2)]
        axis.plot(*coordinates, *style, **options)

    for plan, label, style in [(planned, "planned", {"color": "0.35", "linewidth": 2.0}),
                               *[(p, "re-planned" if i == 0 else None,
                                  {"color": "tab:orange", "linewidth": 1.2})
                                 for i, p in enumerate(replans)]]:
        samples = sample_plan(plan.segments, SAMPLE_STEP, MOST_POINTS)
        if samples:
            draw(np.concatenate([p for p, _ in samples]), label=label, **style)
    starts = np.array([p.segments[0].position for p in replans if p.segments])
    if len(starts):
        draw(starts, "x", color="tab:orange", markersize=5, label="take-over points")
    for points, label, style in [(np.asarray(open_loop), "executed, open loop (simulated)",
                                  {"color": "tab:red", "linestyle": "--", "linewidth": 1.0}),
                                 (np.asarray(executed), "executed, closed loop",
                                  {"color": "tab:blue", "linewidth": 1.2})]:
        if len(points):
            draw(points, label=label, **style)
    waypoints = np.array(request.waypoints)
    draw(waypoints, "o", color="tab:green", markeredgecolor="black", label="waypoints")
    draw(np.array([request.entry_position]), "ks", label="entry")
    axis.set_xlabel("x (mm)")
    axis.set_ylabel("y (mm)")
    if spatial:
        axis.set_zlabel("z (mm)")
        axis.set_box_aspect(None)
    else:
        axis.set_aspect("equal", adjustable="datalim")
        axis.grid(True, alpha=0.3)
    axis.set_title(title, fontsize=9)
    axis.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
