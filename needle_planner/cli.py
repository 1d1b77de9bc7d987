"""needle-plan: plan scenario files offline, print a table or JSON lines, optionally plot.

Exit status: 0 when every scenario planned, 1 when any was invalid or infeasible, 2 on usage
errors.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from needle_planner.force_model import CalibrationError, default_calibration_path, load_calibration
from needle_planner.plan import (
    STATUS_INVALID_INPUT,
    InputError,
    Plan,
    PlanRequest,
    failed,
    plan_to_dict,
)
from needle_planner.planner import plan_request
from needle_planner.report import plan_table
from needle_planner.scenario import MODES, load_scenario


def plan_scenario_file(
    path: str, mode: str | None = None, calibration: Path | None = None
) -> tuple[PlanRequest | None, Plan]:
    """Load, plan and verify one scenario file; bad input becomes an invalid_input plan."""
    try:
        scenario = load_scenario(path)
    except InputError as error:
        return None, failed(STATUS_INVALID_INPUT, str(error))
    request = scenario.request if mode is None else replace(scenario.request, mode=mode)
    try:
        model = load_calibration(calibration or scenario.calibration or default_calibration_path())
    except CalibrationError as error:
        return request, failed(STATUS_INVALID_INPUT, f"calibration: {error}")
    return request, plan_request(request, model, scenario.weights)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="needle-plan", description="Plan ribbon needle paths through scenario files."
    )
    parser.add_argument("scenarios", nargs="+", help="scenario YAML files")
    parser.add_argument("--json", action="store_true", help="one JSON object per scenario per line")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the plans to a PNG file")
    parser.add_argument("--mode", choices=MODES, help="override the scenarios' planning mode")
    parser.add_argument("--calibration", type=Path, help="calibration YAML (default: bundled)")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.plot and not args.plot.lower().endswith(".png"):
        print("needle-plan: --plot needs a .png file name", file=sys.stderr)
        return 2
    results = []
    for path in args.scenarios:
        request, plan = plan_scenario_file(path, args.mode, args.calibration)
        results.append((path, request, plan))
        if args.json:
            print(json.dumps({"scenario": path, **plan_to_dict(plan)}), flush=True)
        else:
            print(plan_table(plan, f"{path}: {plan.status}"), flush=True)
    if args.plot:
        drawable = [(p, r, plan) for p, r, plan in results if r is not None]
        if drawable:
            from needle_planner.plot import plot_plans

            plot_plans(drawable, args.plot)
            if not args.json:
                print(f"plot written to {args.plot}")
    return 0 if all(plan.ok for _, _, plan in results) else 1


if __name__ == "__main__":
    sys.exit(main())
