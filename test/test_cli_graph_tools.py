"""The ros2cli verbs a pip user needs, run as the real commands against a live graph (issue 17):
``echo`` (YAML, ``--field``, ``--points``, a misspelt topic), ``hz``, ``bag info``,
``param list|get|set``, ``service call``, and ``play`` keeping the recorded latched depth."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from ros_harness import ConsoleProcess, ros_env, script_path, spin_until

from msg_adapters.qos import latched_qos


def _run_while_spinning(node, args, timeout=90.0):
    """Run ``gamma-loc ARGS`` to its end while ``node`` keeps publishing / answering."""
    proc = subprocess.Popen(
        [script_path("gamma-loc"), *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ros_env(),
    )
    done = spin_until(node, lambda: proc.poll() is not None, timeout)
    if not done:
        proc.kill()
    out, err = proc.communicate(timeout=30)
    assert done, f"gamma-loc {args} did not finish: {err[-2000:]}"
    return proc.returncode, out, err


def _diagnostics():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    status = DiagnosticStatus(level=DiagnosticStatus.WARN, name="mlem_imager: dwell")
    status.values = [KeyValue(key=f"k{i}", value=f"v{i}") for i in range(12)]
    return DiagnosticArray(status=[status])


def test_echo_prints_nested_arrays_as_yaml_and_byte_enums_as_numbers(ros_node):
    from diagnostic_msgs.msg import DiagnosticArray

    pub = ros_node.create_publisher(DiagnosticArray, "/test_echo_diag", latched_qos(1))
    pub.publish(_diagnostics())
    code, out, err = _run_while_spinning(
        ros_node, ["echo", "/test_echo_diag", "--once", "--timeout", "60"]
    )
    assert code == 0, err
    doc = yaml.safe_load(out.split("\n---")[0])
    status = doc["status"][0]
    assert status["level"] == 1  # WARN, not [1] nor b'\x01'
    assert status["values"][0] == {"key": "k0", "value": "v0"}  # a mapping, not a repr string
    assert status["values"][-1].startswith("... 4 more (12 items)")

    code, out, err = _run_while_spinning(
        ros_node, ["echo", "/test_echo_diag", "--once", "--json", "--timeout", "60"]
    )
    assert code == 0, err
    assert json.loads(out)["status"][0]["level"] == 1

    code, out, err = _run_while_spinning(
        ros_node, ["echo", "/test_echo_diag", "--once", "--field", "status.0.values.3.value"]
    )
    assert code == 0 and out.strip().splitlines()[0] == "v3", (out, err)
    code, out, err = _run_while_spinning(
        ros_node, ["echo", "/test_echo_diag", "--once", "--field", "status.0.levl"]
    )
    assert code == 2 and "levl" in err and "level" in err and err.strip().count("\n") == 0


def test_echo_decodes_point_cloud_points(ros_node):
    from sensor_msgs.msg import PointCloud2

    from gamma_loc.mapping.protocol import voxel_array
    from msg_adapters.pointcloud import array_to_pointcloud2

    centres = np.array([[1.0, 2.0, 3.0], [0.5, 0.25, 0.125], [4.0, 4.5, 1.0], [2.0, 2.0, 2.0]])
    values = np.array([0.9, 0.75, 0.6, 0.55])
    pub = ros_node.create_publisher(PointCloud2, "/test_echo_voxels", latched_qos(1))
    pub.publish(array_to_pointcloud2(voxel_array(centres, values), frame_id="map"))
    code, out, err = _run_while_spinning(
        ros_node, ["echo", "/test_echo_voxels", "--once", "--points", "3", "--timeout", "60"]
    )
    assert code == 0, err
    doc = yaml.safe_load(out.split("\n---")[0])
    assert "data" not in doc and len(doc["points"]) == 3
    for point, c, v in zip(doc["points"], centres, values, strict=False):
        assert [point["x"], point["y"], point["z"]] == pytest.approx(list(c))
        assert point["intensity"] == pytest.approx(v, rel=1e-6)


def test_echo_warns_about_a_topic_not_on_the_graph(ros_node):
    from sensor_msgs.msg import PointCloud2

    ros_node.create_publisher(PointCloud2, "/radiation_map/voxels", latched_qos(1))
    code, _out, err = _run_while_spinning(
        ros_node, ["echo", "/radiation_map/voxel", "--timeout", "8"]
    )
    assert code == 1
    warning = next(line for line in err.splitlines() if "warning" in line)
    assert "/radiation_map/voxel is not on the graph" in warning
    assert "/radiation_map/voxels" in warning


def test_hz_reports_the_rate(ros_node):
    from std_msgs.msg import String

    pub = ros_node.create_publisher(String, "/test_hz", 10)
    ros_node.create_timer(0.05, lambda: pub.publish(String(data="x")))
    code, out, err = _run_while_spinning(
        ros_node, ["hz", "/test_hz", "--duration", "6", "--json", "--timeout", "60"]
    )
    assert code == 0, err
    reports = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert reports, err
    last = reports[-1]
    # 20 Hz published; a loaded machine may deliver bursts, but not another order of magnitude
    assert 2.0 < last["rate_hz"] < 200.0 and last["window"] >= 2, last


def _latched_graph_offer():
    """What ``record`` stores for a latched topic: the graph reports no history depth."""
    from rosbags.interfaces import QosHistory

    from msg_adapters.bag import qos_to_bag

    return qos_to_bag(latched_qos(16))._replace(history=QosHistory.UNKNOWN, depth=0)


def _dwell_bag(path: Path, n: int = 20) -> Path:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from msg_adapters.bag import BagWriter

    with BagWriter(path) as bag:
        bag.add_topic("/gamma_camera/dwell", "diagnostic_msgs/msg/DiagnosticArray",
                      [_latched_graph_offer()])  # fmt: skip
        for i in range(n):
            msg = DiagnosticArray(status=[DiagnosticStatus(name=f"dwell {i}")])
            bag.write("/gamma_camera/dwell", msg, 1_000_000_000 + i * 10_000_000)
        bag.write("/odom_like", _diagnostics(), 1_500_000_000)
    return path


def test_bag_info_lists_topics_counts_and_span(tmp_path):
    bag = _dwell_bag(tmp_path / "run.mcap")
    res = subprocess.run(
        [script_path("gamma-loc"), "bag", "info", str(bag), "--json"],
        capture_output=True, text=True, timeout=120, env=ros_env(),
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    info = json.loads(res.stdout)
    topics = {t["name"]: t for t in info["topics"]}
    assert topics["/gamma_camera/dwell"]["count"] == 20
    assert topics["/gamma_camera/dwell"]["type"] == "diagnostic_msgs/msg/DiagnosticArray"
    assert "transient_local" in topics["/gamma_camera/dwell"]["qos"][0]
    assert info["messages"] == 21 and info["duration_s"] == pytest.approx(0.5)
    res = subprocess.run(
        [script_path("gamma-loc"), "bag", "info", str(tmp_path / "none.mcap")],
        capture_output=True, text=True, timeout=120, env=ros_env(),
    )  # fmt: skip
    assert res.returncode == 2 and "none.mcap" in res.stderr


def test_play_keeps_the_latched_depth_and_says_so_once(ros_node, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray

    bag = _dwell_bag(tmp_path / "dwells.mcap")
    args = ["play", bag, "--linger", "120", "--delay", "0.5"]
    with ConsoleProcess("gamma-loc", args) as play:
        assert play.wait_for_output("end of bag", 120), play.output()[-3000:]
        got: list = []  # a late subscriber, as the mapper's latched depth-16 inbound
        ros_node.create_subscription(
            DiagnosticArray, "/gamma_camera/dwell", got.append, latched_qos(16)
        )
        spin_until(ros_node, lambda: len(got) >= 16, 30)
        spin_until(ros_node, lambda: False, 1.0)  # any extra latched sample would arrive now
        out = play.output()
        play.stop()
        out = play.output()
    assert len(got) == 16, (len(got), out[-2000:])
    assert [m.status[0].name for m in got] == [f"dwell {i}" for i in range(4, 20)]
    assert "depth 16" in out and "[play] [play]" not in out and "passes" not in out, out


@pytest.fixture
def mapper(tmp_path):
    args = [
        "--ros-args",
        "-p", f"snapshot_path:={tmp_path / 'map.npz'}",
        "-p", "restore:=false",
    ]  # fmt: skip
    with ConsoleProcess("radiation_mapper", args) as proc:
        assert proc.wait_for_output("[radiation_mapper]", 120), proc.output()[-3000:]
        yield proc


def _cli(args, timeout=120):
    return subprocess.run(
        [script_path("gamma-loc"), *map(str, args)],
        capture_output=True, text=True, timeout=timeout, env=ros_env(),
    )  # fmt: skip


def test_param_list_get_set_and_service_call(mapper, tmp_path):
    res = _cli(["param", "list", "/radiation_mapper", "--timeout", "60"])
    assert res.returncode == 0, res.stderr
    assert "  publish_threshold: 0.5" in res.stdout and "voxel_size" in res.stdout
    assert "(read-only)" in res.stdout

    res = _cli(["param", "set", "/radiation_mapper", "publish_threshold", "0.75"])
    assert res.returncode == 0, res.stderr
    res = _cli(["param", "get", "/radiation_mapper", "publish_threshold"])
    assert res.returncode == 0 and res.stdout.strip() == "0.75", (res.stdout, res.stderr)

    res = _cli(["param", "set", "/radiation_mapper", "publish_threshold", "7"])
    assert res.returncode == 1 and "publish_threshold" in res.stderr and "range" in res.stderr
    assert res.stderr.strip().count("\n") == 0
    res = _cli(["param", "get", "/radiation_mapper", "publish_treshold"])
    assert res.returncode == 2 and "did you mean publish_threshold" in res.stderr, res.stderr
    res = _cli(["param", "get", "/radiation_maper", "mode", "--timeout", "5"])
    assert res.returncode == 1 and "did you mean /radiation_mapper" in res.stderr, res.stderr

    res = _cli(["service", "call", "/radiation_mapper/save", "--timeout", "60"])
    assert res.returncode in (0, 1), res.stderr
    reply = yaml.safe_load(res.stdout)
    assert set(reply) == {"success", "message"} and (res.returncode == 0) == reply["success"]
    res = _cli(["service", "call", "/radiation_mapper/reset", "--timeout", "60"])
    assert res.returncode == 0 and yaml.safe_load(res.stdout)["success"] is True, res.stdout
    res = _cli(["service", "call", "/radiation_mapper/sav", "--timeout", "5"])
    assert res.returncode == 1 and "did you mean /radiation_mapper/save" in res.stderr


def test_commands_are_listed_in_help():
    res = _cli(["--help"], timeout=60)
    for name in ("hz", "bag", "param", "service", "view"):
        assert f"  {name} " in res.stdout, name


def test_record_of_a_topic_nobody_publishes_fails(tmp_path):
    bag = tmp_path / "typo.mcap"
    res = _cli(["record", bag, "--topics", "/nosuch", "--duration", "3"], timeout=120)
    assert res.returncode == 1, res.stderr
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("gamma-loc record: error: never published: /nosuch"), last
