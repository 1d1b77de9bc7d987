"""How far the (estimated) tip is from the executing plan at the depth it has reached."""

from __future__ import annotations

import math
from dataclasses import dataclass

from needle_planner.geometry.frames import Frame
from needle_planner.geometry.segments import plan_frame_at


@dataclass(frozen=True)
class Deviation:
    """The tip against the plan at `depth` (m of insertion): the distance between the
    positions (m) and the angle between the tangents (rad), and the plan's tip frame there."""

    depth: float
    position: float
    heading: float
    planned: Frame | None = None

    def shown(self) -> str:
        return (f"{self.position * 1e3:.3f} mm, {math.degrees(self.heading):.2f} deg at "
                f"{self.depth * 1e3:.1f} mm")


def deviation(segments, plan_start: float, frame: Frame, depth: float) -> Deviation:
    """The tip `frame` at `depth` (m of insertion) against the plan `segments`, which the
    needle began to follow at `plan_start` (m of insertion: 0 for a plan from the entry)."""
    position, rotation, _ = plan_frame_at(segments, depth - plan_start)
    planned = Frame.of(position, rotation)
    cosine = sum(a * b for a, b in zip(planned.axis(0), frame.axis(0), strict=True))
    return Deviation(depth, math.dist(position, frame.position),
                     math.acos(max(-1.0, min(1.0, cosine))), planned)
