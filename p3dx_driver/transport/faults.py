"""Faults a real cable makes, injected at the byte boundary so every layer above meets them.

The lockstep link applies a :class:`FaultInjector` to each direction: it can split reads into small
chunks, drop or corrupt bytes, insert junk, or cut the link entirely (a pulled cable).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class FaultInjector:
    """Seeded, deterministic byte faults.

    :ivar drop_prob: probability that each byte is lost.
    :ivar flip_prob: probability that each byte has one random bit flipped.
    :ivar junk_prob: probability, per chunk, that a few random bytes are inserted before it.
    :ivar cut: while True, every byte in this direction is lost (the cable is out).
    :ivar garbage: while True, every byte is replaced by a random one (a device babbling, a wrong baud).
    """

    drop_prob: float = 0.0
    flip_prob: float = 0.0
    junk_prob: float = 0.0
    cut: bool = False
    garbage: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self.bytes_dropped = 0
        self.bytes_flipped = 0

    def apply(self, data: bytes) -> bytes:
        """The bytes that make it through."""
        if self.cut:
            self.bytes_dropped += len(data)
            return b""
        if self.garbage:
            self.bytes_flipped += len(data)
            return self._rng.integers(0, 256, len(data), dtype=np.uint8).tobytes()
        if not data or (self.drop_prob == 0 and self.flip_prob == 0 and self.junk_prob == 0):
            return data
        arr = np.frombuffer(data, dtype=np.uint8).copy()
        if self.flip_prob > 0:
            flips = self._rng.random(arr.size) < self.flip_prob
            bits = (1 << self._rng.integers(0, 8, arr.size)).astype(np.uint8)
            arr[flips] ^= bits[flips]
            self.bytes_flipped += int(flips.sum())
        if self.drop_prob > 0:
            keep = self._rng.random(arr.size) >= self.drop_prob
            self.bytes_dropped += int((~keep).sum())
            arr = arr[keep]
        out = arr.tobytes()
        if self.junk_prob > 0 and self._rng.random() < self.junk_prob:
            out = self._rng.integers(0, 256, int(self._rng.integers(1, 8)), dtype=np.uint8).tobytes() + out
        return out
