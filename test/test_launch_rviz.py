"""config/gamma_loc.rviz shows the map topics in ``map`` with QoS that matches their publishers.

A display whose QoS does not match its publisher shows nothing and says little: a volatile
subscription to a latched topic misses the last map, a transient-local one never matches a
volatile publisher. The checks use the nodes' TOPICS tables, not a copy of them.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from gamma_loc.tooling.docs import node_tables

RVIZ = Path(__file__).resolve().parents[1] / "config" / "gamma_loc.rviz"
DISPLAY_CLASS = {
    "sensor_msgs/msg/PointCloud2": "rviz_default_plugins/PointCloud2",
    "geometry_msgs/msg/PoseArray": "rviz_default_plugins/PoseArray",
    "visualization_msgs/msg/MarkerArray": "rviz_default_plugins/MarkerArray",
    "geometry_msgs/msg/PoseStamped": "rviz_default_plugins/Pose",
    "nav_msgs/msg/Odometry": "rviz_default_plugins/Odometry",
    "sensor_msgs/msg/Image": "rviz_default_plugins/Image",
}
SHOWN = ("/radiation_map/voxels", "/radiation_map/sources", "/radiation_map/markers",
         "/goal_pose", "/odom", "/gamma_camera/events", "/gamma_camera/image")  # fmt: skip


def _topic_specs(direction: str) -> dict[str, object]:
    return {
        spec.topic: spec
        for _params, topics in node_tables().values()
        for spec in topics
        if spec.direction == direction
    }


def _latched(spec) -> bool:
    return "transient local" in spec.qos


def test_rviz_shows_voxels_sources_markers_goal_and_odometry_in_map():
    config = yaml.safe_load(RVIZ.read_text())
    manager = config["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "map"
    displays = {}
    for d in manager["Displays"]:
        topic = d.get("Topic", {}).get("Value")
        if topic:
            assert topic not in displays, f"{topic} shown twice"
            displays[topic] = d
    publishers = _topic_specs("pub")
    for topic in SHOWN:
        assert topic in displays, f"{topic} not shown"
        d, spec = displays[topic], publishers[topic]
        assert d["Enabled"] is True, topic
        assert d["Class"] == DISPLAY_CLASS[spec.type_name], (topic, d["Class"])
        durability = d["Topic"]["Durability Policy"]
        want = "Transient Local" if _latched(spec) else "Volatile"
        assert durability == want, (topic, durability, spec.qos)
        assert d["Topic"]["Reliability Policy"] in ("Reliable", "Best Effort"), topic
        assert d["Topic"]["Depth"] >= 1, topic
    voxels = displays["/radiation_map/voxels"]
    assert voxels["Color Transformer"] == "Intensity" and voxels["Channel Name"] == "intensity"


def test_rviz_goal_tool_matches_the_robot_subscription():
    """The SetGoal tool publishes /goal_pose; sim_robot's latched subscription must match it."""
    config = yaml.safe_load(RVIZ.read_text())
    tools = [t for t in config["Visualization Manager"]["Tools"] if "Topic" in t]
    goal = [t for t in tools if t["Topic"]["Value"] == "/goal_pose"]
    assert len(goal) == 1
    robot_sub = _topic_specs("sub")["/goal_pose"]
    if _latched(robot_sub):
        assert goal[0]["Topic"]["Durability Policy"] == "Transient Local"
    assert goal[0]["Topic"]["Reliability Policy"] == "Reliable"


def test_rviz_shows_tf_so_the_events_in_gamma_camera_are_placed_in_map():
    config = yaml.safe_load(RVIZ.read_text())
    displays = config["Visualization Manager"]["Displays"]
    tf = [d for d in displays if d["Class"] == "rviz_default_plugins/TF"]
    assert len(tf) == 1 and tf[0]["Enabled"] is True
    # the events cloud is in gamma_camera: RViz needs map -> ... -> gamma_camera from TF
    publishers = _topic_specs("pub")
    assert "/tf" in publishers and "/tf_static" in publishers
