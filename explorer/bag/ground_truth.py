"""An emulated robot's ground truth into a mission's bag, in the mission's map frame."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from explorer.bag.logger import BagLogger
from p3dx_driver.odometry.frames import between


class GroundTruthFeed:
    """An emulated robot's truth into a bag, moved into the mission's map frame (the robot's start pose):
    ``/ground_truth/odom`` as it accumulates and ``/ground_truth/collisions`` at the end. One feed for
    ``p3dx-explore --emulator`` and the campaign's lockstep runs, so both bags say the same thing.

    :param robot: the emulated robot (``ground_truth``, ``collision_events``, ``now``, ``true_pose``...).
    :param start: its start pose in the world frame.
    """

    def __init__(self, logger: BagLogger, robot: Any, start: tuple[float, float, float]) -> None:
        self.logger, self.robot, self.start = logger, robot, start
        self._seen = 0

    def poses(self) -> None:
        """Every truth sample not yet logged."""
        for sample in self.robot.ground_truth[self._seen:]:
            self._pose(sample)
        self._seen = len(self.robot.ground_truth)

    def resting_pose(self, sample: Any) -> None:
        """One more sample (a ``TruthSample``) after the last, where the robot came to rest, unless it is
        no later than the last one logged."""
        truth = self.robot.ground_truth
        if not truth or sample.t > truth[-1].t:
            self._pose(sample)

    def collisions(self) -> None:
        """Where every contact began."""
        for event in self.robot.collision_events:
            x, y, _ = between(self.start, (event.x, event.y, 0.0))
            self.logger.collision(replace(event, x=x, y=y))

    def _pose(self, sample: Any) -> None:
        x, y, yaw = between(self.start, (sample.x, sample.y, sample.yaw))
        self.logger.ground_truth(replace(sample, x=x, y=y, yaw=yaw))
