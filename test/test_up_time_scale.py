"""``gamma-loc up --sim --time-scale X`` at a scale above 2: the dwells get the camera's events.

At 10x the first dwells used to image 0 cones: the clock ran free while the graph started (the
simulated camera alone takes seconds to serve), so the robot's first dwells passed before any
event existed; and the clock's hold on lagging events stopped time, which stopped the driver's
publish timer (it runs on that clock), so each hold lasted its whole limit. The clock now
creeps until the first events reach the imager, and slows to real time instead of stopping.
"""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ros_harness import ConsoleProcess, spin_until
from sensor_msgs.msg import PointCloud2

from gamma_loc.nodes.common import latched_qos, reliable_qos
from gamma_loc.tooling.sim_clock import SIM_T0_S, GatedClock
from msg_adapters.dwell import dwell_statuses
from msg_adapters.events import pointcloud2_to_hits


def _dwells(records: list[DiagnosticArray]) -> list[dict[str, str]]:
    values = [{kv.key: kv.value for kv in s.values} for r in records for s in dwell_statuses(r)]
    return sorted(values, key=lambda v: int(v["dwell_id"]))


@pytest.mark.timeout(480)  # a start on a cold kernel cache under load: minutes
def test_up_sim_at_10x_images_its_first_dwells(ros_node):
    """No planner: the robot stays at its start, so every dwell runs its 60 s (demo_short's
    source gives ~130 cones there) -- 2 x 6 s of wall time once the clock runs. Before, the
    graph's start-up (seconds of wall time) passed as 10x that much simulated time: the first
    dwell began late, the camera later still, and on a loaded machine every dwell had 0 cones."""
    records: list[DiagnosticArray] = []
    first_event: list[float] = []

    def on_events(msg: PointCloud2) -> None:
        times = pointcloud2_to_hits(msg)["t"]
        if times.size and not first_event:
            first_event.append(float(times.min()))

    ros_node.create_subscription(DiagnosticArray, "/gamma_camera/dwell", records.append,
                                 latched_qos(16))  # fmt: skip
    ros_node.create_subscription(PointCloud2, "/gamma_camera/events", on_events, reliable_qos(100))
    argv = ["up", "--sim", "--scenario", "demo_short", "--time-scale", "10", "--no-planner"]
    with ConsoleProcess("gamma-loc", argv) as up:
        arrived = spin_until(ros_node, lambda: len(_dwells(records)) >= 2, timeout=300)
        assert arrived, up.output()[-4000:]
        assert up.stop() == 0, up.output()[-4000:]
        log = up.output()
    dwells = _dwells(records)
    cones = [int(d["imaged_events"]) for d in dwells]
    # Simulated time waits for the graph: the first dwell starts at the clock's start (robot
    # still for settle_time), the camera's events cover it from there (a few simulated seconds
    # of slack: the camera may join the creeping clock after the robot).
    start = float(dwells[0]["start"])
    assert start <= SIM_T0_S + 5.0, (start, cones, log[-4000:])
    assert first_event and first_event[0] <= start + 5.0, (first_event, start, log[-4000:])
    assert cones[0] >= 50 and cones[1] >= 50, (cones, log[-4000:])
    # the scenario's own node settings (extra.demo.nodes: min_cones 200) reached the live imager
    assert "dwell: settle 1.0 s, 200 cones or 60.0 s" in log, log[-4000:]


def test_clock_creeps_until_started_then_slows_but_never_stops_on_lagging_events():
    clock = GatedClock(scale=10.0, max_lead=3.0, max_hold=5.0, creep=0.05)
    clock.advance(20.0, 20.0)  # the graph starting: 20 s wall -> 1 s simulated
    assert clock.seconds == pytest.approx(SIM_T0_S + 1.0)
    clock.start()
    clock.advance(1.0, 21.0)
    assert clock.seconds == pytest.approx(SIM_T0_S + 11.0)
    clock.latest_event = clock.seconds - 5.0  # events 5 s behind: real time, not a stop
    clock.advance(1.0, 22.0)
    assert clock.seconds == pytest.approx(SIM_T0_S + 12.0)
    clock.latest_event = clock.seconds - 1.0  # caught up: full speed again
    clock.advance(1.0, 23.0)
    assert clock.seconds == pytest.approx(SIM_T0_S + 22.0)
