"""The camera simulator: Cs-137 spectrum, inverse square and air, shielding, rates, list-mode
contract (ids, times, order within events), truth, moving camera, background."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.sim_scenarios import ROOM_CS137_PLANAR
from scipy.stats import chi2

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.listmode import event_energies, event_slices
from gamma_loc.physics.compton import compton_edge
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.physics.materials import get_material
from gamma_loc.sim.camera import TRUTH_DTYPE, CameraSimulator
from gamma_loc.sim.spectrum import compton_edge_position, peak_fwhm
from gamma_loc.sim.world import Box, PointSource, World

CS = 661.657
MU_AIR = get_material("air").linear_attenuation(CS)[0]


def cs137(distance_m=1.0, direction=(0, 0, 1), activity_uci=100.0, **world) -> World:
    pos = distance_m * np.asarray(direction, float) / np.linalg.norm(direction)
    return World([PointSource("Cs-137", activity_uci * UCI_TO_BQ, pos)], **world)


def window(hits, lo=CS - 15, hi=CS + 15) -> int:
    e = event_energies(hits)
    return int(np.count_nonzero((e > lo) & (e < hi)))


def test_cs137_spectrum_photopeak_and_compton_edge():
    sim = CameraSimulator(cs137(0.5), seed_or_rng=1)
    hits, truth = sim.simulate(np.eye(4), 300.0)
    e = event_energies(hits)
    peak, fwhm = peak_fwhm(e, 630.0, 690.0)
    assert peak == pytest.approx(661.7, abs=1.0)
    assert 0.008 <= fwhm / peak <= 0.016, fwhm / peak
    edge = compton_edge_position(e, 400.0, 560.0)
    assert edge == pytest.approx(compton_edge(CS), abs=8.0)  # 477.3 keV
    # sanity of the truth: full-energy events are the photopeak
    gamma = truth["energy"] == CS  # (the rest are Ba K x-rays, 32-36 keV)
    full = truth["full_energy"] & gamma
    assert np.mean(np.abs(e[full] - CS) < 15) > 0.995
    # (a few lose a sub-threshold pixel of < 25 keV and still land in the window)
    assert np.mean(np.abs(e[gamma & ~full] - CS) < 15) < 0.02


def test_inverse_square_and_air_attenuation_1_to_8_m():
    distances = np.array([1.0, 2.0, 4.0, 8.0])
    base_s = 1500.0  # ~ 23000 photopeak counts at each distance
    counts, exposure = [], []
    for k, d in enumerate(distances):
        sim = CameraSimulator(cs137(d), seed_or_rng=10 + k)
        counts.append(window(sim.simulate(np.eye(4), base_s * d * d)[0]))
        exposure.append(base_s * d * d)
    counts, exposure = np.array(counts, float), np.array(exposure)

    def chi2_p(model):
        expected_shape = exposure * model
        scale = counts.sum() / expected_shape.sum()
        expected = scale * expected_shape
        return chi2.sf(np.sum((counts - expected) ** 2 / expected), df=counts.size - 1)

    with_air = np.exp(-MU_AIR * distances) / distances**2
    assert chi2_p(with_air) > 1e-3, counts
    # the data have the power to see the air: 1/r^2 alone is rejected
    assert chi2_p(1.0 / distances**2) < 1e-4, counts


def test_five_cm_lead_brick_cuts_the_photopeak():
    brick = Box([-0.1, -0.1, 0.95], [0.1, 0.1, 1.0], "lead")  # 5 cm on the line of sight
    activity = 10_000.0  # 10 mCi, so that the shielded rate is measurable
    open_hits, _ = CameraSimulator(cs137(2.0, activity_uci=activity), 2).simulate(np.eye(4), 150)
    shielded_world = cs137(2.0, activity_uci=activity, obstacles=[brick])
    shielded_hits, _ = CameraSimulator(shielded_world, 3).simulate(np.eye(4), 150)
    n_open, n_shield = window(open_hits), window(shielded_hits)
    assert n_open > 30_000
    ratio = n_shield / n_open
    assert ratio < 0.01
    # and it is the uncollided transmission exp(-mu 5 cm) (~0.2 %), within Poisson statistics
    expected = get_material("lead").transmission(CS, 0.05)[0]
    assert abs(n_shield - expected * n_open) < 4 * np.sqrt(expected * n_open) + 1


@pytest.mark.parametrize("direction", [(0, 0, 1), (1, 0, 0), (1, -1, 0.5)])
def test_incident_rate_matches_the_monte_carlo(direction):
    world = cs137(1.0, direction)
    sim = CameraSimulator(world, seed_or_rng=4)
    duration = 300.0
    sim.simulate(np.eye(4), duration)
    expected = sim.incident_rate(np.eye(4), gamma_only=False)
    measured = sim.photons_entered
    assert abs(measured - expected * duration) < 4 * np.sqrt(expected * duration)
    # Q0: photons/s on the crystal at 1 m, orientation average 5 cm^2
    q0 = sim.q0(0)
    assert q0 == pytest.approx(100 * UCI_TO_BQ * 0.851 * 5e-4 / (4 * np.pi), rel=1e-9)


def test_listmode_contract_ids_times_and_order():
    sim = CameraSimulator(cs137(0.5), seed_or_rng=5)
    h1, t1 = sim.simulate(np.eye(4), 20.0, t0=100.0)
    h2, t2 = sim.simulate(np.eye(4), 20.0, t0=120.0)
    assert t1.dtype == TRUTH_DTYPE
    ids = np.concatenate([t1["event"], t2["event"]])
    assert np.all(np.diff(ids) == 1) and ids[0] == 0  # unique and increasing across calls
    for hits, truth, t0 in ((h1, t1, 100.0), (h2, t2, 120.0)):
        starts, counts = event_slices(hits)
        np.testing.assert_array_equal(hits["event"][starts], truth["event"])
        np.testing.assert_array_equal(counts, truth["n_hits"])
        assert np.all(np.diff(hits["event"]) >= 0)
        t = hits["t"][starts]
        assert np.all(np.diff(t) >= 0) and t0 <= t.min() and t.max() < t0 + 20.0
        assert np.all(hits["t"] == np.repeat(t, counts))
    # event times are a Poisson process: counts per 0.1 s have variance = mean
    t = np.concatenate([h1["t"][event_slices(h1)[0]], h2["t"][event_slices(h2)[0]]])
    per_bin = np.histogram(t, bins=np.arange(100.0, 140.0 + 1e-9, 0.1))[0]
    dispersion = per_bin.var(ddof=1) / per_bin.mean()
    assert abs(dispersion - 1) < 4 * np.sqrt(2 / (per_bin.size - 1))
    # hits of an event come in a random order: the first interaction is listed first in ~half
    # of the 2-hit events (it would be always if the simulator leaked the time order)
    two = t1[t1["n_hits"] == 2]
    first_listed_first = np.mean(two["order"][:, 0] == 0)
    assert abs(first_listed_first - 0.5) < 4 * np.sqrt(0.25 / two.size)
    assert np.all(two["order"][:, :2].sum(axis=1) == 1) and np.all(two["order"][:, 2:] == -1)


def test_seeded_runs_are_reproducible():
    a, ta = CameraSimulator(cs137(1.0), 7).simulate(np.eye(4), 5.0)
    b, tb = CameraSimulator(cs137(1.0), 7).simulate(np.eye(4), 5.0)
    c, _ = CameraSimulator(cs137(1.0), 8).simulate(np.eye(4), 5.0)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ta, tb)
    assert a.size != c.size or not np.array_equal(a, c)


def test_truth_direction_points_at_the_source_in_the_camera_frame():
    source = np.array([3.0, 1.0, 0.5])
    pose = make_pose([1.0, 2.0, 0.3], rpy_to_matrix(0.3, -0.2, 1.1))
    sim = CameraSimulator(World([PointSource("Cs-137", 50 * UCI_TO_BQ, source)]), 6)
    _, truth = sim.simulate(pose, 30.0)
    expect = pose[:3, :3].T @ (source - pose[:3, 3])
    dist = np.linalg.norm(expect)
    angle = np.arccos(np.clip(truth["direction"] @ (expect / dist), -1, 1))
    assert truth.size > 100
    assert angle.max() <= np.arcsin(0.0161 / dist) + 1e-9  # inside the crystal's cone


def test_moving_camera_sees_the_source_where_it_is_at_each_time():
    source = np.array([0.0, 0.0, 1.0])
    speed = 0.5  # m/s along x, camera looking up (+z towards the source at t = 0)

    def pose(t):
        return make_pose([-1.0 + speed * t, 0.0, 0.0])

    sim = CameraSimulator(World([PointSource("Cs-137", 500 * UCI_TO_BQ, source)]), 9)
    hits, truth = sim.simulate(pose, 4.0, t0=0.0)
    t = hits["t"][event_slices(hits)[0]]
    expect = source[None, :] - np.stack([pose(x)[:3, 3] for x in t])
    expect /= np.linalg.norm(expect, axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(truth["direction"] * expect, axis=1), -1, 1)))
    # pose sampled every 50 ms (2.5 cm of travel) plus the cone: well below 3 deg
    assert truth.size > 200 and angle.max() < 3.0
    # the direction really sweeps: from about +45 deg to -45 deg off the zenith along x
    early, late = truth["direction"][t < 0.5, 0].mean(), truth["direction"][t > 3.5, 0].mean()
    assert early > 0.5 and late < -0.5
    # rate follows the distance: more events near t = 2 s (overhead) than at the ends
    assert np.sum(np.abs(t - 2.0) < 0.5) > 1.5 * np.sum(t < 0.5)


def test_background_rate_and_isotropy():
    world = World([], background_cps=20.0)
    sim = CameraSimulator(world, 12)
    hits, truth = sim.simulate(np.eye(4), 200.0)
    assert abs(truth.size - 4000) < 4 * np.sqrt(4000)
    assert np.all(truth["source"] == -1)
    assert np.linalg.norm(truth["direction"].mean(axis=0)) < 0.06
    e = event_energies(hits)
    assert e.min() >= 25.0 and np.count_nonzero(np.abs(e - 1460.8) < 10) > 10  # K-40 line


def test_two_interaction_photopeak_rate_is_in_the_literature_range():
    # 100 uCi Cs-137 at 1 m face-on: two-interaction full-energy events, literature 3-7 /s
    sim = CameraSimulator(cs137(1.0), 21)
    hits, _ = sim.simulate(np.eye(4), 300.0)
    e = event_energies(hits)
    _, n = event_slices(hits)
    rate = np.count_nonzero((np.abs(e - CS) < 12) & (n == 2)) / 300.0
    assert 3.0 <= rate <= 7.0, rate


# --- the sim-camera process following late odometry ---------------------------------------------


@pytest.mark.ros
def test_sim_camera_poses_each_interval_where_the_robot_was_with_late_odometry(ros_node, tmp_path):
    """A robot near the source that moves far away at ``t_switch``, its odometry arriving 3 s
    of sim time after its stamps (a loaded graph at 10x lags like that): the served events of
    the 3 s after the switch must come from the far pose, not from the newest odometry the
    camera has (still the near one)."""
    import socket

    from nav_msgs.msg import Odometry
    from ros_harness import ConsoleProcess, spin_until
    from rosgraph_msgs.msg import Clock

    from gamma_loc.cli.sim_camera import SERVED_TOPIC
    from gamma_loc.polaris.recording import load_hits
    from msg_adapters.stamps import from_sec, to_sec
    from msg_adapters.transforms import matrix_to_odometry

    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(ROOM_CS137_PLANAR)
    served_path = tmp_path / "served.plm"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:  # a port nobody reads
        sink.bind(("127.0.0.1", 0))
        port = sink.getsockname()[1]
        lag, t0 = 3.0, 1000.0
        near, far = make_pose([1.5, 1.0, 0.5]), make_pose([5.5, 5.5, 0.5])
        state = {"t": t0, "switch": np.inf, "run": False}
        clock_pub = ros_node.create_publisher(Clock, "/clock", 10)
        odom_pub = ros_node.create_publisher(Odometry, "/odom", 50)

        def tick():
            if state["run"]:
                state["t"] += 0.05 * 5.0  # /clock at 5x real time, 20 Hz
            clock_pub.publish(Clock(clock=from_sec(state["t"])))
            stamp = state["t"] - lag  # this odometry arrives `lag` after its stamp
            pose = far if stamp >= state["switch"] else near
            odom_pub.publish(matrix_to_odometry(pose, stamp=from_sec(stamp)))

        ros_node.create_timer(0.05, tick)
        served_until: list[float] = []  # the camera's own /sim_camera/served (its stream's end)
        ros_node.create_subscription(
            Clock, SERVED_TOPIC, lambda m: served_until.append(to_sec(m.clock)), 10
        )
        args = ["sim-camera", "--scenario", str(scenario), "--use-sim-time"]
        args += ["--udp", f"127.0.0.1:{port}", "--duration", "120"]
        args += ["--record-served", str(served_path)]
        with ConsoleProcess("gamma-loc", args) as sim:
            # "serving" is printed before DDS discovery: time starts once the camera reports
            # it has our /clock, and the switch comes once its stream is flowing (a second
            # served), so that there are seconds of events on each side however slow both are.
            assert spin_until(ros_node, lambda: served_until, 300), sim.output()
            state["run"] = True
            assert spin_until(ros_node, lambda: served_until[-1] > t0 + 1.0, 300), sim.output()
            t_switch = state["switch"] = state["t"] + 8.0
            assert spin_until(ros_node, lambda: served_until[-1] > t_switch + 4.0, 300), (
                sim.output()
            )
            assert sim.stop() == 0, sim.output()
            output = sim.output()
    served, _ = load_hits(served_path)
    starts, _ = event_slices(served)
    ev_t = served["t"][starts]
    assert ev_t.size and ev_t.max() > t_switch + 3.0, (ev_t.max() - t_switch, output)
    rate_near = np.count_nonzero((ev_t > t_switch - 5) & (ev_t < t_switch - 1)) / 4.0
    rate_after = np.count_nonzero((ev_t > t_switch + 0.5) & (ev_t < t_switch + 2.5)) / 2.0
    # near: ~0.5 m from the source, far: ~5.7 m (about 100x fewer events)
    assert rate_near > 10 * max(rate_after, 1.0), (rate_near, rate_after, output)
    assert "held for odometry up to" in output, output


class _ListSink:
    def __init__(self) -> None:
        self.batches: list[np.ndarray] = []

    def ready(self) -> bool:
        return True

    def send(self, data: bytes, hits: np.ndarray) -> bool:
        self.batches.append(hits)
        return True


def test_camera_server_serves_an_interval_once_the_pose_covers_it():
    """The server ends each served interval at the pose's end, serves the rest when the pose
    arrives, and serves past a pose stuck for ``pose_wait_s`` of wall time (at the last pose)."""
    import time

    from gamma_loc.listmode import HIT_DTYPE
    from gamma_loc.polaris.server import CameraServer

    asked: list[tuple[float, float]] = []

    def source(t0: float, t1: float) -> np.ndarray:
        asked.append((t0, t1))
        return np.zeros(0, HIT_DTYPE)

    clock = {"t": 100.0}
    pose = {"t": None}

    class Clock:
        def now(self):
            return clock["t"]

    server = CameraServer(
        source, _ListSink(), Clock(), pose_ready=lambda: pose["t"], pose_wait_s=3600.0
    )
    server.step()  # the first look only starts the clock
    clock["t"], pose["t"] = 102.0, 101.0
    server.step()
    assert asked == [(100.0, 101.0)]  # up to the pose, the rest held
    clock["t"] = 103.0
    server.step()
    assert asked == [(100.0, 101.0)]  # no new pose: nothing
    pose["t"] = 104.0
    server.step()
    assert asked[-1] == (101.0, 103.0) and server.held_s == pytest.approx(2.0)
    assert server.beyond_pose_s == 0.0
    # The pose stops (odometry gone): after pose_wait_s the interval ends at the clock.
    clock["t"] = 106.0
    server.step()
    assert asked[-1] == (103.0, 104.0)
    server.step()
    assert len(asked) == 3  # held within pose_wait_s
    server.pose_wait_s = 0.05
    deadline = time.monotonic() + 60.0
    while len(asked) == 3 and time.monotonic() < deadline:
        server.step()
        time.sleep(0.01)
    assert asked[-1] == (104.0, 106.0)
    assert server.beyond_pose_s == pytest.approx(2.0)  # 104 -> 106 at the last pose
    # Odometry back: held again where it ends; a clock leap skips, a held interval does not.
    clock["t"], pose["t"] = 107.0, 106.5
    server.step()
    assert asked[-1] == (106.0, 106.5)
    clock["t"], pose["t"] = 120.0, 121.0
    server.step()
    assert asked[-1] == (115.0, 120.0) and server.skipped_s == pytest.approx(8.5)
