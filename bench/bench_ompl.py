"""Benchmark against the sampling planners: look-ahead, optimal and OMPL's RRT* and BIT* on the
same scenarios in one run (on demand, not by pytest; OMPL is a benchmark dependency only):

    source scripts/env.sh && pip install -r bench/requirements-ompl.txt
    python bench/bench_ompl.py [--scenarios 10] [--seconds 1.0]

Families (fixed seed, 10 waypoints, min_radius 0.03 m, the bundled calibration):

  free       bench_planner's smooth family: waypoints on a random arc chain, 8-20 mm apart;
  obstacles  the same waypoints among 20 scattered convex obstacles (bench_obstacles' scatter
             family), margin 1 mm;
  tight      waypoints 3-6 mm apart on a gentle arc chain (|k| <= 0.3 / min_radius);
  3d         bench_3d's twisted chains (a random twist before every arc) among 5 polyhedra,
             margin 1 mm.

OMPL plans leg by leg in its Dubins state space with the same minimum radius: from the pose the
previous leg ended in to the next waypoint at any of 360 headings, 1 degree apart (GoalStates;
a position-only goal region written in Python hangs BIT*), obstacles inflated by the margin (a
state is valid when its position keeps the margin from every hull; motions are checked at
0.1 mm), path length as the objective, `--seconds` of planning per leg. A scenario
succeeds when every leg has an exact solution. Its metrics come from the Dubins words between
the path's states (the shortest at the minimum radius, what OMPL's Dubins space connects with):
length, curvature changes and the work of ARCHITECTURE.md (tendon force of the tightest arc).

OMPL's Dubins space is planar. In 3D, OMPL's nearest is its Vana space (a Dubins airplane:
curvature bounded by 1/min_radius, pitch by 80 degrees, which the needle does not have), with
the goal each waypoint at any of 36 x 9 directions; RRT* plans there, with the same validity
and 1 s per leg. BIT* cannot: OMPL 2.0's BIT* needs an informed sampler, which it has only for
real-vector, SE(2), SE(3), Dubins and Reeds-Shepp spaces (n/a in the table). Vana paths are
helices, not constant-curvature segments: only their length is compared.

Reference for the free family: a Dubins touring of the waypoints, the shortest path through them
at the minimum radius over 72 headings per waypoint (dynamic programming). It is a lower bound
on length up to the heading grid, for paths of the tightest arcs only.
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's sources
sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_3d  # noqa: E402
import bench_obstacles  # noqa: E402
import bench_planner  # noqa: E402
import numpy as np  # noqa: E402

from needle_planner.collision.polygon import Polygon, point_distance  # noqa: E402
from needle_planner.collision.polyhedron import point_distance_3d, polyhedron_hull  # noqa: E402
from needle_planner.geometry.frames import TAU, Pose2D  # noqa: E402
from needle_planner.model.config_files import default_calibration_path  # noqa: E402
from needle_planner.model.force_model import load_calibration  # noqa: E402
from needle_planner.model.objective import Objective, curvature_changes  # noqa: E402
from needle_planner.model.plan import PlanRequest  # noqa: E402
from needle_planner.primitives.dubins import WORDS, dubins_words  # noqa: E402
from needle_planner.search.planner import plan_request  # noqa: E402

SEED = 20261214
MIN_RADIUS = bench_planner.MIN_RADIUS
GOAL_HEADINGS = 360
RESOLUTION = 0.0001  # m between checked states of a motion
TOUR_HEADINGS = 72
POLYHEDRA_3D = 5  # obstacles of the 3D family
VANA_PITCH = 1.4  # rad (80 degrees): the Vana space's pitch bound, the needle has none
GOAL_YAWS, GOAL_PITCHES = 36, 9  # 3D goal directions per waypoint


def tight_request(rng: random.Random) -> PlanRequest:
    pose, points = Pose2D(0.0, 0.0, 0.0), []
    for _ in range(bench_planner.WAYPOINTS):
        pose = pose.advance(rng.uniform(-0.3, 0.3) / MIN_RADIUS, rng.uniform(0.003, 0.006))
        points.append((pose.x, pose.y, 0.0))
    return PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), tuple(points), MIN_RADIUS)


def families(rng: random.Random, count: int) -> dict[str, list[PlanRequest]]:
    free = [bench_planner.smooth_request(rng) for _ in range(count)]
    with_obstacles = []
    for request in free:
        points = [(p[0], p[1]) for p in request.waypoints]
        obstacles = bench_obstacles.scattered(rng, points, 20)
        with_obstacles.append(replace(
            request, margin=bench_obstacles.MARGIN,
            obstacles=tuple(tuple((x, y, 0.0) for x, y in o.vertices) for o in obstacles)))
    tight = [tight_request(rng) for _ in range(count)]
    spatial = []
    for _ in range(count):
        points = bench_3d.waypoints(rng)
        spatial.append(PlanRequest(
            (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), tuple(points), MIN_RADIUS,
            margin=bench_3d.MARGIN, dimensions=3,
            obstacles=tuple(bench_3d.polyhedra(rng, points, POLYHEDRA_3D))))
    return {"free": free, "obstacles": with_obstacles, "tight": tight, "3d": spatial}


def shortest_word(a: Pose2D, b: Pose2D, k: float):
    """The pieces (curvature, length) of the shortest Dubins word from a to b at curvature k."""
    dx, dy = b.x - a.x, b.y - a.y
    theta = math.atan2(dy, dx)
    words = dubins_words((a.heading - theta) % TAU, (b.heading - theta) % TAU,
                    math.hypot(dx, dy) * k)
    best = None
    for word in WORDS:
        t, p, q = words[word]
        if all(math.isfinite(x) for x in (t, p, q)) and (best is None or t + p + q < best[0]):
            best = (t + p + q, word, (t, p, q))
    _, word, lengths = best
    turn = {"L": k, "R": -k, "S": 0.0}
    return [(turn[c], x / k) for c, x in zip(word, lengths, strict=True) if x > 1e-12]


def bounded(space, request: PlanRequest, dimensions: int):
    """The space with position bounds: the entry and the waypoints' box grown by 60 mm."""
    from ompl import base as ob

    everything = [request.entry_position, *request.waypoints]
    bounds = ob.RealVectorBounds(dimensions)
    for i in range(dimensions):
        bounds.setLow(i, min(p[i] for p in everything) - 0.06)
        bounds.setHigh(i, max(p[i] for p in everything) + 0.06)
    space.setBounds(bounds)
    return space


