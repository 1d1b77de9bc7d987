"""What the Foxglove bridge's scene costs, beside the RViz markers of the same plan (on demand,
not by pytest):

    source scripts/env.sh && python bench/bench_foxglove.py [--seed 20261216]

The bridge builds the scene (live.scene.Scene.plan_update, then the SDK encodes it to protobuf
as it logs it) on its ROS callback thread, once per plan; the tip's entity (tip_update) at
most tip_rate (20) times a second. Timed on bench_speed's 1.6 m looping zigzag (the longest
plan drawn: MOST_POSES points) alone and with 100 polyhedra of 8 vertices and a 1 mm margin,
each against ros.views.markers_cdr on the same plan and obstacles in the same run (the markers
draw no margin). Medians of 5; the first build of new obstacles (their hulls, cached after)
noted apart. Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's sources

import bench_detours  # noqa: E402  (this script's directory is on sys.path)
from bench_speed import PATH_STEP, obstacle_msgs, row, timed, zigzag_plan  # noqa: E402
from std_msgs.msg import Header  # noqa: E402

from needle_planner.live.drawing import clear_hull_cache  # noqa: E402
from needle_planner.live.scene import Scene  # noqa: E402
from needle_planner.model.plan import PlanRequest  # noqa: E402
from needle_planner.ros.convert import obstacle_vertices  # noqa: E402
from needle_planner.ros.views import markers_cdr  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=bench_detours.SEED)
    args = parser.parse_args(argv)
    median = statistics.median
    plan = zigzag_plan()
    header = Header(frame_id="world")
    solids = obstacle_msgs(random.Random(args.seed))
    rows = ["| what | ms | baseline (ms) | ratio | target | notes |",
            "|---|---|---|---|---|---|"]
    for label, obstacles in (("1.6 m looping zigzag", []),
                             ("the same with 100 polyhedra of 8 vertices, 1 mm margin", solids)):
        request = PlanRequest((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (), 0.03, 0.001,
                              obstacle_vertices(obstacles), 3)
        scene = Scene()
        scene.set_plan(1, 0, plan, request, "world")
        clear_hull_cache()
        first = timed(lambda s=scene: s.plan_update(0).encode())[0]
        build = median(timed(lambda s=scene: s.plan_update(0).encode())[0] for _ in range(5))
        markers = median(timed(lambda o=obstacles: markers_cdr(plan, header, [], o, PATH_STEP))[0]
                         for _ in range(5))
        scene.set_depth(0.8)
        tip = median(timed(lambda s=scene: s.tip_update(0).encode())[0] for _ in range(5))
        rows.append(row(f"{label}: scene, built and encoded", build, "markers_cdr", markers,
                        "once per plan, off the answer path",
                        f"{first * 1e3:.1f} ms the first time (new hulls); the tip's entity "
                        f"{tip * 1e3:.3f} ms (at most 20 a second)"))
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
