"""The driver and the actuator in two processes over a CAN bus that crosses them: the installed
`driver` on python-can's `remote` interface, `needle-actuator-sim` on the same bus, joined by
python-can-remote's server on 127.0.0.1 (a free port chosen here; never another address), the
planner, and the operator client driving the lifecycle and the ExecutePlan action.
"""

from __future__ import annotations

import socket
import sys
import time

import can
import cantools
import pytest
from conftest import BIN_DIR
from test_driver_node import (
    ABORTED,
    DBC,
    DONE,
    EXECUTING,
    FAULT,
    GENTLE,
    IDLE,
    MODE_INSERT,
    MODE_SAFE_STOP,
    SUCCEEDED,
    TRACKING,
    lifecycle,
    results,
    run_client,
    start_nodes,
    stop_cleanly,
)

pytestmark = pytest.mark.integration  # processes over DDS and a websocket CAN bus


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_bus(processes, port: int):
    """python-can-remote's server on 127.0.0.1:port, sharing a virtual channel between its
    clients; returned once it accepts connections."""
    server = processes.start([sys.executable, "-m", "can_remote", "-i", "virtual",
                              "-c", f"needle-{port}", "-H", "127.0.0.1", "-p", str(port)],
                             name="can_remote")
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        assert server.returncode is None, server.describe()
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return server
        except OSError:
            time.sleep(0.05)
    pytest.fail("the CAN server did not listen within 10 s\n" + server.describe())


def start_actuator(processes, url: str, *extra: str):
    actuator = processes.start([BIN_DIR / "needle-actuator-sim", "--interface", "remote",
                                "--channel", url, *extra], name="actuator")
    assert actuator.wait_for_output("actuator simulator on remote:", 10), actuator.describe()
    return actuator


def remote(url: str, *extra: str) -> tuple[str, ...]:
    return ("-p", "interface:=remote", "-p", f"channel:={url}", *extra)


def test_configure_activate_execute_plan_to_done_with_the_actuator_in_another_process(
        processes, ros_env, tmp_path):
    """Before the bus is there configure fails, naming it; the same driver process configures
    once the bus and the actuator are up, and executes the plan to DONE."""
    env = dict(ros_env, ROS_LOG_DIR=str(tmp_path / "ros_log"))
    port = free_port()
    url = f"ws://127.0.0.1:{port}/"
    nodes = start_nodes(processes, env, *remote(url, "-p", f"insertion_speed:={TRACKING}"))
    early = run_client(processes, env, tmp_path, [{"lifecycle": "configure", "timeout": 20}],
                       nodes, bring_up=False)
    assert lifecycle(early) == [("configure", False, "unconfigured")]
    start_bus(processes, port)
    actuator = start_actuator(processes, url)
    report = run_client(processes, env, tmp_path, [
        {"publish": str(GENTLE)},
        {"wait_state": "ARMED", "timeout": 20},
        {"execute": True},
        {"wait_result": True, "timeout": 25},
    ], nodes)
    driver = nodes[-1]
    for proc in nodes:
        stop_cleanly(proc)
    assert actuator.stop() == 0 and "Traceback" not in actuator.stderr(), actuator.describe()
    assert f"cannot open CAN interface 'remote' channel '{url}'" in driver.stderr()
    (done,) = results(report)
    assert done["status"] == SUCCEEDED and done["state"] == DONE, done
    length = sum(s["length"] for s in report["plan"]["segments"])
    assert done["depth"] == pytest.approx(length, abs=1e-9)
    final = report["statuses"][-1]
    assert final[0] == DONE and final[6] == pytest.approx(length, abs=2e-4), final  # measured
    assert max(abs(f[5]) for f in report["feedback"]) > 0.5  # the other process's force
    assert "commands received" in actuator.stdout()


def test_error_passive_then_bus_off_mid_insertion_is_a_safe_stop_recovered_after_restart(
        processes, ros_env, tmp_path):
    """The actuator process reports error-passive at 4 mm and bus-off at 8 mm; its controller
    restarts 1 s later. Passive only shows; at the bus-off the very next command is the
    zero-force safe stop (the goal aborted naming it); `stop` cannot acknowledge while the
    controller is off, and can once it is back."""
    env = dict(ros_env, ROS_LOG_DIR=str(tmp_path / "ros_log"))
    port = free_port()
    url = f"ws://127.0.0.1:{port}/"
    start_bus(processes, port)
    actuator = start_actuator(processes, url, "--bus-faults", "passive@0.004,bus_off@0.008",
                              "--restart-ms", "1000")
    can_log = tmp_path / "can.log"
    nodes = start_nodes(processes, env, *remote(url, "-p", f"insertion_speed:={TRACKING}",
                                                "-p", f"can_log:={can_log}"))
    report = run_client(processes, env, tmp_path, [
        {"publish": str(GENTLE)},
        {"wait_state": "ARMED", "timeout": 20},
        {"execute": True},
        {"wait_state": "FAULT", "timeout": 15},
        {"call": "stop"},
        {"wait_result": True, "timeout": 5},
        {"wait_diagnostic": ["bus_state", "ERROR_ACTIVE"], "timeout": 10},
        {"call": "stop"},
        {"wait_state": "IDLE", "timeout": 5},
    ], nodes)
    for proc in nodes:
        stop_cleanly(proc)
    assert actuator.stop() == 0, actuator.describe()
    assert "bus faults injected: passive, bus_off, restart" in actuator.stdout()

    faulted = [s for s in report["statuses"] if s[0] == FAULT]
    assert faulted and faulted[0][2] == 11 and faulted[0][3].startswith("CAN bus-off"), \
        faulted[:1]  # DriverStatus.FAULT_BUS_OFF
    before = report["statuses"][:report["statuses"].index(faulted[0])]
    assert before[-1][0] == EXECUTING and before[-1][2] == 0  # passive was no fault
    refused, acknowledged = [e for e in report["events"] if e["step"] == "call"]
    assert refused["success"] is False and "bus-off" in refused["message"], refused
    assert acknowledged["success"] and report["statuses"][-1][0] == IDLE
    assert report["statuses"][-1][3] == ""
    (aborted,) = results(report)
    assert aborted["status"] == ABORTED and aborted["state"] == FAULT
    assert aborted["reason"].startswith("fault: CAN bus-off"), aborted

    # On the bus: the three error frames received, and from the bus-off on no insertion: the
    # first command after it is the zero-force safe stop (the same period's), and every
    # command until the acknowledgement is one too.
    frames = list(can.LogReader(str(can_log)))
    errors = [i for i, f in enumerate(frames) if f.is_error_frame]
    assert len(errors) == 3, len(errors)
    database = cantools.database.load_file(str(DBC))
    command_id = database.get_message_by_name("NeedleCommand").frame_id
    after = [database.decode_message(command_id, bytes(f.data), decode_choices=False)
             for f in frames[errors[1]:] if f.arbitration_id == command_id
             and not f.is_error_frame and not f.is_rx]
    assert after[0]["Mode"] == MODE_SAFE_STOP and after[0]["TendonForce"] == 0.0, after[0]
    assert all(v["Mode"] != MODE_INSERT and v["TendonForce"] == 0.0 for v in after)
    assert 0.007 < after[0]["InsertionDepth"] < 0.010, after[0]
