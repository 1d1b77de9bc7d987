"""The answer path across two hosts against one host (run on demand as root, not by pytest):

    source scripts/env.sh && python bench/bench_two_hosts.py [--requests 30]

bench_answer's measurement (waypoints published -> plan received, beside the planner's own time
and a bare DDS round trip), twice in one run: on one host over loopback (the bundled profile),
and across two "hosts", network namespaces joined by a veth pair (test/netns.py), the planner
and the echo node on one, the console on the other, each with its profile from a hosts file
(needle_planner.ros.deployment). The ratio column is each figure over the same row on one host.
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


def run(requests: int, domain: int, prefix=(), extra=(), env=None) -> dict:
    result = subprocess.run([*prefix, sys.executable, str(ANSWER), "--requests", str(requests),
                             "--domain", str(domain), "--json", *extra],
                            capture_output=True, text=True, timeout=600, env=env, check=False)
    if result.returncode != 0:
        raise RuntimeError(f"bench_answer failed:\n{result.stdout}\n{result.stderr}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=30, help="per family")
    parser.add_argument("--domain", type=int, default=59, help="ROS_DOMAIN_ID to use")
    args = parser.parse_args(argv)
    local = run(args.requests, args.domain)
    try:
        with netns.two_hosts() as (names, _), tempfile.TemporaryDirectory() as folder:
            hosts = (Host("workstation", netns.ADDRESSES["workstation"], ("planner",)),
                     Host("robot", netns.ADDRESSES["robot"], ("console",)))
            profiles = {}
            for host in hosts:
                profiles[host.name] = Path(folder) / f"{host.name}.xml"
                profiles[host.name].write_text(profile_xml(hosts, host.name))
            env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(profiles["robot"]))
            across = run(args.requests, args.domain, ("ip", "netns", "exec", names["robot"]),
                         ("--planner-netns", names["workstation"], "--planner-profile",
                          str(profiles["workstation"])), env)
    except netns.NoNamespaces as reason:
        print(f"bench_two_hosts: {reason}", file=sys.stderr)
        return 2
    print(f"waypoints -> plan, {args.requests} requests per family (ms); ratio: across two "
          "hosts over the same figure on one host, same run\n")
    print("| what | one host: median | two hosts: median | ratio | two hosts: p90 | "
          "over the planner's own: one host | over the planner's own: two hosts |")
    print("|---|---|---|---|---|---|---|")
    rows = [("bare DDS round trip", [local["trip"]], None, [across["trip"]], None)]
    for (name, times, own), (_, far, far_own) in zip(local["rows"][1:], across["rows"][1:],
                                                     strict=True):
        rows.append((name, times, own, far, far_own))
    for name, times, own, far, far_own in rows:
        near, away = statistics.median(times), statistics.median(far)
        p90 = sorted(far)[min(len(far) - 1, math.ceil(0.9 * len(far)) - 1)]
        over = [(statistics.median(t) - statistics.median(o)) * 1e3 if o else math.nan
                for t, o in ((times, own), (far, far_own))]
        print(f"| {name} | {near * 1e3:.2f} | {away * 1e3:.2f} | {away / near:.2f} | "
              f"{p90 * 1e3:.2f} | {over[0]:.2f} | {over[1]:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
