"""Messages lost on the way in, from the publisher's sequence numbers in rclpy's message info.

A subscription callback that takes two arguments gets a message-info dict whose
``publication_sequence_number`` counts the publisher's messages (rmw_fastrtps fills it; where the
middleware leaves it out, nothing is counted). A jump means messages the subscription never
handed over: overwritten in its ``depth``-deep queue while the executor was busy, or dropped on
the wire. The number goes back down when the publisher restarts; one publisher per topic is
assumed (two interleaved publishers would count each other's messages as gaps).
"""

from __future__ import annotations

from collections.abc import Mapping


class SequenceGaps:
    def __init__(self) -> None:
        self.last: int | None = None
        self.lost = 0  # messages missing so far
        self.restarts = 0  # the sequence went back (a new publisher)

    def add(self, info: Mapping | None) -> int:
        """Note one message's info; the messages missing just before it (0: none)."""
        seq = (info or {}).get("publication_sequence_number")
        if not isinstance(seq, int) or seq <= 0:
            return 0
        last, self.last = self.last, seq
        if last is None:
            return 0
        if seq <= last:
            self.restarts += 1
            return 0
        gap = seq - last - 1
        self.lost += gap
        return gap
