"""The answer and command paths across two hosts against one host (run on demand as root, not
by pytest):

    source scripts/env.sh && python bench/bench_two_hosts.py [--requests 30] [--plans 30]

Each measurement twice in one run: on one host over loopback (the bundled profile), and across
two "hosts", network namespaces joined by a veth pair (test/netns.py), each process with its
host's profile from a hosts file (needle_planner.ros.deployment):

  bench_answer   waypoints published -> plan received, beside the planner's own time and a bare
                 DDS round trip: the planner and the echo node on one host, the console on the
                 other.
  bench_command  as a lab runs it: the planner and the operator on the workstation, the driver
                 (its simulated actuator in its process) on the robot's computer; waypoints ->
                 plan (on the workstation) and plan -> the driver's first command of it
                 (across the pair).

The ratio columns are each figure over the same row's on one host, in the same run: medians,
and worst cases (the maximum).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # this checkout's sources
sys.path.insert(0, str(REPO / "test"))  # netns

import netns  # noqa: E402

from needle_planner.ros.deployment import Host, profile_xml  # noqa: E402

ANSWER = REPO / "bench" / "bench_answer.py"
COMMAND = REPO / "bench" / "bench_command.py"


def run(script: Path, args, prefix=(), env=None) -> dict:
    result = subprocess.run([*prefix, sys.executable, str(script), "--json", *map(str, args)],
                            capture_output=True, text=True, timeout=600, env=env, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"{script.name} failed:\n{result.stdout}\n{result.stderr}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def row(name: str, near: list[float], far: list[float]) -> str:
    """A table row: medians, their ratio, worst cases, their ratio, the two-host p90 (ms)."""
    p90 = sorted(far)[min(len(far) - 1, math.ceil(0.9 * len(far)) - 1)]
    a, b = statistics.median(near), statistics.median(far)
    return (f"| {name} | {a * 1e3:.2f} | {b * 1e3:.2f} | {b / a:.2f} | {max(near) * 1e3:.2f} | "
            f"{max(far) * 1e3:.2f} | {max(far) / max(near):.2f} | {p90 * 1e3:.2f} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=30, help="per family (bench_answer)")
    parser.add_argument("--plans", type=int, default=30, help="plans (bench_command)")
    parser.add_argument("--domain", type=int, default=59, help="ROS_DOMAIN_ID to use")
    args = parser.parse_args(argv)
    answer_args = ("--requests", args.requests, "--domain", args.domain)
    command_args = ("--plans", args.plans, "--domain", args.domain)
    local = run(ANSWER, answer_args)
    local_command = run(COMMAND, command_args)
    try:
        with netns.two_hosts() as (names, _), tempfile.TemporaryDirectory() as folder:
            profiles = {}

            def write(hosts) -> None:
                for host in hosts:
                    profiles[host.name] = Path(folder) / f"{host.name}.xml"
                    profiles[host.name].write_text(profile_xml(hosts, host.name))

            def env(host: str) -> dict:
                return dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(profiles[host]))

            def on(host: str) -> tuple[str, ...]:
                return ("ip", "netns", "exec", names[host])

            write((Host("workstation", netns.ADDRESSES["workstation"], ("planner",)),
                   Host("robot", netns.ADDRESSES["robot"], ("console",))))
            across = run(ANSWER, (*answer_args, "--planner-netns", names["workstation"],
                                  "--planner-profile", profiles["workstation"]),
                         on("robot"), env("robot"))
            write((Host("workstation", netns.ADDRESSES["workstation"],
                        ("planner", "demo_operator")),
                   Host("robot", netns.ADDRESSES["robot"], ("driver",))))
            across_command = run(COMMAND, (*command_args, "--driver-netns", names["robot"],
                                           "--driver-profile", profiles["robot"]),
                                 on("workstation"), env("workstation"))
    except netns.NoNamespaces as reason:
        print(f"bench_two_hosts: {reason}", file=sys.stderr)
        return 2
    header = ("| what | one host: median | two hosts: median | ratio | one host: worst | "
              "two hosts: worst | ratio | two hosts: p90 |\n|---|---|---|---|---|---|---|---|")
    print(f"waypoints -> plan, {args.requests} requests per family (ms), the console on the "
          "other host; ratio: across two hosts over the same figure on one host, same run\n")
    print(header)
    for (name, times, _), (_, far, _) in zip(local["rows"], across["rows"], strict=True):
        print(row(name, times, far))  # the first: the bare DDS round trip
    print(f"\nthe lab's layout, {args.plans} plans of the gentle scenario (ms): the planner and "
          "the operator on the workstation, the driver on the robot's computer\n")
    print(header)
    for name in ("waypoints -> plan", "plan -> first command"):
        print(row(name, local_command[name], across_command[name]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
