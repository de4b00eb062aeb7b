"""The mission's garbage collection: full collections only when the loop asks, settings restored after."""

from __future__ import annotations

import gc

from explorer.slack_gc import SlackCollector


def test_full_collections_come_only_from_the_loop_and_settings_are_restored() -> None:
    before = gc.get_threshold()
    collector = SlackCollector(full_every=3)
    collector.start()
    try:
        assert gc.get_freeze_count() > 0  # what existed at the start is out of the collector's sight
        assert gc.get_threshold()[:2] == before[:2] and gc.get_threshold()[2] > 10**8
        full = gc.get_stats()[2]["collections"]
        for _ in range(50_000):  # plenty of young collections, which stay automatic
            a: list = []
            a.append(a)  # a reference cycle: only the collector frees it
        assert gc.get_stats()[2]["collections"] == full  # no automatic full collection
        for _ in range(7):
            collector.after_cycle()
        assert collector.full_collections == 2 and gc.get_stats()[2]["collections"] == full + 2
    finally:
        collector.stop()
    assert gc.get_threshold() == before and gc.get_freeze_count() == 0
    collector.stop()  # twice is harmless
