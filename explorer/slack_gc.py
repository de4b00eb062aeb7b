"""Python's cyclic garbage collector, run in the cycle's slack rather than wherever an allocation trips it.

Why: a full (generation 2) collection walks every tracked object, so it grows with the mission: the
trajectory, the ground truth and the node memory all grow. Measured over 200 m of a 100 m x 100 m
building: three full collections, the longest 88 ms (under load), each landing in whatever cycle made the
allocation that triggered it, the control path included. Young collections (generations 0 and 1) stay
automatic: they walk only what was allocated since the last one, well under a millisecond. For the
mission, :class:`SlackCollector` moves everything that exists at its start out of the collector's sight
(``gc.freeze``), turns automatic full collections off, and :meth:`SlackCollector.after_cycle`, called
after the cycle's deferred work, makes one full collection every ``full_every`` cycles instead, in the
slack before the next SIP. On leaving, the collector's settings are as they were.
"""

from __future__ import annotations

import gc

#: A generation-2 threshold no mission reaches: automatic full collections off (CPython counts young
#: collections against it).
_NEVER = 1_000_000_000


class SlackCollector:
    """:meth:`start` before a control loop, :meth:`after_cycle` once a cycle, :meth:`stop` when it ends."""

    def __init__(self, full_every: int = 600) -> None:
        self.full_every = full_every
        self.full_collections = 0
        self._cycles = 0
        self._saved: tuple[int, int, int] | None = None

    def start(self) -> None:
        self._saved = gc.get_threshold()
        gc.collect()
        gc.freeze()
        gc.set_threshold(self._saved[0], self._saved[1], _NEVER)

    def after_cycle(self) -> None:
        """Count a cycle; every ``full_every`` cycles (a minute at 10 Hz by default) collect in full."""
        self._cycles += 1
        if self._cycles % self.full_every == 0:
            gc.collect()
            self.full_collections += 1

    def stop(self) -> None:
        """The collector's settings as they were, and the frozen objects back in its sight."""
        if self._saved is not None:
            gc.set_threshold(*self._saved)
            gc.unfreeze()
            self._saved = None
