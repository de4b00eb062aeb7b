"""The one record of where a robot truly was, whoever knows it: our emulator, or a simulator's SIMSTAT."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class TruthSample:
    """The robot's true state at one SIP, for evaluation: what every claim in a report is checked against.

    Poses are in the world of whoever knows the truth (m, rad); ``v``, ``w`` and ``stalled`` are the true
    motion where the emulator knows it, the SIP's where a simulator reports only the pose.
    """

    t: float
    x: float
    y: float
    yaw: float
    v: float
    w: float
    stalled: bool
