"""The RViz config a lab opens on a full ROS install (config/needle.rviz): rviz2 cannot run
here, so its displays are checked against the topic table the nodes publish from: every topic
exists with the display's message type and the QoS its publisher offers (a latched topic read
volatile shows nothing until the next plan), in the frame the requests use."""

import pytest
import yaml
from conftest import REPO_ROOT

from needle_planner.ros.topics import TOPICS

RVIZ = REPO_ROOT / "config" / "needle.rviz"
# The message type each display class shows.
DISPLAY_TYPES = {
    "rviz_default_plugins/Path": "nav_msgs/msg/Path",
    "rviz_default_plugins/MarkerArray": "visualization_msgs/msg/MarkerArray",
}
CONFIG = yaml.safe_load(RVIZ.read_text())
TOPIC_DISPLAYS = [d for d in CONFIG["Visualization Manager"]["Displays"] if "Topic" in d]


def test_the_view_is_in_the_requests_frame_and_shows_the_plan():
    assert CONFIG["Visualization Manager"]["Global Options"]["Fixed Frame"] == "world"
    assert {d["Topic"]["Value"] for d in TOPIC_DISPLAYS} >= {"/plan_path", "/plan_markers"}


@pytest.mark.parametrize("display", TOPIC_DISPLAYS, ids=lambda d: d["Name"])
def test_each_display_reads_a_topic_of_the_suite_as_it_is_offered(display):
    name = display["Topic"]["Value"].lstrip("/")
    assert name in TOPICS, f"{display['Name']}: no topic {name} in ros/topics.py"
    topic = TOPICS[name]
    assert DISPLAY_TYPES[display["Class"]] == topic.type_name
    qos = display["Topic"]
    assert qos["Reliability Policy"] == ("Reliable" if topic.qos.reliable else "Best Effort")
    assert qos["Durability Policy"] == ("Transient Local" if topic.qos.transient_local
                                        else "Volatile")


def test_the_config_is_installed_with_the_package():
    installed = REPO_ROOT / "install" / "needle_planner" / "share" / "needle_planner" / \
        "config" / "needle.rviz"
    assert installed.read_text() == RVIZ.read_text()
