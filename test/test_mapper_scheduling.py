"""The mapper runner skips update periods while an update runs, says so, and never queues."""

from __future__ import annotations

import threading
import time

from gamma_loc.mapping.protocol import UpdateReport
from gamma_loc.mapping.runner import MapperRunner

DEADLINE_S = 60.0


class SlowCore:
    """A core whose update blocks until released (stands for a long reconstruction)."""

    def __init__(self) -> None:
        self.dirty = True
        self.unsaved = False
        self.release = threading.Event()
        self.started = threading.Event()
        self.updates = 0

    def update(self) -> UpdateReport:
        self.updates += 1
        self.dirty = False
        self.started.set()
        self.release.wait(DEADLINE_S)
        return UpdateReport(changed=False, summary="ok")

    def close(self) -> None:
        pass


class Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, msg: str) -> None:
        self.lines.append(msg)

    warning = error = info


def _wait(cond) -> bool:
    end = time.monotonic() + DEADLINE_S
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_periods_during_an_update_are_skipped_with_a_reason_and_do_not_queue():
    core, log = SlowCore(), Log()
    runner = MapperRunner(core, None, log)
    runner.start()
    runner.tick()
    assert core.started.wait(DEADLINE_S)
    core.dirty = True  # new input arrives while the update runs
    for _ in range(5):
        runner.tick()
    skipped = [ln for ln in log.lines if "update period skipped" in ln]
    assert len(skipped) == 1 and runner.skipped_periods == 5
    core.release.set()
    assert _wait(lambda: any("5 update period(s) skipped" in ln for ln in log.lines))
    assert _wait(lambda: not runner.busy)
    runner.tick()  # the input that came in meanwhile: one more update, not five
    assert _wait(lambda: core.updates == 2 and not runner.busy)
    runner.close()
    assert core.updates == 2


def test_each_update_logs_its_duration_and_the_close_summarises_them():
    core, log = SlowCore(), Log()
    core.release.set()  # updates return at once
    runner = MapperRunner(core, None, log)
    runner.start()
    for n in (1, 2, 3):
        core.dirty = True
        runner.tick()
        assert _wait(lambda n=n: core.updates == n and not runner.busy)
        assert _wait(lambda n=n: any(f"update {n} took" in ln for ln in log.lines))
    lines = [ln for ln in log.lines if " took " in ln]
    assert "after the previous one" not in lines[0]
    assert all("after the previous one" in ln and "map unchanged" in ln for ln in lines[1:])
    said = runner.close()
    assert "updates: 3 updates" in said and "apart" in said, said
    assert runner.times.count == 3 and len(runner.times.intervals) == 2
