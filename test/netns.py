"""Two network namespaces joined by a veth pair, with addresses from the documentation range
(192.0.2.0/24) and no route anywhere else: two "hosts" on one machine, for the tests and
benchmarks across hosts. Needs root and `ip netns`; `two_hosts()` removes what it made in every
outcome. IPv6 is off in both (the kernel would otherwise send router solicitations and
multicast listener reports on the pair by itself), so everything on the pair is what the
processes there send; `CAPTURE` records it."""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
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
            # Before the pair exists: its ends get no IPv6 address, and send nothing of it.
            result = subprocess.run(["ip", "netns", "exec", name, "sysctl", "-qw",
                                     "net.ipv6.conf.all.disable_ipv6=1",
                                     "net.ipv6.conf.default.disable_ipv6=1"],
                                    capture_output=True, text=True, timeout=10, check=False)
            if result.returncode != 0:
                raise RuntimeError(f"cannot turn IPv6 off in {name}: {result.stderr.strip()}")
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


def links(namespace: str) -> list[str]:
    """The names of a namespace's network interfaces."""
    return [link["ifname"] for link in json.loads(ip("-n", namespace, "-j", "link", "show").stdout
                                                   or "[]")]


# Every frame on one end of the pair (both directions: a veth pair has two ends, so that is
# everything on it), from a packet socket: prints "capturing" once bound, and on SIGINT a JSON
# line counting the frames by (kind, source, destination): kind "udp", "icmp", "ip PROTO",
# "arp", or "ethertype 0xNNNN" for anything else.
CAPTURE = r"""
import collections, errno, json, signal, socket, sys
end = sys.argv[1]
sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0003))  # ETH_P_ALL
sock.bind((end, 0))
counts = collections.Counter()
stop = []
signal.signal(signal.SIGINT, lambda *_: stop.append(1))
sock.settimeout(0.1)
print("capturing", flush=True)
while not stop:
    try:
        frame = sock.recv(65535)
    except (socket.timeout, InterruptedError):
        continue
    except OSError as error:  # the pair's link set down (the tests drop it): said once
        if error.errno == errno.ENETDOWN:
            continue
        raise
    kind = int.from_bytes(frame[12:14], "big")
    if kind == 0x0800:
        proto = frame[23]
        name = {17: "udp", 1: "icmp"}.get(proto, f"ip {proto}")
        key = (name, socket.inet_ntoa(frame[26:30]), socket.inet_ntoa(frame[30:34]))
    elif kind == 0x0806:
        key = ("arp", socket.inet_ntoa(frame[28:32]), socket.inet_ntoa(frame[38:42]))
    else:
        key = (f"ethertype 0x{kind:04x}", frame[6:12].hex(), frame[0:6].hex())
    counts[key] += 1
print(json.dumps([[*key, n] for key, n in sorted(counts.items())]), flush=True)
"""


def capture_args(namespace: str, end: str) -> list[str]:
    """The command that captures every frame on the pair at `end`, in its namespace."""
    return inside(namespace, [sys.executable, "-c", CAPTURE, end])
