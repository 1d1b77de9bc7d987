"""The driver's command loop under hostile plans and frames (run on demand, not by pytest):

    source scripts/env.sh && python bench/bench_driver_faults.py [--pieces 200000] [--trials 20]

In-process, no ROS: needle_driver.driver.Driver and CommandLoop(record_periods=True) at the
default 100 Hz on a python-can virtual channel, the ActuatorSimulator playing the actuator, and
a peer bus on the channel for the test's own frames. Each case starts the bundled gentle plan
and lets it insert 40 mm, then:

  continuation   a valid continuation of the executing plan whose part after the splice is cut
                 into `--pieces` pieces, delivered from another thread as the node's inbox
                 does it: with the default max_plan_segments (refused by its size), and with
                 the limit raised to take `--checked-pieces` pieces (verified beside the loop);
  fault frame    one ActuatorStatus with State FAULT between two normal ones, all three within
                 a millisecond, `--trials` times (a fresh start each time): detected or not;
  flood          0.3 s of 0x7FF frames sent as fast as the peer can;
  bus-off        the simulator reports error-passive, then 50 ms later bus-off, `--trials`
                 times (a fresh start each time): the time from the bus-off report to the first
                 zero-force safe-stop command on the bus, in command periods.

Reported per case: periods the loop missed (CommandLoop.stats.missed), the longest gap between
two NeedleCommand frames on the bus, and the outcome. The baseline is the same loop's longest
gap over the same time with nothing hostile going on, measured in the same run.
"""

from __future__ import annotations

import argparse
import gc
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's sources

import can  # noqa: E402

from needle_driver.codes import ActuatorState, CommandMode  # noqa: E402
from needle_driver.config import DriverConfig  # noqa: E402
from needle_driver.driver import Driver  # noqa: E402
from needle_driver.loop import CommandLoop  # noqa: E402
from needle_driver.protocol import Protocol  # noqa: E402
from needle_driver.simulator import ActuatorSimulator, BusFault  # noqa: E402
from needle_driver.stream import PlanRefused  # noqa: E402
from needle_planner.geometry.frames import quaternion_multiply, yaw_quaternion  # noqa: E402
from needle_planner.geometry.segments import segment_point  # noqa: E402
from needle_planner.io.scenario import load_scenario  # noqa: E402
from needle_planner.model.config_files import default_calibration_path  # noqa: E402
from needle_planner.model.driver_state import DriverState  # noqa: E402
from needle_planner.model.force_model import load_calibration  # noqa: E402
from needle_planner.model.plan import Segment  # noqa: E402
from needle_planner.search.planner import plan_continuation, plan_request  # noqa: E402

MODEL = load_calibration(default_calibration_path())
SCENARIO = load_scenario(default_calibration_path().parent / "scenarios" / "gentle.yaml")
CONFIG = DriverConfig(insertion_speed=0.01)  # the simulated actuator's top speed
TAKE_OVER = 0.040  # m inserted before the hostile part starts


class Rig:
    """Driver, loop, simulator, a peer bus and a listener timing every NeedleCommand frame."""

    def __init__(self, name: str, config: DriverConfig = CONFIG) -> None:
        self.protocol = Protocol()
        self.simulator = ActuatorSimulator(name, self.protocol).start()
        self.peer = can.Bus(interface="virtual", channel=name, receive_own_messages=False)
        self.listen = can.Bus(interface="virtual", channel=name, receive_own_messages=False)
        bus = can.Bus(interface="virtual", channel=name, receive_own_messages=False)
        self.driver = Driver(bus, MODEL, config, self.protocol)
        self.loop = CommandLoop(self.driver, record_periods=True)
        self.times: list[float] = []
        self.safe_stops: list[float] = []  # when zero-force safe-stop commands went out
        self._running = True
        self._thread = threading.Thread(target=self._listen, daemon=True)
        self._thread.start()
        self.loop.start()

    def _listen(self) -> None:
        command = self.protocol.ids["NeedleCommand"]
        while self._running:
            frame = self.listen.recv(timeout=0.05)
            if frame is not None and frame.arbitration_id == command:
                self.times.append(time.perf_counter())
                decoded = self.protocol.decode_command(frame)
                if decoded.mode == CommandMode.SAFE_STOP and decoded.tendon_force == 0.0:
                    self.safe_stops.append(self.times[-1])

    def insert_to(self, plan, depth: float) -> None:
        time.sleep(0.05)
        self.driver.load_plan(plan, SCENARIO.request, plan_id=1)
        self.driver.start()
        while self.driver.snapshot().commanded_depth < depth:
            if self.driver.snapshot().state != DriverState.EXECUTING:
                raise RuntimeError(f"not executing: {self.driver.snapshot().fault}")
            time.sleep(0.005)

    def longest_gap(self, since: float) -> float:
        times = [t for t in self.times if t >= since]
        return max((b - a for a, b in zip(times, times[1:], strict=False)), default=0.0)

    def close(self) -> None:
        self.loop.stop()
        self._running = False
        self._thread.join(2.0)
        for bus in (self.driver.bus, self.peer, self.listen):
            bus.shutdown()
        self.simulator.stop()


