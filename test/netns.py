"""Two network namespaces joined by a veth pair, with addresses from the documentation range
(192.0.2.0/24) and no route anywhere else: two "hosts" on one machine, for the tests and
benchmarks across hosts. Needs root and `ip netns`; `two_hosts()` removes what it made in every
outcome."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import time
import uuid

ADDRESSES = {"workstation": "192.0.2.1", "robot": "192.0.2.2"}
PREFIX = 24


class NoNamespaces(RuntimeError):
    """Namespaces cannot be made here (not root, no `ip netns`); the message says why."""


def ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10,
                          check=False)


@contextlib.contextmanager
def two_hosts():
    """{host: namespace name} for ADDRESSES' hosts, joined by a veth pair (`veth[host]` its
    end there), all removed on exit; NoNamespaces when they cannot be made."""
    if os.geteuid() != 0:
        raise NoNamespaces("network namespaces need root (CI runs as root)")
    tag = uuid.uuid4().hex[:6]
    names = {host: f"np{tag}{host[0]}" for host in ADDRESSES}
    ends = {host: f"v{tag}{host[0]}" for host in ADDRESSES}
    made = []
    try:
        for name in names.values():
            result = ip("netns", "add", name)
            if result.returncode != 0:
                raise NoNamespaces(f"cannot make a network namespace: {result.stderr.strip()}")
            made.append(name)
        a, b = (names[h] for h in ADDRESSES)
        ea, eb = (ends[h] for h in ADDRESSES)
        commands = [("link", "add", ea, "netns", a, "type", "veth", "peer", "name", eb,
                     "netns", b)]
        for host, address in ADDRESSES.items():
            commands += [("-n", names[host], "addr", "add", f"{address}/{PREFIX}", "dev",
                          ends[host]),
                         ("-n", names[host], "link", "set", ends[host], "up"),
                         ("-n", names[host], "link", "set", "lo", "up")]
        for command in commands:
            result = ip(*command)
            if result.returncode != 0:
                raise RuntimeError(f"ip {' '.join(command)}: {result.stderr.strip()}")
        _wait_until_up(names, ends)
        yield names, ends
    finally:
        for name in made:
            ip("netns", "del", name)


def _wait_until_up(names, ends, timeout: float = 10.0) -> None:
    """Until both ends of the pair carry traffic: a DDS participant started on an end not up
    yet finds no address to bind (Fast DDS: "No unicast locators")."""
    deadline = time.monotonic() + timeout
    while True:
        states = [json.loads(ip("-n", names[h], "-j", "link", "show", ends[h]).stdout or "[{}]")
                  [0].get("operstate") for h in ADDRESSES]
        if all(state == "UP" for state in states):
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f"the veth pair is not up after {timeout:g} s: {states}")
        time.sleep(0.05)


def inside(namespace: str, args) -> list[str]:
    """`args` run in the network namespace."""
    return ["ip", "netns", "exec", namespace, *map(str, args)]
