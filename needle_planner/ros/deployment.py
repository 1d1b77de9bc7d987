"""Fast DDS profiles for a deployment across hosts, from one description of the hosts.

    python -m needle_planner.ros.deployment HOSTS.yaml HOST [-o PROFILE.xml]

A lab runs the console and the planner on a workstation and the driver on the computer wired
to the CAN bus. The hosts file names each host, its address on the lab network and the nodes it
runs (the suite's node names, ros/topics.NODES), and optionally the interface that address is
on (for the profile's comment and the bring-up; DDS binds by the address):

    hosts:
      workstation: {address: 192.0.2.1, interface: eth0, nodes: [planner, console]}
      robot:       {address: 192.0.2.2, interface: enp3s0, nodes: [driver, needle_record]}

Each host's profile lets DDS use that address alone: one UDPv4 transport allowed only on it (no
shared memory, no other interface, no builtin transport), user and discovery traffic received
there, and discovery by unicast to the named hosts (every host's address an initial peer, its
own too, for the other processes on it). Defining the metatraffic unicast locator keeps Fast DDS
from creating its default multicast locators, so nothing is multicast (Fast DDS 2.14 docs,
"Disabling multicast"). Sends never block (`non_blocking_send`): while a peer host is out
of reach behind a switch, the kernel holds the datagrams for it as it asks for the peer's
hardware address, charged to the sending socket, and a blocking send would then wait, in
whatever thread published (the driver's command loop publishes each command); a datagram that
does not fit is dropped instead, and reliable topics send it again. Ports follow
ROS_DOMAIN_ID as usual. `scripts/run --hosts FILE --host NAME TOOL` starts a tool with its
host's profile.
"""

from __future__ import annotations

import argparse
import ipaddress
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

from needle_planner.model.yaml_files import load_yaml_file, shown, shown_key
from needle_planner.ros.topics import NODES

NODE_NAMES = tuple(interfaces.node for interfaces in NODES)
HOST_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,62}")
INTERFACE_NAME = re.compile(r"[A-Za-z0-9_.-]{1,15}")  # Linux's IFNAMSIZ - 1
MOST_HOSTS = 32  # as many as the profile's maxInitialPeersRange reaches per host


