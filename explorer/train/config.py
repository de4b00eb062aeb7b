"""Every knob of the batch simulator, the reward and TD3, as frozen dataclasses saved with each run.

Defaults are the configuration of the shipped model (``p3dx-train`` with no options and the seed recorded
in the model card trains it again: the same recipe, not the same bytes; see models/README.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from typing import Any

from explorer.policy import state as contract
from p3dx_driver.params import KNOWN_ROBOTS
from p3dx_driver.sim.footprint import Footprint


@dataclass(frozen=True)
class SimConfig:
    """The batch simulator: robot, scanner, episodes, worlds."""

    @property
    def footprint(self) -> Footprint:
        """The colliding body, from the robot's parameters."""
        return KNOWN_ROBOTS[self.robot_subclass].footprint

    n_envs: int = 128
    """Environments stepped together in one numpy state."""
    dt_s: float = 0.1
    """Control period (s): one policy action per SIP cycle, as GDAE's 0.1 s Gazebo step."""
    substeps: int = 10
    """Kinematic sub-steps per control period: 10 x 0.01 s, the emulator's physics_dt."""
    latency_steps: int = 1
    """Actions take effect this many control periods after they were chosen (0 or 1)."""
    trans_accel_m_s2: float = 0.3
    """Translational acceleration = deceleration limit (m/s^2): ARCOS/MotionLimits working value."""
    rot_accel_rad_s2: float = math.radians(100.0)
    """Rotational acceleration = deceleration limit (rad/s^2): ARCOS/MotionLimits working value."""
    robot_subclass: str = "p3dx-sh"
    """The robot whose footprint collides (p3dx_driver.params): the same polygon the emulator's truth, the
    planner and the supervisor use (P3-DX: 0.425 m wide, 0.21 m ahead of the turning centre, 0.301 m behind)."""
    laser_x_m: float = 0.021
    """Laser mount ahead of base_link (m), from the p3dx-sh params file."""
    beams_per_rev: int = 360
    """Angular resolution of the simulated scanner (beams per 360 deg): an RPLIDAR A1/A2 in its 1 deg mode.
    Only the front 180 deg (181 beams, -90..+90 deg inclusive) are cast: that is all the state reads."""
    cast_range_m: float = contract.MAX_RANGE_M
    """Rays are cast this far (m); beyond it a beam is a no-return. The state clips at the same value, so a
    longer cast would change nothing the policy sees."""
    range_noise_std_m: float = 0.02
    """Gaussian range noise (m, 1 sigma); RPLIDAR A1 quotes <1 % of range below 3 m."""
    dropout_prob: float = 0.02
    """Probability that a beam reports no return (+inf), independently per beam and scan."""
    max_steps: int = 300
    """Episode time limit in control periods (30 s); reaching it is a truncation, not a terminal."""
    goal_tolerance_m: float = 0.3
    """Success when base_link is within this distance of the waypoint (GDAE/IR-SIM's 0.3 m)."""
    goal_distance_m: tuple[float, float] = (1.0, 5.0)
    """Range of start-to-waypoint distances (m): GDAE's waypoints lie within about 5 m."""
    endpoint_clearance_m: float = 0.4
    """Start and waypoint cells keep at least this much clearance (m) to walls."""
    visibility_margin_m: float = 0.1
    """The waypoint is in line of sight from the start along three parallel rays this far apart (m), as the
    planner's look-ahead hands them over; start and waypoint also share a traversable component."""
    n_people_max: int = 4
    """Walking people (0.25 m discs) per world: 0..n_people_max, 0.4-1.2 m/s out-and-back; they pause rather
    than come within 0.3 m of the robot (batch_sim.PERSON_YIELD_GAP_M), so a contact is the robot's move."""
    world_size_m: tuple[float, float, float, float] = (6.0, 12.0, 5.0, 10.0)
    """Cave world interiors: width in [w0, w1] m, height in [h0, h1] m (the offices draw the same range,
    :func:`p3dx_driver.sim.buildings.training_params`)."""
    cave_every: int = 4
    """Every cave_every-th procedural world is an irregular "cave" (smoothed random blobs) instead of an office;
    0 for offices only."""
    pairs_per_world: int = 1024
    """Start/waypoint pairs precomputed per world (resets draw from this pool)."""


