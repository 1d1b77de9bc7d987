"""needle-report: one page (PNG) of what a recorded session did.

    needle-report SESSION [-o REPORT.png]

From a recording (a bag directory or an MCAP file: needle-record's, or any rosbag2 recording
with the suite's topics): the
planned and re-planned paths with the take-over points and, where the recording has
`tip_pose`, the executed tip path; tendon force and twist against insertion depth, commanded
(tendon_command) and measured (driver_status); the driven plan's clearance from the obstacles
along its depth, against the margin; the driver's states and faults over time; and what made
the session: the software version and the calibration every plan names. Exit status: 0
written, 2 a recording that cannot be read (named, with what is wrong) or an output that
cannot be written.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from needle_planner.collision.shape import shapes_of  # noqa: E402
from needle_planner.geometry.segments import sample_plan  # noqa: E402
from needle_planner.io.recording import RecordingError, read_recording  # noqa: E402
from needle_planner.model.driver_state import DriverState  # noqa: E402
from needle_planner.model.plan import InputError  # noqa: E402
from needle_planner.model.yaml_files import shortened  # noqa: E402
from needle_planner.ros.convert import (  # noqa: E402
    plan_from_msg,
    plan_msg_prefix,
    request_from_plan_msg,
)
from needle_planner.ros.topics import DRIVER_STATUS, PLAN, TENDON_COMMAND, message_class  # noqa: E402,E501
from needle_planner.tools.plot import plot_plans, take_over_point  # noqa: E402

TIP_POSE = "tip_pose"  # where a recording has it
# The type each topic the report reads must have (a recording by another tool may differ).
TYPES = {PLAN.name: PLAN.type_name, TENDON_COMMAND.name: TENDON_COMMAND.type_name,
         DRIVER_STATUS.name: DRIVER_STATUS.type_name, TIP_POSE: "geometry_msgs/msg/PoseStamped"}
MOST_SEGMENTS = 1000  # a recorded plan with more (a forged one) is left out, said so
MOST_POINTS = 5000  # points of one series drawn (evenly thinned beyond)
CLEARANCE_POINTS = 1000  # depths the clearance is measured at along the driven plan
STEP = 0.0005  # m between the samples of a drawn plan


@dataclass
class Session:
    """What a recording holds, decoded for the report."""

    plans: list = field(default_factory=list)  # (plan id, Plan, PlanRequest, continues id)
    commands: list = field(default_factory=list)  # (t s, depth m, force N, twist rad)
    # (t s, state, depth m, force N, twist rad, fault, plan id)
    statuses: list = field(default_factory=list)
    tip: list = field(default_factory=list)  # (x, y, z) m
    software: set = field(default_factory=set)
    notes: list = field(default_factory=list)


def read_session(path: Path) -> Session:
    """The session's plans, commands, statuses and tip poses; RecordingError when the file
    cannot be read (what read_recording refuses)."""
    problems: list[str] = []
    topics = {PLAN.name, TENDON_COMMAND.name, DRIVER_STATUS.name, TIP_POSE}
    messages = read_recording(path, topics, problems)  # `/plan`, or `plan` in older files
    session = Session(notes=[p for p in problems if "is not in the recording" not in p])
    if not messages:
        raise RecordingError(f"{path}: none of {', '.join(sorted(topics))} is recorded")
    start = messages[0].log_time_ns
    skipped: Counter[str] = Counter()
    for message in messages:
        topic, t = message.topic.lstrip("/"), (message.log_time_ns - start) * 1e-9
        if message.type_name != TYPES[topic]:
            skipped[f"{topic}: type {message.type_name}, not {TYPES[topic]}"] += 1
            continue
        if topic == PLAN.name:
            _add_plan(session, message.data)
            continue
        try:
            decoded = deserialize_message(message.data, message_class(message.type_name))
        except Exception as error:  # rclpy says only that the bytes are not the type's CDR
            skipped[f"{topic}: a message that does not decode ({error})"] += 1
            continue
        if topic == TENDON_COMMAND.name:
            session.commands.append((t, decoded.insertion_depth, decoded.tendon_force,
                                     decoded.twist))
        elif topic == DRIVER_STATUS.name:
            session.statuses.append((t, decoded.state, decoded.measured_depth,
                                     decoded.measured_force, decoded.measured_twist,
                                     decoded.fault, decoded.plan_id))
        else:
            p = decoded.pose.position
            session.tip.append((p.x, p.y, p.z))
    session.notes += [f"{why}: {count} left out" for why, count in skipped.items()]
    return session


def _add_plan(session: Session, data: bytes) -> None:
    try:
        plan_id, segments = plan_msg_prefix(data)
    except ValueError as error:
        session.notes.append(f"a recorded plan could not be read: {error}")
        return
    if segments > MOST_SEGMENTS:
        session.notes.append(f"plan {plan_id}: {segments} segments, over {MOST_SEGMENTS}: "
                             "left out")
        return
    try:
        msg = deserialize_message(data, message_class(PLAN.type_name))
    except Exception as error:  # a prefix that reads, bytes after it that do not
        session.notes.append(f"plan {plan_id}: does not decode ({error}): left out")
        return
    session.software.add(shortened(msg.software_version, 40) or "(no version)")
    plan = plan_from_msg(msg)
    if not plan.ok:
        return
    try:
        request = request_from_plan_msg(msg)
    except InputError as error:
        session.notes.append(f"plan {plan_id}: its request cannot be read: {error}")
        return
    session.plans.append((msg.plan_id, plan, request, msg.continues_plan_id))


def driven_plan(session: Session):
    """(plan id, plan, request, driven) of the last plan the driver executed (driven True),
    else of the latest plan (False); None without a plan."""
    by_id = {plan_id: (plan_id, plan, request) for plan_id, plan, request, _ in session.plans}
    inserted = (DriverState.EXECUTING, DriverState.PAUSED, DriverState.DONE)
    for status in reversed(session.statuses):
        if status[1] in inserted and status[6] in by_id:
            return (*by_id[status[6]], True)
    return (*session.plans[-1][:3], False) if session.plans else None


def _thinned(rows: list) -> np.ndarray:
    array = np.array(rows, dtype=float) if rows else np.zeros((0, 1))
    if len(array) > MOST_POINTS:
        array = array[np.linspace(0, len(array) - 1, MOST_POINTS).astype(int)]
    return array


def clearance_along(plan, request) -> tuple[np.ndarray, np.ndarray]:
    """(depths m, least distance m to any obstacle) along the plan, at CLEARANCE_POINTS
    depths at most."""
    shapes, _ = shapes_of(request)
    samples = sample_plan(plan.segments, STEP, CLEARANCE_POINTS)
    points = np.concatenate([positions for positions, _ in samples])
    starts = np.concatenate([[0.0], np.cumsum([s.length for s in plan.segments])[:-1]])
    # sample_plan spaces each segment's samples evenly along its arc, both ends included.
    depths = np.concatenate([start + np.linspace(0.0, segment.length, len(positions))
                             for start, segment, (positions, _) in
                             zip(starts, plan.segments, samples, strict=True)])
    distances = np.array([min(shape.distance(tuple(p)) for shape in shapes) for p in points])
    return depths, distances


def write_report(session: Session, path: Path, title: str) -> None:
    figure, axes = plt.subplots(3, 2, figsize=(13, 12))
    paths, force, twist, clearance = axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]
    for axis in axes[2, :]:
        axis.remove()
    states = figure.add_subplot(3, 1, 3)

    driven = driven_plan(session)
    for plan_id, plan, _, continues in session.plans:
        xy = np.concatenate([p for p, _ in sample_plan(plan.segments, STEP, MOST_POINTS)])
        bold = driven is not None and driven[3] and plan_id == driven[0]
        paths.plot(xy[:, 0] * 1e3, xy[:, 1] * 1e3, lw=2.5 if bold else 1.0,
                   ls="-" if not continues else "--",
                   label=f"plan {plan_id}" + (f" (continues {continues})" if continues else "")
                   + (", driven" if bold else ""))
        at = take_over_point(plan) if continues else None
        if at is not None:
            paths.plot([at[0] * 1e3], [at[1] * 1e3], "kx", ms=9)
    if session.plans:
        request = session.plans[-1][2]
        waypoints = np.array(request.waypoints)
        paths.plot(waypoints[:, 0] * 1e3, waypoints[:, 1] * 1e3, "o", color="tab:green",
                   markeredgecolor="black", label="waypoints")
    if session.tip:
        tip = _thinned(session.tip)
        paths.plot(tip[:, 0] * 1e3, tip[:, 1] * 1e3, color="black", lw=1.0, label="executed tip")
    paths.plot([], [], "kx", label="take-over")
    paths.set_title("paths (x-y; take-overs marked x)", fontsize=10)
    paths.set_xlabel("x (mm)")
    paths.set_ylabel("y (mm)")
    paths.set_aspect("equal", adjustable="datalim")
    paths.legend(fontsize=7, loc="best")
    paths.grid(True, alpha=0.3)

    commands, statuses = _thinned(session.commands), _thinned(
        [s[:5] for s in session.statuses])
    for axis, column, what, unit, scale in ((force, 2, "tendon force", "N", 1.0),
                                            (twist, 3, "twist", "deg", 180.0 / np.pi)):
        if len(commands) and commands.shape[1] > 1:
            axis.plot(commands[:, 1] * 1e3, commands[:, column] * scale, label="commanded")
        if len(statuses) and statuses.shape[1] > 1:
            axis.plot(statuses[:, 2] * 1e3, statuses[:, column + 1] * scale, ".", ms=3,
                      label="measured")
        axis.set_title(f"{what} against insertion depth", fontsize=10)
        axis.set_xlabel("depth (mm)")
        axis.set_ylabel(f"{what} ({unit})")
        axis.grid(True, alpha=0.3)
        if axis.get_lines():
            axis.legend(fontsize=8)
        else:
            axis.text(0.5, 0.5, "nothing recorded", ha="center", va="center",
                      transform=axis.transAxes)

    if driven is not None and driven[2].obstacles:
        depths, distances = clearance_along(driven[1], driven[2])
        clearance.plot(depths * 1e3, distances * 1e3,
                       label=f"plan {driven[0]}" + ("" if driven[3] else " (never driven)"))
        clearance.axhline(driven[2].margin * 1e3, color="tab:red", ls=":", label="margin")
        clearance.legend(fontsize=8)
    else:
        clearance.text(0.5, 0.5, "no obstacles", ha="center", va="center",
                       transform=clearance.transAxes)
    clearance.set_title("driven plan's clearance from the obstacles", fontsize=10)
    clearance.set_xlabel("depth (mm)")
    clearance.set_ylabel("clearance (mm)")
    clearance.grid(True, alpha=0.3)

    if session.statuses:
        times = [s[0] for s in session.statuses]
        states.step(times, [int(s[1]) for s in session.statuses], where="post")
        faults = [(s[0], s[5]) for s in session.statuses if s[5]]
        for when, reason in dict((r, t) for t, r in reversed(faults)).items():
            states.annotate(when, (reason, DriverState.FAULT), fontsize=8, rotation=10,
                            xytext=(4, -12), textcoords="offset points")
    states.set_yticks([int(s) for s in DriverState], [s.name for s in DriverState])
    states.set_title("driver state over the session (faults named)", fontsize=10)
    states.set_xlabel("time (s)")
    states.grid(True, alpha=0.3)

    calibrations = Counter(f"{shortened(p.calibration_id, 40) or 'none named'} "
                           f"({shortened(p.calibration_source, 80)})"
                           for _, p, _, _ in session.plans)
    identity = (f"software {', '.join(sorted(session.software)) or 'unknown'}; calibration "
                + ("; ".join(calibrations) or "no plan recorded"))
    figure.suptitle(f"{title}\n{identity}", fontsize=10)
    if session.notes:
        figure.text(0.01, 0.005, "; ".join(session.notes)[:300], fontsize=7)
    figure.tight_layout(rect=(0, 0.02, 1, 0.96))
    figure.savefig(path, dpi=100)
    plt.close(figure)


def default_output(recording: Path) -> Path:
    """Where the report of a recording goes by default: beside it, `NAME_report.png`."""
    return recording.with_name(recording.stem + "_report.png")


def report_and_driven_plot(recording: Path, plot: Path) -> str:
    """Write the report of a recording beside it and draw the plan the driver executed (a
    continuation with its take-over point) to `plot`; what was written, or why not (the
    demo's summary line)."""
    try:
        session = read_session(recording)
    except RecordingError as error:
        return f"not written: {error}"
    output = default_output(recording)
    try:
        write_report(session, output, str(recording))
        driven = driven_plan(session)
        if driven is None or not driven[3]:
            return f"{output} (no plan was driven: {plot} not redrawn)"
        plan_id, plan, request, _ = driven
        continues = next(c for i, _, _, c in session.plans if i == plan_id)
        title = f"plan {plan_id}, driven" + (
            f" (continues plan {continues} from {plan.splice_depth * 1e3:.1f} mm)"
            if continues else "")
        plot_plans([(title, request, plan)], plot)
    except OSError as error:
        return f"not written: {error.filename}: {error.strerror}"
    return f"{output}; the driven plan {plan_id} drawn in {plot}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="needle-report", description=__doc__.split("\n\n")[0])
    parser.add_argument("recording", type=Path,
                        help="a session recording (a bag directory or an .mcap file)")
    parser.add_argument("--output", "-o", type=Path,
                        help="default: beside the recording, its name with _report.png")
    args = parser.parse_args(argv)
    output = args.output or default_output(args.recording)
    if output.suffix.lower() != ".png":
        print(f"needle-report: {output}: the report is a PNG; give a .png name", file=sys.stderr)
        return 2
    try:
        session = read_session(args.recording)
    except RecordingError as error:
        print(f"needle-report: {error}", file=sys.stderr)
        return 2
    try:
        write_report(session, output, str(args.recording))
    except OSError as error:
        print(f"needle-report: {output}: cannot write: {error.strerror}", file=sys.stderr)
        return 2
    print(f"needle-report: {output}: {len(session.plans)} plans, {len(session.commands)} "
          f"commands, {len(session.statuses)} statuses"
          + (f", {len(session.tip)} tip poses" if session.tip else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
