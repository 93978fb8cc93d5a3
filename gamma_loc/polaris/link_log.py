"""What the camera driver logs about its link (no ROS): an info line on every connect and
reconnect, a warning when the link drops, and a throttled warning, with the reason and the
number of retries, for as long as the camera has never connected or stays disconnected.

``/diagnostics`` has the same facts, but a newcomer reads the console first: ``gamma-loc up
--tcp 127.0.0.1:1`` must say within seconds that nothing answers, and keep saying it.
"""

from __future__ import annotations

from gamma_loc.polaris.transport import TransportStatus

INFO, WARNING = "info", "warning"


class LinkLog:
    """Feed :meth:`update` a status snapshot now and then; it returns ``(level, line)`` pairs.

    ``first_warning_s``: how long a link may be down (or still connecting) before the first
    warning; ``every_s``: the throttle between warnings while it stays down; ``started``: when
    the transport started (same clock as ``now``).
    """

    def __init__(
        self, first_warning_s: float = 2.0, every_s: float = 10.0, started: float | None = None
    ) -> None:
        self.first_warning_s = float(first_warning_s)
        self.every_s = float(every_s)
        self._connects = 0
        self._disconnects = 0
        self._failures_at_connect = 0
        self._down_since = started  # None: from the first snapshot
        self._last_warning: float | None = None

    def update(self, st: TransportStatus, now: float) -> list[tuple[str, str]]:
        out: list[tuple[str, str]] = []
        if self._down_since is None:
            self._down_since = now  # the first snapshot: the link has not been seen up yet
        if st.connects > self._connects:
            again = "re" if self._connects else ""
            down = now - self._down_since
            retries = st.connect_failures - self._failures_at_connect
            out.append(
                (INFO, f"{st.endpoint}: {again}connected (generation {st.generation}, "
                 f"after {down:.1f} s and {retries} failed attempts)")
            )
            self._connects, self._failures_at_connect = st.connects, st.connect_failures
            self._last_warning = None
        if st.disconnects > self._disconnects:
            self._disconnects = st.disconnects
            if st.state != "connected":
                self._down_since, self._last_warning = now, now
                out.append((WARNING, f"{st.endpoint}: link lost: {st.last_error or st.state}"))
        if st.state in ("connected", "finished", "stopped"):
            if st.state == "connected":
                self._down_since = now
            return out
        down = now - self._down_since
        due = self._last_warning is None or now - self._last_warning >= self.every_s
        retries = st.connect_failures - self._failures_at_connect
        if due and (down >= self.first_warning_s or retries > 0):
            what = "disconnected" if self._connects else "not connected yet"
            reason = st.last_error or "no answer yet"
            out.append(
                (WARNING, f"{st.endpoint}: {what} for {down:.1f} s, {retries} retries so far, "
                 f"still retrying: {reason}")
            )
            self._last_warning = now
        return out
