"""The one laser scan type every driver, emulated scanner, mapper and policy shares.

Ranges are metres in the laser's own frame (REP-103: +x forward, angles counter-clockwise). A reading
with no return is ``+inf`` (REP-117), never a driver's raw "no echo" code: an unconverted 0 would look
like an obstacle a few millimetres away.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Scan:
    """One sweep of a 2D scanner.

    :ivar stamp: clock time (s) at which the sweep was taken (its first beam).
    :ivar angles: beam angles (rad) in the laser frame, increasing, shape (B,).
    :ivar ranges: metres, ``+inf`` for no return, shape (B,).
    :ivar intensities: per-beam intensity in the scanner's own units, shape (B,) (zeros when unsupported).
    :ivar range_min: the scanner's minimum valid range (m).
    :ivar range_max: the scanner's maximum valid range (m).
    :ivar scan_time: seconds one full sweep takes.
    :ivar beam_times: seconds after ``stamp`` at which each beam was measured, shape (B,), or empty when
        the driver does not know (a sweeping scanner's beams span ``scan_time``; see
        :mod:`p3dx_driver.odometry.deskew`).
    """

    stamp: float
    angles: np.ndarray
    ranges: np.ndarray
    range_min: float
    range_max: float
    intensities: np.ndarray = field(default_factory=lambda: np.zeros(0))
    scan_time: float = 0.1
    beam_times: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        if self.angles.shape != self.ranges.shape:
            raise ValueError(f"angles {self.angles.shape} and ranges {self.ranges.shape} differ in shape")
        if self.beam_times.size and self.beam_times.shape != self.ranges.shape:
            raise ValueError(f"beam_times {self.beam_times.shape} and ranges {self.ranges.shape} differ in shape")
        if self.intensities.size == 0:
            object.__setattr__(self, "intensities", np.zeros_like(self.ranges))

    @cached_property
    def valid(self) -> np.ndarray:
        """Mask of beams that returned a finite range inside the scanner's limits. Computed once: the
        mission's cycle asked for it five times a scan (the arrays are never changed after the scan is made)."""
        return np.isfinite(self.ranges) & (self.ranges >= self.range_min) & (self.ranges <= self.range_max)

    @cached_property
    def end_points(self) -> np.ndarray:
        """The valid returns' end points (N, 2) in the laser frame, in beam order."""
        a, r = self.angles[self.valid], self.ranges[self.valid]
        return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