def solve_leg(space, valid, start, goals, planner_name: str, seconds: float):
    """(planning time s, solution path or None) of one leg: from state `start` to any of the
    states `goals`, motions checked every RESOLUTION, path length the objective."""
    from ompl import base as ob
    from ompl import geometric as og

    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(valid)
    info = setup.getSpaceInformation()
    info.setStateValidityCheckingResolution(RESOLUTION / space.getMaximumExtent())
    setup.setStartState(start)
    region = ob.GoalStates(info)
    for goal in goals:
        region.addState(goal)
    region.setThreshold(1e-9)
    setup.setGoal(region)
    setup.setPlanner(getattr(og, planner_name)(info))
    setup.setOptimizationObjective(ob.PathLengthOptimizationObjective(info))
    started = time.perf_counter()
    setup.solve(seconds)
    elapsed = time.perf_counter() - started
    return elapsed, setup.getSolutionPath() if setup.haveExactSolutionPath() else None


def ompl_plan(request: PlanRequest, planner_name: str, seconds: float):
    """(ok, planning time s, pieces) of OMPL planning the request leg by leg."""
    from ompl import base as ob

    space = bounded(ob.DubinsStateSpace(request.min_radius), request, 2)
    hulls = [Polygon(tuple((v[0], v[1]) for v in o)) for o in request.obstacles]

    def valid(state) -> bool:
        p = (state.getX(), state.getY())
        return all(point_distance(h, p) >= request.margin for h in hulls)

    def state(x, y, yaw):
        out = space.allocState()
        out.setXY(x, y)
        out.setYaw(yaw)
        return out

    (x, y, _), (dx, dy, _) = request.entry_position, request.entry_direction
    pose = Pose2D(x, y, math.atan2(dy, dx))
    pieces, total = [], 0.0
    for waypoint in request.waypoints:
        goals = [state(waypoint[0], waypoint[1], -math.pi + i * TAU / GOAL_HEADINGS)
                 for i in range(GOAL_HEADINGS)]
        elapsed, path = solve_leg(space, valid, state(pose.x, pose.y, pose.heading), goals,
                                  planner_name, seconds)
        total += elapsed
        if path is None:
            return False, total, pieces
        states = [path.getState(i) for i in range(path.getStateCount())]
        poses = [Pose2D(s.getX(), s.getY(), s.getYaw()) for s in states]
        for a, b in zip(poses, poses[1:], strict=False):
            pieces += shortest_word(a, b, 1.0 / request.min_radius)
        pose = poses[-1]
    return True, total, pieces


