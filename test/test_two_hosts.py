"""Across two hosts on one machine: two network namespaces joined by a veth pair, with addresses
of the test's own making from the documentation range (192.0.2.0/24) and no route anywhere
else. The planner runs on one "host", a console on the other, each with its profile from a hosts
file (ros.deployment); the console's waypoints get a plan across the pair, and every socket of
both processes is bound to its namespace's own address or loopback. Only where namespaces can
be made (root, `ip netns`); skipped with the reason elsewhere. The namespaces are removed in
every outcome, failures included."""

from __future__ import annotations

import ipaddress
import json
import sys
import uuid
from pathlib import Path

import netns
import pytest
from conftest import BIN_DIR, REPO_ROOT, overlay_env
from netns import ADDRESSES, inside
from test_loopback import PUBLISHER, SUBSCRIBER, inet_sockets

from needle_planner.ros.deployment import load_hosts, profile_xml

pytestmark = pytest.mark.integration  # processes over DDS

CLIENT = Path(__file__).resolve().parent / "console_client.py"
GENTLE = REPO_ROOT / "config" / "scenarios" / "gentle.yaml"
SUBNET = ipaddress.IPv4Network("192.0.2.0/24")


@pytest.fixture
def namespaces():
    """{host: namespace name} of netns.two_hosts(), or the test skipped saying why."""
    try:
        with netns.two_hosts() as (names, _):
            yield names
    except netns.NoNamespaces as reason:
        pytest.skip(str(reason))


def test_a_plan_crosses_between_two_hosts_bound_to_their_own_addresses(namespaces, tmp_path,
                                                                      processes,
                                                                      ros_domain_id):
    hosts_file = tmp_path / "hosts.yaml"
    hosts_file.write_text(json.dumps({"hosts": {
        "workstation": {"address": ADDRESSES["workstation"], "nodes": ["planner"]},
        "robot": {"address": ADDRESSES["robot"], "nodes": ["console"]}}}))
    hosts = load_hosts(hosts_file)
    env = {}
    for host in ADDRESSES:
        profile = tmp_path / f"{host}.xml"
        profile.write_text(profile_xml(hosts, host))
        env[host] = dict(overlay_env(ros_domain_id), FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
                         ROS_LOG_DIR=str(tmp_path / f"log_{host}"))
    # Nothing in either namespace reaches beyond the pair: its routes are the pair's subnet.
    for name in namespaces.values():
        routes = netns.ip("-n", name, "-j", "route", "show").stdout
        assert all(route["dst"] != "default" and ipaddress.IPv4Network(route["dst"]) == SUBNET
                   for route in json.loads(routes or "[]")), routes

    workstation, robot = namespaces["workstation"], namespaces["robot"]
    planner = processes.start(inside(workstation, [
        BIN_DIR / "planner", "--ros-args", "--params-file", REPO_ROOT / "config" / "planner.yaml"]),
        env=env["workstation"], name="planner")
    assert planner.wait_for_output("planner ready", 20.0, stream="stderr"), planner.describe()
    requests = tmp_path / "requests.json"
    requests.write_text(json.dumps([{"scenario": str(GENTLE)}]))
    console = processes.start(inside(robot, [sys.executable, CLIENT, requests, 15.0]),
                              env=env["robot"], name="console")
    assert console.wait_for_output('"status": "ok"', 40.0), (
        "no plan crossed the pair\n" + console.describe() + "\n" + planner.describe())
    # Two processes that stay up while their sockets are looked at, one on each host.
    token = uuid.uuid4().hex
    listener = processes.start(inside(robot, [sys.executable, "-c", SUBSCRIBER, 30]),
                               env=env["robot"], name="listener")
    talker = processes.start(inside(workstation, [sys.executable, "-c", PUBLISHER, token, 30]),
                             env=env["workstation"], name="talker")
    assert listener.wait_for_output(f"received {token}", 25.0), (
        listener.describe() + "\n" + talker.describe())
    for proc, host in ((planner, "workstation"), (talker, "workstation"), (listener, "robot")):
        own = ipaddress.IPv4Address(ADDRESSES[host]).packed[::-1].hex().upper()
        sockets = inet_sockets(proc.pid)
        assert any(local.startswith(own + ":") for _, local in sockets.values()), sockets
        bad = {inode: s for inode, s in sockets.items() if s[0] != "udp"
               or not s[1].startswith((own + ":", "0100007F:"))}
        assert not bad, f"{proc.name}: sockets bound elsewhere than {ADDRESSES[host]}: {bad}"
    console.wait(30.0)
    assert planner.stop() == 0, planner.describe()