def cut(plan, pieces: int):
    """The plan with every segment after its splice cut into equal pieces, `pieces` in all."""
    kept = [s for s in plan.segments if sum_before(plan, s) < plan.splice_depth]
    rest = plan.segments[len(kept):]
    per = max(1, pieces // max(1, len(rest)))
    out = list(kept)
    for segment in rest:
        step = segment.length / per
        for i in range(per):
            s = i * step
            out.append(Segment(segment_point(segment, s), quaternion_multiply(
                segment.orientation, yaw_quaternion(segment.curvature * s)), segment.curvature,
                step, segment.twist if i == 0 else 0.0))
    return replace(plan, segments=tuple(out))


def sum_before(plan, segment) -> float:
    depth = 0.0
    for s in plan.segments:
        if s is segment:
            return depth
        depth += s.length
    return depth


def continuation_case(pieces: int, limit: int) -> dict:
    # Built before the loop starts, and kept out of the garbage collector's sight: the node
    # never holds such a plan's objects, and collecting them would pause every thread here.
    plan = plan_request(SCENARIO.request, MODEL)
    *kept, last = SCENARIO.request.waypoints
    changed = replace(SCENARIO.request, waypoints=(*kept, (last[0], last[1] + 0.002, 0.0)))
    follow = plan_continuation(plan.segments, SCENARIO.request.waypoints, TAKE_OVER + 0.025,
                               changed, MODEL)  # 2.5 s after the take-over starts
    hostile = cut(follow, pieces)
    gc.collect()
    gc.freeze()
    rig = Rig(f"faults-cont-{limit}", replace(CONFIG, max_plan_segments=limit))
    try:
        rig.insert_to(plan, TAKE_OVER)
        missed, since = rig.loop.stats.missed, time.perf_counter()
        answer = []

        def deliver() -> None:
            started = time.perf_counter()
            try:
                rig.driver.load_plan(hostile, changed, plan_id=2, continues=1)
                answer.append(("taken over", time.perf_counter() - started))
            except PlanRefused as error:
                answer.append((f"refused: {str(error)[:60]}", time.perf_counter() - started))

        worker = threading.Thread(target=deliver)
        worker.start()
        worker.join()
        time.sleep(0.2)
        outcome, took = answer[0]
        return {"case": f"continuation of {len(hostile.segments)} segments, limit {limit}",
                "missed": rig.loop.stats.missed - missed, "gap": rig.longest_gap(since),
                "outcome": f"{outcome} after {took * 1e3:.1f} ms",
                "state": rig.driver.snapshot().state.name}
    finally:
        rig.close()
        gc.unfreeze()


def fault_frame_case(trials: int) -> dict:
    detected, missed, gap = 0, 0, 0.0
    for trial in range(trials):
        rig = Rig(f"faults-frame-{trial}")
        try:
            rig.insert_to(plan_request(SCENARIO.request, MODEL), 0.005)
            before, since = rig.loop.stats.missed, time.perf_counter()
            last = rig.driver.health.last_counter or 0
            s = rig.driver.snapshot()
            for i, state in enumerate((ActuatorState.HOLDING, ActuatorState.FAULT,
                                       ActuatorState.HOLDING)):
                rig.peer.send(rig.protocol.status(s.commanded_force, s.commanded_depth, 0.0,
                                                  state, 3 if state == ActuatorState.FAULT
                                                  else 0, (last + 6 + i) % 16))
            time.sleep(0.1)
            snapshot = rig.driver.snapshot()
            detected += snapshot.state == DriverState.FAULT and "fault code 3" in snapshot.fault
            missed += rig.loop.stats.missed - before
            gap = max(gap, rig.longest_gap(since))
        finally:
            rig.close()
    return {"case": f"one fault frame between two normal ones ({trials} trials)",
            "missed": missed, "gap": gap, "outcome": f"detected {detected}/{trials}",
            "state": "FAULT" if detected == trials else "mixed"}


def bus_off_case(trials: int) -> dict:
    period = 1.0 / CONFIG.command_rate_hz
    latencies, missed, gap = [], 0, 0.0
    for trial in range(trials):
        rig = Rig(f"faults-bus-off-{trial}")
        try:
            rig.insert_to(plan_request(SCENARIO.request, MODEL), 0.005)
            before, since = rig.loop.stats.missed, time.perf_counter()
            rig.simulator.inject(BusFault.PASSIVE)
            time.sleep(0.05)
            injected = time.perf_counter()
            rig.simulator.inject(BusFault.BUS_OFF)
            time.sleep(0.1)
            stops = [t for t in rig.safe_stops if t >= injected]
            if stops and rig.driver.snapshot().fault.startswith("CAN bus-off"):
                latencies.append((stops[0] - injected) / period)
            missed += rig.loop.stats.missed - before
            gap = max(gap, rig.longest_gap(since))
        finally:
            rig.close()
    latencies.sort()
    within = sum(latency <= 2.0 for latency in latencies)
    spread = (f"median {latencies[len(latencies) // 2]:.2f}, max {latencies[-1]:.2f} periods"
              if latencies else "none")
    return {"case": f"error-passive, then bus-off ({trials} trials)", "missed": missed,
            "gap": gap, "outcome": f"safe stop within 2 periods {within}/{trials} ({spread})",
            "state": "FAULT" if len(latencies) == trials else "mixed"}


def flood_case(seconds: float = 0.3) -> dict:
    rig = Rig("faults-flood")
    try:
        rig.insert_to(plan_request(SCENARIO.request, MODEL), 0.005)
        missed, since = rig.loop.stats.missed, time.perf_counter()
        sent, end = 0, time.perf_counter() + seconds
        junk = can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False)
        while time.perf_counter() < end:
            rig.peer.send(junk)
            sent += 1
        time.sleep(0.2)
        s = rig.driver.snapshot()
        return {"case": f"flood of {sent} frames in {seconds} s", "missed":
                rig.loop.stats.missed - missed, "gap": rig.longest_gap(since),
                "outcome": f"{s.ticks_deferring} periods deferred frames",
                "state": s.state.name + (f" ({s.fault[:40]})" if s.fault else "")}
    finally:
        rig.close()