@dataclass(frozen=True)
class RewardConfig:
    """Eq. (4) of the paper plus documented shaping."""

    goal: float = 100.0
    """Terminal reward for reaching the waypoint (eq. 4)."""
    collision: float = -100.0
    """Terminal reward for contact with a wall or a person (eq. 4)."""
    v_weight: float = 1.0
    """Per-step term ``v_weight * v`` with the commanded v in m/s (eq. 4: r = v - |w|)."""
    w_weight: float = 1.0
    """Per-step term ``-w_weight * |w|`` with the commanded w in rad/s (eq. 4)."""
    obstacle_threshold_m: float = 1.0
    """Shaping r3 (DRL-robot-navigation / IR-SIM): ``-obstacle_weight * (threshold - d_min)`` when the nearest
    sector range d_min is below this (m)."""
    obstacle_weight: float = 0.5
    """Weight of the r3 obstacle term."""
    body_margin_m: float = 0.04
    """Shaping: the clearance (m) the whole footprint should keep from walls and people, rear corners included."""
    body_margin_weight: float = 4.0
    """Penalty per step that ends with a wall or a person within ``body_margin_m`` of the footprint. A
    collision teaches once per episode; the near misses before it teach every step, all round the polygon
    (the rear corners too, which the front scan does not show). It cut the collisions in 2000 unseen
    episodes from 3.5 % to 2.5-2.9 % (three seeds). 0.04 m leaves a 0.65 m door passable without it
    (0.11 m each side of the 0.425 m body)."""
    progress_weight: float = 5.0
    """Shaping: ``progress_weight * (d_prev - d_now)`` per step, metres of approach to the waypoint. It is a
    potential difference (undiscounted), so over an episode it sums to the net approach and mostly speeds up
    credit assignment rather than changing what is optimal."""


@dataclass(frozen=True)
class TD3Config:
    """TD3 (Fujimoto et al. 2018) hyper-parameters."""

    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer widths of the actor and of each critic (ReLU)."""
    actor_lr: float = 3e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critics."""
    gamma: float = 0.99
    """Discount per control period."""
    tau: float = 0.005
    """Polyak factor of the target networks."""
    batch_size: int = 256
    """Minibatch size per gradient step."""
    buffer_size: int = 1_000_000
    """Replay capacity (transitions, FIFO)."""
    policy_noise: float = 0.2
    """Target smoothing noise std, as a fraction of each action dimension's half range."""
    noise_clip: float = 0.5
    """Target smoothing noise clip, as a fraction of each action dimension's half range."""
    policy_delay: int = 2
    """Critic updates per actor (and target) update."""
    exploration_noise: float = 0.3
    """Gaussian exploration std at the start, fraction of each dimension's half range."""
    exploration_noise_final: float = 0.1
    """Exploration std reached (linearly) at ``noise_decay_steps``."""
    noise_decay_steps: int = 2_000_000
    """Environment steps over which exploration noise decays."""


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    seed: int = 1
    """Seeds numpy, torch, the world seeds and the simulator."""
    total_env_steps: int = 5_000_000
    """Environment steps to train for (a seed fixes the run's draws, not its floating-point order)."""
    time_budget_s: float = 2400.0
    """Safety limit: stop after this much wall time (s) even if ``total_env_steps`` is not reached."""
    learning_starts: int = 50_000
    """Environment steps of uniform random actions before learning starts."""
    guide_fraction: float = 0.5
    """During warm-up, this fraction of envs is driven by the noisy hand-coded guide
    (:func:`explorer.train.td3.guide_actions`) instead of uniform random actions: replay pre-filling."""
    updates_per_step: int = 4
    """Gradient steps per batched simulator step (one step = n_envs transitions)."""
    n_train_worlds: int = 48
    """Procedural worlds trained on, seeds ``seed * 100_000 + k``."""
    n_val_worlds: int = 8
    """Procedural worlds for validation during training, seeds ``VAL_SEED_BASE + seed * 1000 + k``."""
    val_episodes: int = 256
    """Deterministic validation episodes per evaluation."""
    eval_every_steps: int = 200_000
    """Validate every this many environment steps (step-based, so a seed reproduces its checkpoints);
    0 switches to ``eval_every_s``."""
    eval_every_s: float = 60.0
    """Validate this often (s of wall time) when ``eval_every_steps`` is 0."""
    target_success: float = 0.95
    """Validation success rate that counts as converged (the ``train_to_95pct_wall_s`` event)."""
    target_collision: float = 0.02
    """...together with a validation collision rate at most this."""
    stop_at_target: bool = False
    """Stop the run at the first validation that meets both targets."""
    torch_threads: int = 1
    """torch intra-op threads (small matmuls on a shared 2-core CPU are fastest single-threaded)."""
    out_dir: str = "runs"
    """Run directory root: checkpoints, config, learning curves."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Simulator configuration (training and validation)."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Reward configuration."""
    td3: TD3Config = field(default_factory=TD3Config)
    """TD3 hyper-parameters."""


#: Seed bases of the disjoint world ranges: training worlds use [seed * 100_000, ...) for seeds < 10;
#: validation and final evaluation sit far above every training range.
VAL_SEED_BASE = 5_000_000
EVAL_SEED_BASE = 9_000_000


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (nested) config dataclass."""
    return dataclasses.asdict(config)


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from :func:`to_dict` output (unknown keys are refused)."""
    d = dict(data)
    sim = SimConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("sim", {}).items()})
    reward = RewardConfig(**d.pop("reward", {}))
    td3 = TD3Config(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("td3", {}).items()})
    return TrainConfig(**d, sim=sim, reward=reward, td3=td3)


def dumps(config: Any) -> str:
    """Pretty JSON of a config."""
    return json.dumps(to_dict(config), indent=2, sort_keys=True)
