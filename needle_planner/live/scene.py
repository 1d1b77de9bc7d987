"""The Foxglove 3D scene of an insertion (foxglove.SceneUpdate), from plain core types: no ROS.

Entities, each replaced whole by the next update of its id (frame: the plan's):
  entry        an arrow along the insertion direction at the entry
  waypoints    a sphere per waypoint, in order
  obstacles    every polyhedron's hull (a triangle list each), every polygon's outline
  margin       the same, grown by the request's margin (translucent: the clearance kept;
               live.drawing.margin_meshes)
  plan         one line per segment of the executing plan, coloured by curvature
               (live.drawing.curvature_rgba: blue negative, grey straight, red positive)
  replaced     what continuations replaced: each earlier plan beyond its take-over, grey
  takeovers    a sphere where each continuation took over, with its plan id
  executed     the tip's executed path (the executed_path topic), once it exists
  tip          the tip pose (tip_pose), or else the plan's frame at the driver's depth, as an
               arrow, and the ribbon's bending plane there: a thin square spanned by the
               tangent (x) and the side it bends toward (y), normal to z

Every drawn plan is sampled by geometry.segments.sample_plan within live.drawing.MOST_POSES,
like the RViz markers; the executed path is thinned to MOST_POSES points evenly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from needle_planner.geometry.frames import entry_frame, matrix_to_quaternion
from needle_planner.geometry.segments import plan_after, plan_frame_at, sample_plan
from needle_planner.live.drawing import MOST_POSES, curvature_rgba, margin_meshes, obstacle_meshes
from needle_planner.model.plan import Plan, PlanRequest

# Sizes drawn (m), at the scale of a brain: waypoints and take-overs 1.5 mm and 1 mm spheres,
# plan lines 0.5 mm, the bending plane a 6 mm square.
WAYPOINT_SIZE = 0.0015
TAKEOVER_SIZE = 0.001
LINE_WIDTH = 0.0005
PLANE_SIZE = 0.006
ARROW_LENGTH = 0.006
# Plan lines are sampled this far apart (m) at most, as the planner's path_step default.
SAMPLE_STEP = 0.0005
# Take-overs kept in the scene (the oldest dropped first): bounded whatever the session's length.
MOST_TAKEOVERS = 50

WAYPOINT_COLOUR = (0.2, 0.8, 0.2, 1.0)
OBSTACLE_COLOUR = (0.5, 0.5, 0.5, 0.6)
MARGIN_COLOUR = (0.9, 0.6, 0.1, 0.2)
REPLACED_COLOUR = (0.6, 0.6, 0.6, 0.35)
TAKEOVER_COLOUR = (1.0, 0.85, 0.0, 1.0)
EXECUTED_COLOUR = (0.1, 0.9, 0.9, 1.0)
TIP_COLOUR = (1.0, 1.0, 1.0, 1.0)
PLANE_COLOUR = (0.3, 0.5, 1.0, 0.35)

ENTITY_IDS = ("entry", "waypoints", "obstacles", "margin", "plan", "replaced", "takeovers",
              "executed", "tip")


@dataclass(frozen=True)
class TakeOverMark:
    """Where a continuation took the executing plan over: its plan id, the depth (m of
    insertion) and the point (m)."""

    plan_id: int
    depth: float
    position: tuple[float, float, float]


@dataclass
class Scene:
    """What the scene shows now; `plan_update` and `tip_update` give its entities."""

    frame_id: str = "world"
    plan_id: int = 0
    plan: Plan | None = None
    request: PlanRequest | None = None
    replaced: list[tuple] = field(default_factory=list)  # segments of earlier plans
    takeovers: list[TakeOverMark] = field(default_factory=list)
    executed: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    tip: tuple[tuple[float, float, float], tuple[float, float, float, float]] | None = None
    depth: float | None = None  # m of insertion the driver reports

    def set_plan(self, plan_id: int, continues_plan_id: int, plan: Plan,
                 request: PlanRequest, frame_id: str) -> None:
        """A plan the planner published (only an `ok` one is drawn: a refused request leaves
        the executing plan in place). A continuation of the drawn plan keeps what it
        replaces and its take-over point; any other plan starts the scene afresh."""
        if not plan.ok or not plan.segments:
            return
        previous = self.plan
        if previous is not None and continues_plan_id and continues_plan_id == self.plan_id:
            depth = plan.splice_depth
            self.replaced.append(plan_after(previous.segments, depth - previous.start_depth))
            if plan.start_depth > 0.0:
                position = plan.segments[0].position
            else:
                position, _, _ = plan_frame_at(plan.segments, depth)
            self.takeovers.append(TakeOverMark(plan_id, depth, tuple(position)))
            del self.replaced[:-MOST_TAKEOVERS], self.takeovers[:-MOST_TAKEOVERS]
        else:
            self.replaced, self.takeovers = [], []
            self.executed = np.zeros((0, 3))
        self.plan_id, self.plan, self.request, self.frame_id = plan_id, plan, request, frame_id

    def set_executed(self, positions) -> None:
        """The tip's executed path ((n, 3) m), thinned evenly to MOST_POSES points."""
        points = np.asarray(positions, dtype=float).reshape(-1, 3)
        points = points[np.isfinite(points).all(axis=1)]
        if len(points) > MOST_POSES:
            points = points[np.linspace(0, len(points) - 1, MOST_POSES).round().astype(int)]
        self.executed = points

    def set_tip(self, position, orientation) -> None:
        """The tracked tip pose (m, a quaternion x, y, z, w); ignored unless finite."""
        if all(map(math.isfinite, (*position, *orientation))) and any(orientation):
            self.tip = (tuple(position), tuple(orientation))

    def set_depth(self, depth: float) -> None:
        """The driver's insertion depth (m), where the tip is drawn while no tip pose came."""
        if math.isfinite(depth):
            self.depth = depth

    def plan_update(self, stamp_ns: int) -> SceneUpdate:
        """Every entity but the tip's: sent when a plan or the executed path changes."""
        return SceneUpdate(entities=[self._entity(name, stamp_ns, **parts)
                                     for name, parts in self._plan_parts().items()])

    def tip_update(self, stamp_ns: int) -> SceneUpdate:
        """The tip's entity: sent as the tip moves."""
        return SceneUpdate(entities=[self._entity("tip", stamp_ns, **self._tip_parts())])

    def _entity(self, name: str, stamp_ns: int, **parts) -> SceneEntity:
        return SceneEntity(timestamp=Timestamp(stamp_ns // 1_000_000_000,
                                               stamp_ns % 1_000_000_000),
                           frame_id=self.frame_id, id=name, **parts)

    def _plan_parts(self) -> dict[str, dict]:
        parts = {"entry": {}, "waypoints": {}, "obstacles": {}, "margin": {}, "plan": {},
                 "replaced": {}, "takeovers": {}, "executed": {}}
        request, plan = self.request, self.plan
        if request is not None:
            rotation = entry_frame(request.entry_direction)
            parts["entry"] = {"arrows": [_arrow(request.entry_position,
                                                matrix_to_quaternion(rotation), WAYPOINT_COLOUR)]}
            parts["waypoints"] = {"spheres": [
                SpherePrimitive(pose=_pose(p), size=_size(WAYPOINT_SIZE),
                                color=_colour(WAYPOINT_COLOUR)) for p in request.waypoints]}
            parts["obstacles"] = _solids_and_outlines(*obstacle_meshes(request.obstacles),
                                                      OBSTACLE_COLOUR)
            parts["margin"] = _solids_and_outlines(
                *margin_meshes(request.obstacles, request.margin), MARGIN_COLOUR)
        if plan is not None:
            limit = plan.metrics.max_curvature
            samples = sample_plan(plan.segments, SAMPLE_STEP, MOST_POSES)
            parts["plan"] = {"lines": [
                _line(positions, curvature_rgba(segment.curvature, limit))
                for segment, (positions, _) in zip(plan.segments, samples, strict=True)]}
        replaced = [segments for segments in self.replaced if segments]
        if replaced:
            most = max(2, MOST_POSES // len(replaced))
            parts["replaced"] = {"lines": [
                _line(positions, REPLACED_COLOUR)
                for segments in replaced for positions, _ in sample_plan(segments, SAMPLE_STEP,
                                                                         most)]}
        if self.takeovers:
            parts["takeovers"] = {
                "spheres": [SpherePrimitive(pose=_pose(mark.position), size=_size(TAKEOVER_SIZE),
                                            color=_colour(TAKEOVER_COLOUR))
                            for mark in self.takeovers],
                "texts": [TextPrimitive(pose=_pose(mark.position), billboard=True,
                                        font_size=12.0, scale_invariant=True,
                                        color=_colour(TAKEOVER_COLOUR),
                                        text=f"plan {mark.plan_id} at {mark.depth * 1e3:.1f} mm")
                          for mark in self.takeovers]}
        if len(self.executed) > 1:
            parts["executed"] = {"lines": [_line(self.executed, EXECUTED_COLOUR)]}
        return parts

    def _tip_parts(self) -> dict:
        frame = self.tip_frame()
        if frame is None:
            return {}
        position, orientation = frame
        plane = CubePrimitive(pose=_pose(position, orientation),
                              size=Vector3(x=PLANE_SIZE, y=PLANE_SIZE, z=PLANE_SIZE / 100.0),
                              color=_colour(PLANE_COLOUR))
        return {"arrows": [_arrow(position, orientation, TIP_COLOUR)], "cubes": [plane]}

    def tip_frame(self):
        """(position, quaternion) of the tip drawn: the tracked pose, or else the plan's frame
        at the driver's depth; None when neither is known."""
        if self.tip is not None:
            return self.tip
        if self.plan is None or self.depth is None:
            return None
        position, rotation, _ = plan_frame_at(self.plan.segments,
                                              self.depth - self.plan.start_depth)
        return tuple(position), matrix_to_quaternion(rotation)


def _colour(rgba) -> Color:
    r, g, b, a = rgba
    return Color(r=r, g=g, b=b, a=a)


def _size(diameter: float) -> Vector3:
    return Vector3(x=diameter, y=diameter, z=diameter)


def _pose(position, orientation=(0.0, 0.0, 0.0, 1.0)) -> Pose:
    x, y, z = (float(c) for c in position)
    qx, qy, qz, qw = (float(c) for c in orientation)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def _points(array) -> list[Point3]:
    return [Point3(x=x, y=y, z=z) for x, y, z in np.asarray(array, dtype=float).tolist()]


def _line(positions, rgba, kind=LinePrimitiveLineType.LineStrip) -> LinePrimitive:
    return LinePrimitive(type=kind, pose=_pose((0.0, 0.0, 0.0)), thickness=LINE_WIDTH,
                         points=_points(positions), color=_colour(rgba))


def _arrow(position, orientation, rgba) -> ArrowPrimitive:
    return ArrowPrimitive(pose=_pose(position, orientation), shaft_length=ARROW_LENGTH * 0.7,
                          shaft_diameter=ARROW_LENGTH * 0.08, head_length=ARROW_LENGTH * 0.3,
                          head_diameter=ARROW_LENGTH * 0.2, color=_colour(rgba))


def _solids_and_outlines(meshes, outlines, rgba) -> dict:
    """A triangle list per mesh (its corners once, the triangles as indices), and one line
    list of every outline edge."""
    parts = {}
    if meshes:
        parts["triangles"] = [
            TriangleListPrimitive(pose=_pose((0.0, 0.0, 0.0)), points=_points(corners),
                                  indices=triangles.reshape(-1).tolist(), color=_colour(rgba))
            for corners, triangles in meshes]
    if len(outlines):
        parts["lines"] = [_line(outlines, rgba, LinePrimitiveLineType.LineList)]
    return parts