def ompl_plan_3d(request: PlanRequest, planner_name: str, seconds: float):
    """(ok, planning time s, length m) of OMPL planning a 3D request leg by leg in its Vana
    space (Dubins airplane: curvature bounded by 1/min_radius, pitch by VANA_PITCH), the goal
    each waypoint at any of GOAL_YAWS x GOAL_PITCHES directions."""
    from ompl import base as ob

    space = bounded(ob.VanaStateSpace(request.min_radius, VANA_PITCH), request, 3)
    hulls = [polyhedron_hull(vertices) for vertices in request.obstacles]

    def valid(state) -> bool:
        p = (state[0], state[1], state[2])
        return all(point_distance_3d(h, p) >= request.margin for h in hulls)

    def state(position, yaw, pitch):
        out = space.allocState()
        out[0], out[1], out[2] = position
        out.setYaw(yaw)
        out.setPitch(pitch)
        return out

    dx, dy, dz = request.entry_direction
    pose = (request.entry_position, math.atan2(dy, dx), math.asin(dz / math.hypot(dx, dy, dz)))
    length, total = 0.0, 0.0
    for waypoint in request.waypoints:
        goals = [state(waypoint, -math.pi + i * TAU / GOAL_YAWS,
                       -VANA_PITCH + (j + 0.5) * 2.0 * VANA_PITCH / GOAL_PITCHES)
                 for i in range(GOAL_YAWS) for j in range(GOAL_PITCHES)]
        elapsed, path = solve_leg(space, valid, state(*pose), goals, planner_name, seconds)
        total += elapsed
        if path is None:
            return False, total, length
        length += path.length()
        last = path.getState(path.getStateCount() - 1)
        pose = ((last[0], last[1], last[2]), last.getYaw(), last.getPitch())
    return True, total, length


def dubins_tour_length(request: PlanRequest) -> float:
    """Shortest Dubins tour through the waypoints (dynamic programming over headings)."""
    k = 1.0 / request.min_radius
    grid = np.arange(TOUR_HEADINGS) * (TAU / TOUR_HEADINGS)
    (x, y, _), (dx, dy, _) = request.entry_position, request.entry_direction
    points = [(x, y)] + [(p[0], p[1]) for p in request.waypoints]
    value = None
    for i in range(1, len(points)):
        a_headings = np.array([math.atan2(dy, dx)]) if i == 1 else grid
        ax, ay = points[i - 1]
        bx, by = points[i]
        theta = math.atan2(by - ay, bx - ax)
        words = dubins_words((a_headings[:, None] - theta) % TAU, (grid[None, :] - theta) % TAU,
                        math.hypot(bx - ax, by - ay) * k)
        lengths = np.nanmin(np.stack([t + p + q for t, p, q in words.values()]), axis=0) / k
        value = lengths[0] if value is None else np.min(value[:, None] + lengths, axis=0)
    return float(np.min(value))