class DeploymentError(ValueError):
    """A hosts file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Host:
    name: str
    address: str  # IPv4, unicast, not loopback
    nodes: tuple[str, ...]
    interface: str = ""  # the address's interface, where the file names it


def load_hosts(path: str | Path) -> tuple[Host, ...]:
    """The hosts of a hosts file; DeploymentError naming the field that is wrong."""
    path = Path(path)
    data = load_yaml_file(path, DeploymentError, "a hosts file")
    where = f"{path}: "
    if not isinstance(data, dict) or set(data) != {"hosts"}:
        raise DeploymentError(f"{where}a hosts file is a mapping with one key, hosts")
    entries = data["hosts"]
    if not isinstance(entries, dict) or not entries:
        raise DeploymentError(f"{where}hosts: a mapping of host names to their address and "
                              "nodes, with at least one host")
    if len(entries) > MOST_HOSTS:
        raise DeploymentError(f"{where}hosts: {len(entries)} hosts, more than {MOST_HOSTS}")
    hosts, placed, addresses = [], {}, {}
    for name, entry in entries.items():
        field = f"{where}hosts.{shown_key(name)}"
        if not isinstance(name, str) or not HOST_NAME.fullmatch(name):
            raise DeploymentError(f"{field}: a host name is a letter, then letters, digits, _ "
                                  "or - (at most 63)")
        if not isinstance(entry, dict) or not {"address", "nodes"} <= set(entry) or \
                not set(entry) <= {"address", "nodes", "interface"}:
            raise DeploymentError(f"{field}: a host has the keys address and nodes, and "
                                  "optionally interface")
        interface = entry.get("interface", "")
        if "interface" in entry and (not isinstance(interface, str)
                                     or not INTERFACE_NAME.fullmatch(interface)):
            raise DeploymentError(f"{field}.interface: {shown(interface)} is not an interface "
                                  "name (1-15 letters, digits, _ . -)")
        address = _address(entry["address"], f"{field}.address")
        if address in addresses:
            raise DeploymentError(f"{field}.address: {address} is host {addresses[address]}'s "
                                  "address too")
        addresses[address] = name
        nodes = entry["nodes"]
        if not isinstance(nodes, list) or not all(isinstance(n, str) for n in nodes):
            raise DeploymentError(f"{field}.nodes: a list of node names")
        for node in nodes:
            if node not in NODE_NAMES:
                raise DeploymentError(f"{field}.nodes: {shown(node)} is not a node of the suite "
                                      f"({', '.join(NODE_NAMES)})")
            if node in placed:
                raise DeploymentError(f"{field}.nodes: {node} runs on host {placed[node]} "
                                      "already; a node runs on one host")
            placed[node] = name
        hosts.append(Host(name, address, tuple(nodes), interface))
    return tuple(hosts)


def _address(value, field: str) -> str:
    if not isinstance(value, str):
        raise DeploymentError(f"{field}: an IPv4 address as text, got {shown(value)}")
    try:
        address = ipaddress.IPv4Address(value)
    except ValueError:
        raise DeploymentError(f"{field}: {shown(value)} is not an IPv4 address") from None
    if address.is_loopback or address.is_multicast or address.is_unspecified or \
            address.is_link_local or str(address) == "255.255.255.255":
        raise DeploymentError(f"{field}: {address} is not a host's unicast address on a network "
                              "(for one machine, the bundled loopback profile is the one)")
    return str(address)


def _commented(text: str) -> str:
    """Text for inside an XML comment, which may not hold "--"."""
    return escape(text).replace("--", "- -")


def _locator(address: str, indent: str) -> str:
    return (f"{indent}<locator>\n{indent}  <udpv4>\n{indent}    <address>{escape(address)}"
            f"</address>\n{indent}  </udpv4>\n{indent}</locator>\n")


def profile_xml(hosts: tuple[Host, ...], name: str) -> str:
    """The Fast DDS profile of host `name` (the module docstring); DeploymentError when no host
    has that name."""
    by_name = {host.name: host for host in hosts}
    if name not in by_name:
        raise DeploymentError(f"host {shown(name)}: not in the hosts file "
                              f"({', '.join(by_name)})")
    own = by_name[name].address
    on = f" on {_commented(by_name[name].interface)}" if by_name[name].interface else ""
    nodes = _commented(", ".join(by_name[name].nodes)) or "none"
    peers = "".join(_locator(host.address, "            ") for host in hosts)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS (2.14) profile of host {_commented(name)} ({own}{on}; nodes: {nodes}),
  made by needle_planner.ros.deployment from the hosts file: UDPv4 on {own} only, no shared memory,
  no multicast, discovery by unicast to {escape(', '.join(h.address for h in hosts))}.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>lab_udpv4</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{MOST_HOSTS}</maxInitialPeersRange>
        <non_blocking_send>true</non_blocking_send>
        <interfaceWhiteList>
          <address>{own}</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="needle_{escape(name)}" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>lab_udpv4</transport_id>
        </userTransports>
        <defaultUnicastLocatorList>
{_locator(own, "          ")}        </defaultUnicastLocatorList>
        <builtin>
          <metatrafficUnicastLocatorList>
{_locator(own, "            ")}          </metatrafficUnicastLocatorList>
          <initialPeersList>
{peers}          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m needle_planner.ros.deployment",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("hosts", help="the hosts file (YAML)")
    parser.add_argument("host", help="the host whose profile to write")
    parser.add_argument("--output", "-o", help="default: standard output")
    args = parser.parse_args(argv)
    try:
        text = profile_xml(load_hosts(args.hosts), args.host)
    except DeploymentError as error:
        print(f"deployment: {error}", file=sys.stderr)
        return 2
    if args.output:
        try:
            Path(args.output).write_text(text)
        except OSError as error:
            print(f"deployment: {args.output}: cannot write: {error.strerror}", file=sys.stderr)
            return 2
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
