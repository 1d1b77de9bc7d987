"""DDS stays on loopback: two real rclpy processes talk, every inet socket they own is bound to
127.0.0.1, and processes in different ROS domains do not hear each other."""

import sys
import uuid
from pathlib import Path

import pytest
from conftest import claim_domain_id, overlay_env

pytestmark = pytest.mark.integration  # processes over DDS

PUBLISHER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("loopback_pub")
pub = node.create_publisher(String, "loopback_check", 10)
deadline = time.monotonic() + float(sys.argv[2])
while time.monotonic() < deadline:
    pub.publish(String(data=sys.argv[1]))
    rclpy.spin_once(node, timeout_sec=0.05)
"""

SUBSCRIBER = """
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("loopback_sub")
seen = set()
def on_msg(msg):
    if msg.data not in seen:
        seen.add(msg.data)
        print("received", msg.data, flush=True)
node.create_subscription(String, "loopback_check", on_msg, 10)
print("subscribed", flush=True)
deadline = time.monotonic() + float(sys.argv[1])
while time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
"""

LOOPBACK_HEX = "0100007F"  # 127.0.0.1 as /proc/net/{udp,tcp} print it (little-endian)


def inet_sockets(pid: int) -> dict[int, tuple[str, str]]:
    """Inet sockets the process owns: inode -> (table, local address as in /proc/net)."""
    owned = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = fd.readlink().as_posix()
        except OSError:  # fd closed meanwhile
            continue
        if target.startswith("socket:["):
            owned.add(int(target[8:-1]))
    found = {}
    for table in ("udp", "udp6", "tcp", "tcp6", "raw", "raw6"):
        lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        for line in lines:
            fields = line.split()
            inode = int(fields[9])
            if inode in owned:
                found[inode] = (table, fields[1])
    return found


def test_pubsub_between_processes_stays_on_loopback(processes):
    token = uuid.uuid4().hex
    sub = processes.start([sys.executable, "-c", SUBSCRIBER, "8"], name="sub")
    pub = processes.start([sys.executable, "-c", PUBLISHER, token, "8"], name="pub")
    assert sub.wait_for_output(f"received {token}", timeout=6), (
        "no message crossed between the processes\n" + sub.describe() + "\n" + pub.describe())

    for proc in (pub, sub):
        assert proc.returncode is None, proc.describe()
        sockets = inet_sockets(proc.pid)
        assert any(table == "udp" for table, _ in sockets.values()), (proc.name, sockets)
        bad = {inode: s for inode, s in sockets.items()
               if s[0] != "udp" or not s[1].startswith(LOOPBACK_HEX + ":")}
        assert not bad, f"{proc.name} has sockets not bound to 127.0.0.1: {bad}"


def test_processes_in_other_domains_do_not_cross_talk(processes, ros_env):
    other_domain, lock = claim_domain_id()
    try:
        other_env = overlay_env(other_domain, base=ros_env)
        token = uuid.uuid4().hex
        sub = processes.start([sys.executable, "-c", SUBSCRIBER, "4"], name="sub")
        control = processes.start([sys.executable, "-c", SUBSCRIBER, "4"], name="control",
                                  env=other_env)
        pub = processes.start([sys.executable, "-c", PUBLISHER, token, "4"], name="pub",
                              env=other_env)
        # The control, in the publisher's domain, proves the publisher really was publishing.
        assert control.wait_for_output(f"received {token}", timeout=6), (
            control.describe() + "\n" + pub.describe())
        assert sub.wait_for_output("subscribed", timeout=5), sub.describe()
        sub.wait(timeout=10)
        assert f"received {token}" not in sub.stdout(), (
            f"domain {ros_env['ROS_DOMAIN_ID']} heard domain {other_domain}")
    finally:
        lock.close()
