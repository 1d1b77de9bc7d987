"""Planning-time benchmark of the 3D planner among convex polyhedra (run on demand, not by pytest):

    source scripts/env.sh && python bench/bench_3d.py [--scenarios 20] [--repeats 5]

Random but reasonable 10-waypoint 3D scenarios (fixed seed): the entry at the origin pointing
along +x, waypoints at the ends of a random chain of segments, each after a random twist (any
angle) with |k| <= 0.8 / min_radius and 8-20 mm long, min_radius 0.03 m, margin 1 mm, the
bundled calibration. Obstacles: N polyhedra, each the hull of 4-8 random points in a cube of
2-5 mm a side, scattered in the waypoints' bounding box grown by 10 mm, each >= 3 mm from the
entry and every waypoint, the first N of one list per scenario.

Every scenario is planned in-process with search.planner.plan_request (which verifies
the plan in 3D, clearance included, before it returns), once as a warm-up, then timed `repeats`
times; its time is the median. Baseline measured in the same run: the same scenarios without
obstacles; ratios are medians over that baseline's median.

A second table compares twists and work on coplanar runs (waypoints on one planar chain tilted
from the entry's plane) against the seed's aim, each exit at the next waypoint's projection; a
third, mode: optimal against the look-ahead at N = 0 and 20 (bench_planner's table).
"""

from __future__ import annotations

import argparse
import math
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's sources

import bench_planner  # noqa: E402  (this script's directory is on sys.path)

from needle_planner.collision.polyhedron import point_distance_3d, polyhedron_hull  # noqa: E402
from needle_planner.geometry.frames import Frame, entry_frame  # noqa: E402
from needle_planner.model.bounds import curvature_bounds  # noqa: E402
from needle_planner.model.config_files import default_calibration_path  # noqa: E402
from needle_planner.model.force_model import load_calibration  # noqa: E402
from needle_planner.model.plan import PlanRequest  # noqa: E402
from needle_planner.search import spatial  # noqa: E402
from needle_planner.search.planner import plan_request  # noqa: E402
from needle_planner.verify import verify_plan  # noqa: E402

COUNTS = (0, 5, 20, 50)
TARGET = (20, 0.050)  # median planning time target at N = 20 (s)
WAYPOINTS = 10
STEP_RANGE = (0.008, 0.020)  # m
MIN_RADIUS = 0.03  # m
MARGIN = 0.001  # m
SMOOTH_BEND = 0.8
CUBE_RANGE = (0.002, 0.005)  # m
HULL_POINTS = (4, 8)
KEEP_OFF = 0.003  # m
GROW = 0.010  # m
SEED = 20261213
COPLANAR_WAYPOINTS, COPLANAR_BEND, COPLANAR_STEPS = 8, 0.6, (0.010, 0.020)


def waypoints(rng: random.Random) -> list[tuple[float, float, float]]:
    frame, points = Frame.of((0.0, 0.0, 0.0), entry_frame((1.0, 0.0, 0.0))), []
    for _ in range(WAYPOINTS):
        curvature = rng.uniform(-SMOOTH_BEND, SMOOTH_BEND) / MIN_RADIUS
        frame = frame.twisted(rng.uniform(-math.pi, math.pi)).advance(
            curvature, rng.uniform(*STEP_RANGE))
        points.append(frame.position)
    return points


def polyhedra(rng: random.Random, points, count: int) -> list[tuple]:
    path = [(0.0, 0.0, 0.0), *points]
    low = [min(p[i] for p in path) - GROW for i in range(3)]
    high = [max(p[i] for p in path) + GROW for i in range(3)]
    found = []
    while len(found) < count:
        centre = [rng.uniform(low[i], high[i]) for i in range(3)]
        side = rng.uniform(*CUBE_RANGE)
        vertices = [tuple(c + rng.uniform(-side / 2, side / 2) for c in centre)
                    for _ in range(rng.randint(*HULL_POINTS))]
        try:
            hull = polyhedron_hull(vertices)
        except ValueError:
            continue
        if all(point_distance_3d(hull, p) >= KEEP_OFF for p in path):
            found.append(tuple(vertices))
    return found


def coplanar_request(rng: random.Random) -> PlanRequest:
    """8 waypoints on a planar arc chain (|k| <= 0.6 / min_radius, 10-20 mm steps) whose plane
    is tilted from the entry's by up to about 40 degrees, starting 30-50 mm ahead."""
    frame = Frame.of(
        (rng.uniform(0.03, 0.05), rng.uniform(-0.005, 0.005), rng.uniform(-0.005, 0.005)),
        entry_frame((1.0, rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2))),
    ).twisted(rng.uniform(-0.7, 0.7))
    points = [frame.position]
    for _ in range(COPLANAR_WAYPOINTS - 1):
        frame = frame.advance(rng.uniform(-COPLANAR_BEND, COPLANAR_BEND) / MIN_RADIUS,
                              rng.uniform(*COPLANAR_STEPS))
        points.append(frame.position)
    return PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), tuple(points), MIN_RADIUS,
                       dimensions=3)


