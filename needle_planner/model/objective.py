"""The work heuristic of seed eq. 6, generalised to the calibrated force model.

work = insertion_force * total_length + sum(length_i * tendon_force(curvature_i))   (J = N m)

A cost per curvature change and per twist is added when choosing between plans.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from needle_planner.model.force_model import ForceModel


@dataclass(frozen=True)
class CostWeights:
    """insertion_force: N to advance the needle; curvature_change and twist: J per event."""

    insertion_force: float = 0.5
    curvature_change: float = 0.02
    twist: float = 0.02


def work(pieces: Iterable[tuple[float, float]], model: ForceModel, insertion_force: float) -> float:
    """Work (J) to insert (curvature 1/m, length m) pieces: seed eq. 6 summed over pieces."""
    total = 0.0
    for curvature, length in pieces:
        total += length * (insertion_force + model.tendon_force(curvature))
    return total


def curvature_changes(curvatures: list[float]) -> int:
    """Adjacent pieces whose curvatures differ."""
    return sum(1 for a, b in zip(curvatures, curvatures[1:], strict=False) if a != b)


def pieces_cost(
    pieces: list[tuple[float, float]],
    model: ForceModel,
    weights: CostWeights,
    previous_curvature: float | None = None,
) -> float:
    """Work plus the curvature-change penalty (J), counting a change from `previous_curvature`."""
    curvatures = [k for k, _ in pieces]
    if previous_curvature is not None:
        curvatures.insert(0, previous_curvature)
    return work(pieces, model, weights.insertion_force) + weights.curvature_change * (
        curvature_changes(curvatures)
    )