def baseline_case(seconds: float) -> dict:
    rig = Rig("faults-baseline")
    try:
        rig.insert_to(plan_request(SCENARIO.request, MODEL), 0.005)
        missed, since = rig.loop.stats.missed, time.perf_counter()
        time.sleep(seconds)
        return {"case": f"baseline: executing, nothing hostile ({seconds} s)",
                "missed": rig.loop.stats.missed - missed, "gap": rig.longest_gap(since),
                "outcome": "-", "state": rig.driver.snapshot().state.name}
    finally:
        rig.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pieces", type=int, default=200000)
    parser.add_argument("--checked-pieces", type=int, default=20000)
    parser.add_argument("--trials", type=int, default=20)
    args = parser.parse_args(argv)
    sys.setswitchinterval(0.001)  # as the driver node sets it
    rows = [baseline_case(2.0),
            continuation_case(args.pieces, CONFIG.max_plan_segments),
            continuation_case(args.checked_pieces, args.checked_pieces + 100),
            fault_frame_case(args.trials),
            flood_case(),
            bus_off_case(args.trials)]
    base = rows[0]["gap"]
    print(f"Command loop at {CONFIG.command_rate_hz:g} Hz (period "
          f"{1e3 / CONFIG.command_rate_hz:.1f} ms); gap: the longest time between two "
          "NeedleCommand frames, and its ratio to the baseline's.\n")
    print("| case | missed periods | longest gap (ms) | gap / baseline's | outcome | state |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['missed']} | {r['gap'] * 1e3:.1f} | {r['gap'] / base:.2f} | "
              f"{r['outcome']} | {r['state']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
