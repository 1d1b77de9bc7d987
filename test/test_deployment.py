"""Deployment profiles (ros.deployment): each host's Fast DDS profile lets DDS use that host's
address alone, unicast to the named hosts, with no builtin transport (no shared memory) and no
multicast; a hosts file that cannot be used is refused naming the field."""

import xml.etree.ElementTree as ET

import pytest
from conftest import REPO_ROOT, run_tool

from needle_planner.ros import deployment
from needle_planner.ros.deployment import DeploymentError, load_hosts, profile_xml

EXAMPLE = REPO_ROOT / "config" / "deploy" / "two_hosts.yaml"
NS = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}


def addresses(element, path):
    return [a.text for a in element.findall(path + "/f:locator/f:udpv4/f:address", NS)]


@pytest.mark.parametrize("host, own", [("workstation", "192.0.2.1"), ("robot", "192.0.2.2")])
def test_each_host_uses_its_own_address_alone_and_finds_the_others_by_unicast(host, own):
    root = ET.fromstring(profile_xml(load_hosts(EXAMPLE), host))
    (transport,) = root.findall(".//f:transport_descriptor", NS)
    assert transport.find("f:type", NS).text == "UDPv4"
    assert [a.text for a in transport.findall("f:interfaceWhiteList/f:address", NS)] == [own]
    # A peer out of reach never blocks a publisher (the driver's command loop publishes).
    assert transport.find("f:non_blocking_send", NS).text == "true"
    (participant,) = root.findall(".//f:participant", NS)
    assert participant.get("is_default_profile") == "true"
    rtps = participant.find("f:rtps", NS)
    assert rtps.find("f:useBuiltinTransports", NS).text == "false"  # no shared memory
    assert [t.text for t in rtps.findall("f:userTransports/f:transport_id", NS)] == \
        [transport.find("f:transport_id", NS).text]
    assert addresses(rtps, "f:defaultUnicastLocatorList") == [own]
    builtin = rtps.find("f:builtin", NS)
    assert addresses(builtin, "f:metatrafficUnicastLocatorList") == [own]
    assert addresses(builtin, "f:initialPeersList") == ["192.0.2.1", "192.0.2.2"]
    # Nothing multicast anywhere: no multicast locator list, no multicast address.
    text = ET.tostring(root, encoding="unicode")
    assert "Multicast" not in text and "239." not in text


def write(tmp_path, text):
    path = tmp_path / "hosts.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("text, said", [
    ("hosts: {a: {address: 192.0.2.1, nodes: [planner]}, b: {address: 192.0.2.1, "
     "nodes: [driver]}}", "hosts.b.address: 192.0.2.1 is host a's address too"),
    ("hosts: {a: {address: 127.0.0.1, nodes: []}}", "hosts.a.address: 127.0.0.1 is not a host's"),
    ("hosts: {a: {address: 239.255.0.1, nodes: []}}", "hosts.a.address: 239.255.0.1 is not"),
    ("hosts: {a: {address: 192.0.2.300, nodes: []}}", "'192.0.2.300' is not an IPv4 address"),
    ("hosts: {a: {address: 3232235521, nodes: []}}", "hosts.a.address: an IPv4 address as text"),
    ("hosts: {a: {address: 192.0.2.1, nodes: [navigator]}}",
     "hosts.a.nodes: 'navigator' is not a node of the suite"),
    ("hosts: {a: {address: 192.0.2.1, nodes: [driver]}, b: {address: 192.0.2.2, "
     "nodes: [driver]}}", "hosts.b.nodes: driver runs on host a already"),
    ("hosts: {a: {address: 192.0.2.1, nodes: [], interface: 'eth0; rm -rf'}}",
     "hosts.a.interface: 'eth0; rm -rf' is not an interface name"),
    ("hosts: {a: {address: 192.0.2.1}}", "hosts.a: a host has the keys address and nodes"),
    ("hosts: {'1a': {address: 192.0.2.1, nodes: []}}", "hosts.1a: a host name is a letter"),
    ("hosts: {}", "hosts: a mapping of host names"),
    ("hosts: {a: {address: 192.0.2.1, nodes: []}}\nextra: 1", "a mapping with one key, hosts"),
    ("a: &x 1\nb: *x", "not valid YAML"),
])
def test_a_hosts_file_that_cannot_be_used_is_refused_naming_the_field(tmp_path, text, said):
    path = write(tmp_path, text)
    with pytest.raises(DeploymentError, match=None) as raised:
        load_hosts(path)
    assert said in str(raised.value) and str(path) in str(raised.value)


def test_names_cannot_break_the_profiles_xml(tmp_path):
    path = write(tmp_path, "hosts: {a--b: {address: 192.0.2.1, interface: x--y, "
                           "nodes: [planner]}}")
    ET.fromstring(profile_xml(load_hosts(path), "a--b"))  # a comment holds no "--"


def test_the_tool_writes_a_hosts_profile_and_refuses_an_unknown_host(tmp_path):
    out = tmp_path / "robot.xml"
    assert run_tool(deployment.main, EXAMPLE, "robot", "-o", out).returncode == 0
    assert out.read_text() == profile_xml(load_hosts(EXAMPLE), "robot")
    unknown = run_tool(deployment.main, EXAMPLE, "bench")
    assert unknown.returncode == 2
    assert "host 'bench': not in the hosts file (workstation, robot)" in unknown.stderr


def test_scripts_run_takes_the_hosts_file_and_the_host_together():
    import subprocess

    result = subprocess.run([str(REPO_ROOT / "scripts" / "run"), "--host", "robot",
                             "needle-plan", "--help"], capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 2
    assert "--hosts FILE and --host NAME go together" in result.stderr
