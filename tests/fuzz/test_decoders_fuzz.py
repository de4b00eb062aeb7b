"""A short fuzz of every decoder of outside bytes (:mod:`explorer.fuzz_targets`), as CI can afford: random
bytes and mutations of each decoder's valid inputs. Whatever comes in, a decoder returns or raises one of
the project's own errors. The long, coverage-guided run is ``benchmarks/fuzz.py`` (atheris, 10^6 each).
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from explorer.fuzz_targets import TARGETS, run_one

_SEEDS = {name: target.seeds() for name, target in TARGETS.items()}


def _inputs(name: str) -> st.SearchStrategy[bytes]:
    """Random bytes, and the target's seeds with bytes overwritten, inserted, or cut off."""
    seeds = _SEEDS[name]

    @st.composite
    def mutated(draw: st.DrawFn) -> bytes:
        data = bytearray(draw(st.sampled_from(seeds)))
        for _ in range(draw(st.integers(1, 8))):
            pos = draw(st.integers(0, max(0, len(data) - 1)))
            op = draw(st.sampled_from(["set", "insert", "cut"]))
            if op == "set" and data:
                data[pos] = draw(st.integers(0, 255))
            elif op == "insert":
                data[pos:pos] = draw(st.binary(min_size=1, max_size=8))
            else:
                del data[pos:]
        return bytes(data)

    return st.one_of(st.binary(max_size=512), mutated())


@pytest.mark.parametrize("name", list(TARGETS))
def test_a_decoder_raises_nothing_but_the_project_s_own_errors(name: str) -> None:
    target = TARGETS[name]

    @settings(max_examples=150, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(_inputs(name))
    def run(data: bytes) -> None:
        run_one(target, data)

    for seed in _SEEDS[name]:
        run_one(target, seed)
    run()


#: Inputs the long run (benchmarks/fuzz.py) found to break a decoder's contract, kept once fixed.
FOUND = [
    ("map PGM", b"P2\n3 1\n25\n0" + b"1" * 40 + b" 1 1\n"),  # a value beyond int64: OverflowError, not ConfigError
]


@pytest.mark.parametrize("name, data", FOUND)
def test_an_input_the_long_fuzz_found_stays_fixed(name: str, data: bytes) -> None:
    run_one(TARGETS[name], data)