def print_coplanar(rng: random.Random, model, count: int) -> None:
    """Twists and work on coplanar runs: the planner against the seed's aim (each exit at the
    next waypoint's projection), which is the planner with plane_keeping_aim switched off."""
    requests = [coplanar_request(rng) for _ in range(count)]
    keeping = spatial.plane_keeping_aim
    results = {}
    for name, aim in (("planner", keeping), ("seed's aim", lambda *args: None)):
        spatial.plane_keeping_aim = aim
        results[name] = [plan_request(r, model) for r in requests]
    spatial.plane_keeping_aim = keeping
    print(f"\nCoplanar runs: {count} scenarios, {COPLANAR_WAYPOINTS} waypoints on one planar arc "
          f"chain (|k| <= {COPLANAR_BEND:g}/min_radius, steps {COPLANAR_STEPS[0] * 1e3:g}-"
          f"{COPLANAR_STEPS[1] * 1e3:g} mm) tilted from the entry's plane, no obstacles.\n")
    print("| aim | plans ok | twists median / mean | work median (J) | length median (mm) |")
    print("|---|---|---|---|---|")
    for name, plans in results.items():
        ok = [p for p in plans if p.ok]
        twists = [p.metrics.twists for p in ok]
        print(f"| {name} | {len(ok)}/{count} | {statistics.median(twists):g} / "
              f"{statistics.fmean(twists):.2f} | "
              f"{statistics.median(p.metrics.work for p in ok):.4f} | "
              f"{statistics.median(p.metrics.length for p in ok) * 1e3:.1f} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args(argv)
    model = load_calibration(default_calibration_path())
    rng = random.Random(args.seed)
    bases = []
    for _ in range(args.scenarios):
        points = waypoints(rng)
        bases.append((points, polyhedra(rng, points, max(COUNTS))))
    started = time.perf_counter()
    table = {}
    for n in COUNTS:
        times, ok, unverified, twists, lengths, clearances, loops = [], 0, 0, [], [], [], 0
        failures = []
        for points, obstacles in bases:
            request = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), tuple(points), MIN_RADIUS,
                                  MARGIN, tuple(obstacles[:n]), dimensions=3)
            plan = plan_request(request, model)
            runs = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                plan_request(request, model)
                runs.append(time.perf_counter() - t0)
            times.append(statistics.median(runs))
            if not plan.ok:
                failures.append(plan.reason)
                continue
            ok += 1
            unverified += bool(verify_plan(plan.segments, request,
                                           curvature_bounds(request, model)))
            twists.append(plan.metrics.twists)
            lengths.append(plan.metrics.length)
            loops += any(abs(s.curvature * s.length) > math.pi for s in plan.segments)
            if plan.metrics.min_clearance is not None:
                clearances.append(plan.metrics.min_clearance)
        table[n] = (times, ok, unverified, twists, lengths, clearances, loops, failures)
    base = statistics.median(table[0][0])
    print(f"3D planning time of plan_request among N convex polyhedra, in-process: "
          f"{args.scenarios} scenarios, {WAYPOINTS} waypoints on a random twisted arc chain "
          f"(|k| <= {SMOOTH_BEND:g}/min_radius, steps {STEP_RANGE[0] * 1e3:g}-"
          f"{STEP_RANGE[1] * 1e3:g} mm), min_radius {MIN_RADIUS} m, margin {MARGIN * 1e3:g} mm, "
          f"seed {args.seed}; per scenario the median of {args.repeats} timed runs after a "
          "warm-up. Baseline: N = 0, same scenarios, same run.\n")
    print("| N polyhedra | " + " | ".join(str(n) for n in COUNTS) + " |")
    print("|---" * (len(COUNTS) + 1) + "|")

    def row(label, cell):
        print(f"| {label} | " + " | ".join(cell(table[n]) for n in COUNTS) + " |")

    row("success rate", lambda r: f"{r[1]}/{args.scenarios}")
    row("planning time median (ms)", lambda r: f"{statistics.median(r[0]) * 1e3:.2f}")
    row("planning time max (ms)", lambda r: f"{max(r[0]) * 1e3:.2f}")
    row("median time / baseline median", lambda r: f"{statistics.median(r[0]) / base:.1f}")
    row("median twists", lambda r: f"{statistics.median(r[3]):g}" if r[3] else "n/a")
    row("median length (mm)", lambda r: f"{statistics.median(r[4]) * 1e3:.1f}" if r[4] else "n/a")
    row("plans with a loop (arc > 180 deg)", lambda r: f"{r[6]}/{r[1]}")
    row("least clearance (mm)", lambda r: f"{min(r[5]) * 1e3:.3f}" if r[5] else "n/a")
    row("ok plans failing verify_plan", lambda r: f"{r[2]}/{r[1]}")
    n, target = TARGET
    median = statistics.median(table[n][0])
    print(f"\nTarget: median <= {target * 1e3:g} ms at N = {n}: "
          f"{'met' if median <= target else 'not met'} ({median * 1e3:.2f} ms)")
    print_coplanar(rng, model, args.scenarios)
    bench_planner.print_modes({
        f"N = {n}": [PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), tuple(points), MIN_RADIUS,
                                 MARGIN, tuple(obstacles[:n]), dimensions=3)
                     for points, obstacles in bases]
        for n in (0, 20)}, model)
    print()
    print(f"Python {sys.version.split()[0]}; measured in {time.perf_counter() - started:.0f} s")
    for n in COUNTS:
        for reason in table[n][7]:
            print(f"not planned (N = {n}): {reason}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