def metrics(pieces, model) -> tuple[float, int, float]:
    return (sum(length for _, length in pieces), curvature_changes([k for k, _ in pieces]),
            Objective(model).work(pieces))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", type=int, default=10, help="scenarios per family")
    parser.add_argument("--seconds", type=float, default=1.0, help="OMPL planning time per leg")
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args(argv)
    try:
        from ompl import util as ou
    except ImportError:
        print("bench_ompl: needs OMPL: pip install -r bench/requirements-ompl.txt",
              file=sys.stderr)
        return 2
    ou.setLogLevel(ou.LOG_NONE)
    model = load_calibration(default_calibration_path())
    started = time.perf_counter()
    table = []
    for family, requests in families(random.Random(args.seed), args.scenarios).items():
        tours = [dubins_tour_length(r) for r in requests] if family == "free" else None
        for method in ("lookahead", "optimal", "RRTstar", "BITstar"):
            if family == "3d" and method == "BITstar":
                table.append({"family": family, "method": method, "success": "n/a"})
                continue  # OMPL's BIT* samples informed sets, which it has no sampler for here
            runs = []
            for request in requests:
                if method in ("lookahead", "optimal"):
                    t0 = time.perf_counter()
                    plan = plan_request(replace(request, mode=method), model)
                    elapsed = time.perf_counter() - t0
                    pieces = [(s.curvature, s.length) for s in plan.segments]
                    runs.append((plan.ok, elapsed, metrics(pieces, model)))
                elif family == "3d":
                    good, elapsed, length = ompl_plan_3d(request, method, args.seconds)
                    runs.append((good, elapsed, (length, math.nan, math.nan)))
                else:
                    good, elapsed, pieces = ompl_plan(request, method, args.seconds)
                    runs.append((good, elapsed, metrics(pieces, model)))
            ok = [(t, m, i) for i, (good, t, m) in enumerate(runs) if good]
            row = {
                "family": family, "method": method,
                "success": f"{len(ok)}/{len(requests)}",
                "time": statistics.median(t for _, t, _ in runs),
                "length": statistics.median(m[0] for _, m, _ in ok) if ok else math.nan,
                "changes": statistics.median(m[1] for _, m, _ in ok) if ok else math.nan,
                "work": statistics.median(m[2] for _, m, _ in ok) if ok else math.nan,
                "tour": (statistics.median(m[0] / tours[i] for _, m, i in ok)
                         if tours and ok else None),
            }
            table.append(row)
            print(f"  {family:9s} {method:9s} done", file=sys.stderr, flush=True)
    print(f"Look-ahead and optimal (search.planner.plan_request) against OMPL's RRT* and "
          f"BIT* (Dubins state space in 2D, Vana in 3D, min_radius {MIN_RADIUS} m, "
          f"{args.seconds:g} s per leg, leg by leg, {GOAL_HEADINGS} goal headings in 2D, "
          f"{GOAL_YAWS * GOAL_PITCHES} directions in 3D), {args.scenarios} scenarios per family, "
          f"seed {args.seed}. Medians over the scenarios (length, changes, work over successful "
          "ones); 'length / tour' is against the Dubins touring reference (free family).\n")
    print("| family | method | success | median time (s) | length (mm) | curvature changes "
          "| work (J) | length / tour |")
    print("|---|---|---|---|---|---|---|---|")
    for row in table:
        if row["success"] == "n/a":
            print(f"| {row['family']} | {row['method']} | n/a | - | - | - | - | - |")
            continue
        tour = f"{row['tour']:.2f}" if row["tour"] is not None else "-"
        cells = [f"{row['length'] * 1e3:.1f}", f"{row['changes']:g}", f"{row['work']:.4f}"]
        cells = [c if "nan" not in c else "-" for c in cells]
        print(f"| {row['family']} | {row['method']} | {row['success']} | {row['time']:.4f} | "
              f"{' | '.join(cells)} | {tour} |")
    print()
    for family in ("free", "obstacles", "tight"):
        rows = {r["method"]: r for r in table if r["family"] == family}
        print(f"{family}: BIT* median time / look-ahead's = "
              f"{rows['BITstar']['time'] / rows['lookahead']['time']:.0f}, / optimal's = "
              f"{rows['BITstar']['time'] / rows['optimal']['time']:.0f}")
    rows = {r["method"]: r for r in table if r["family"] == "3d"}
    print(f"3d: RRT* median time / look-ahead's = "
          f"{rows['RRTstar']['time'] / rows['lookahead']['time']:.0f}, / optimal's = "
          f"{rows['RRTstar']['time'] / rows['optimal']['time']:.0f}")
    print(f"\nPython {sys.version.split()[0]}; measured in {time.perf_counter() - started:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
