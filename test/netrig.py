"""A two-host network in one machine: two network namespaces joined by a veth pair whose both
ends are shaped by a token bucket (``tc qdisc ... tbf``), for running the robot's nodes and the
base station's nodes as if on two hosts over a radio link of a few Mbit/s.

Needs root (``ip netns``); the kernel's ``netem`` is not assumed, so the link has a rate and a
queue but no loss or added delay. Addresses exist only inside the namespaces. Every name starts
with ``PREFIX`` and carries the creating process's pid, so ``remove_stale()`` can delete what a
killed run left behind without touching a live run's rig.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

PREFIX = "glrig"
SUBNET = "10.213.7"  # /24 on the veth, inside the namespaces only


def available() -> str | None:
    """None if a rig can be built here, else why not."""
    if os.geteuid() != 0:
        return "needs root (ip netns)"
    if shutil.which("ip") is None or shutil.which("tc") is None:
        return "needs iproute2 (ip, tc)"
    return None


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=30)


def rig_namespaces() -> list[str]:
    out = _ip("netns", "list", check=False).stdout
    return [ln.split()[0] for ln in out.splitlines() if ln.startswith(PREFIX + "-")]


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale() -> list[str]:
    """Delete rig namespaces whose creator is gone (a run killed before its finalizer ran).
    Deleting a namespace deletes the veth end inside it, and with it the pair."""
    removed = []
    for name in rig_namespaces():
        m = re.fullmatch(rf"{PREFIX}-(\d+)-\w+", name)
        if m and _pid_alive(int(m.group(1))) and int(m.group(1)) != os.getpid():
            continue
        _ip("netns", "delete", name, check=False)
        removed.append(name)
    return removed


@dataclass
class Host:
    namespace: str
    device: str
    address: str

    def exec_prefix(self) -> list[str]:
        """argv prefix that runs a command inside this host's namespace (ip execs it: the
        command keeps the caller's environment, pid and process group)."""
        return ["ip", "netns", "exec", self.namespace]

    def counters(self) -> dict[str, int]:
        """Bytes and packets through this end of the link, and what its qdisc dropped."""
        shown = _ip("-n", self.namespace, "-s", "-j", "link", "show", self.device).stdout
        link = json.loads(shown)
        stats = link[0]["stats64"]
        qdisc = subprocess.run(
            ["tc", "-n", self.namespace, "-s", "-j", "qdisc", "show", "dev", self.device],
            capture_output=True, text=True, check=True, timeout=30,
        ).stdout  # fmt: skip
        drops = sum(int(q.get("drops", 0)) for q in json.loads(qdisc or "[]"))
        return {
            "tx_bytes": int(stats["tx"]["bytes"]),
            "rx_bytes": int(stats["rx"]["bytes"]),
            "tx_packets": int(stats["tx"]["packets"]),
            "qdisc_drops": drops,
        }


@dataclass
class NetRig:
    """``robot`` and ``base``, one veth pair between them at ``rate_mbit`` each way."""

    rate_mbit: float
    tag: str = "0"
    robot: Host = field(init=False)
    base: Host = field(init=False)

    def __post_init__(self) -> None:
        pid = os.getpid()
        self.robot = Host(f"{PREFIX}-{pid}-robot{self.tag}", f"glr{pid % 100000}r", f"{SUBNET}.1")
        self.base = Host(f"{PREFIX}-{pid}-base{self.tag}", f"glr{pid % 100000}b", f"{SUBNET}.2")

    def up(self) -> NetRig:
        try:
            self._build()
        except BaseException:
            self.down()
            raise
        return self

    def _build(self) -> None:
        r, b = self.robot, self.base
        for host in (r, b):
            _ip("netns", "add", host.namespace)
        _ip("link", "add", r.device, "netns", r.namespace, "type", "veth",
            "peer", "name", b.device, "netns", b.namespace)  # fmt: skip
        # A token bucket on each end: rate, a burst of a few MTU and a bounded queue (latency).
        rate = f"{self.rate_mbit:g}mbit"
        for host in (r, b):
            ns = ("-n", host.namespace)
            _ip(*ns, "link", "set", "lo", "up")
            _ip(*ns, "addr", "add", f"{host.address}/24", "dev", host.device)
            _ip(*ns, "link", "set", host.device, "up", "multicast", "on")
            # DDS discovery multicast leaves by the veth (no default route in the namespace).
            _ip(*ns, "route", "add", "224.0.0.0/4", "dev", host.device)
            subprocess.run(
                ["tc", *ns, "qdisc", "add", "dev", host.device, "root", "tbf",
                 "rate", rate, "burst", "32kbit", "latency", "400ms"],
                capture_output=True, text=True, check=True, timeout=30,
            )  # fmt: skip

    def down(self) -> None:
        for host in (self.robot, self.base):
            with contextlib.suppress(subprocess.SubprocessError, OSError):
                _ip("netns", "delete", host.namespace, check=False)

    def exists(self) -> bool:
        names = set(rig_namespaces())
        return self.robot.namespace in names or self.base.namespace in names

    def links_left(self) -> list[str]:
        """Veth ends of this rig still visible in the root namespace (none should be)."""
        out = _ip("-o", "link", "show", check=False).stdout
        return [d for d in (self.robot.device, self.base.device) if f" {d}@" in out or
                f" {d}:" in out]  # fmt: skip


FLOW_CONTROL_PROFILE = Path(__file__).resolve().parents[1] / "config" / "fastdds_link.xml"


def discovery_env(rig: NetRig, mode: str = "subnet", flow_control: bool = True) -> dict[str, str]:
    """The environment a node on either host needs (docs/ros.md, "Two hosts"): discovery
    beyond localhost; the link's flow control (``config/fastdds_link.xml``: paced asynchronous
    writers); and, for the rig only, UDP only (Fast DDS would otherwise pick shared memory
    between two processes of one machine, and the traffic would bypass the link)."""
    env = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    if flow_control:
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FLOW_CONTROL_PROFILE)
        env["RMW_FASTRTPS_PUBLICATION_MODE"] = "AUTO"
    if mode == "subnet":
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
        env.pop("ROS_STATIC_PEERS", None)
    else:  # static peers: unicast discovery only, no multicast needed
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["ROS_STATIC_PEERS"] = f"{rig.robot.address};{rig.base.address}"
    return env
