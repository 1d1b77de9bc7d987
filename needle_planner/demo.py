"""needle-demo: the planner node and a console stand-in as two processes over DDS.

Starts the planner, publishes a bundled scenario's waypoints from a second process as the
surgical console would, prints the plan it receives and writes the plot.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from pathlib import Path

from needle_planner.force_model import default_calibration_path

CONFIG = default_calibration_path().parent


def _tool(name: str, module: str) -> list[str]:
    """The installed executable next to this one, else the module from the source tree."""
    installed = Path(sys.argv[0]).resolve().parent / name
    if installed.is_file() and os.access(installed, os.X_OK):
        return [str(installed)]
    return [sys.executable, "-m", module]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="needle-demo", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "scenario", nargs="?", default=str(CONFIG / "scenarios" / "both_ways.yaml")
    )
    parser.add_argument("--plot", default="out/demo_plan.png", help="PNG file for the plan")
    args = parser.parse_args(argv)
    env = dict(os.environ)
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(CONFIG / "fastdds_loopback.xml"))
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    Path(args.plot).parent.mkdir(parents=True, exist_ok=True)

    params = ["--ros-args", "--params-file", str(CONFIG / "planner.yaml")]
    print(f"starting the planner node (DDS profile {env['FASTRTPS_DEFAULT_PROFILES_FILE']})")
    planner = subprocess.Popen(
        _tool("planner", "needle_planner.planner_node") + params, env=env
    )
    try:
        console = subprocess.run(
            _tool("needle-console", "needle_planner.console")
            + [args.scenario, "--plot", args.plot],
            env=env,
            check=False,
        )
    finally:
        planner.send_signal(signal.SIGINT)
        try:
            planner.wait(timeout=10)
        except subprocess.TimeoutExpired:
            planner.kill()
    print("demo finished" if console.returncode == 0 else f"demo failed ({console.returncode})")
    return console.returncode


if __name__ == "__main__":
    sys.exit(main())
