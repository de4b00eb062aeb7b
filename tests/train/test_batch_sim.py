"""The batch simulator: kinematics parity with p3dx_driver.sim.kinematics, latency, collisions, success,
timeouts, auto-reset, sensing (noise-free geometry, dropouts, people) on hand-built worlds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from explorer.policy import state as sc
from explorer.train.batch_sim import Atlas, BatchSim, WorldSpec
from explorer.train.config import SimConfig
from p3dx_driver.sim.kinematics import integrate_pose, ramp
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap

RES = 0.05


def box_world(width_m: float = 10.0, height_m: float = 8.0, walls: list[tuple[float, float, float, float]] = (), people=None) -> WorldSpec:
    """An empty room with a 1 m frame; ``walls`` are extra (x0, y0, x1, y1) boxes in metres (origin = room corner)."""
    w, h = int(round((width_m + 2) / RES)), int(round((height_m + 2) / RES))
    occ = np.ones((h, w), dtype=bool)
    occ[20:-20, 20:-20] = False
    for x0, y0, x1, y1 in walls:
        occ[int(round((y0 + 1) / RES)) : int(round((y1 + 1) / RES)), int(round((x0 + 1) / RES)) : int(round((x1 + 1) / RES))] = True
    grid = OccupancyMap(np.where(occ, OCCUPIED, FREE).astype(np.int8), RES, (-1.0, -1.0, 0.0))
    p = np.zeros((0, 5)) if people is None else np.asarray(people, dtype=float)
    return WorldSpec("box", grid, p)


def quiet(**kw) -> SimConfig:
    base = dict(n_envs=1, range_noise_std_m=0.0, dropout_prob=0.0, pairs_per_world=16, n_people_max=0)
    base.update(kw)
    return SimConfig(**base)


def make(spec: WorldSpec, cfg: SimConfig, pose, goal) -> BatchSim:
    atlas = Atlas([spec], cfg, seed=0)
    sim = BatchSim(atlas, cfg, seed=0)
    sim.reset()
    shift = atlas.shifts[0]
    sim.pose[:] = np.r_[np.asarray(pose[:2]) + shift, pose[2]]
    sim.goal[:] = np.asarray(goal) + shift
    sim.goal_dist[:] = np.hypot(*(sim.goal - sim.pose[:, :2]).T)
    return sim


def test_kinematics_parity_with_driver_functions() -> None:
    cfg = quiet(max_steps=1000)
    sim = make(box_world(20, 20), cfg, (10.0, 10.0, 0.3), (19.0, 19.0))
    shift = sim.atlas.shifts[0]
    rng = np.random.default_rng(5)
    actions = np.c_[rng.uniform(0, 0.5, 60), rng.uniform(-1, 1, 60)]
    x, y, th, v, w = 10.0, 10.0, 0.3, 0.0, 0.0
    pending = np.zeros(2)
    h = cfg.dt_s / cfg.substeps
    for a in actions:
        _, _, term, trunc, _ = sim.step(a[None])
        assert not term[0] and not trunc[0]
        target, pending = pending, a  # one-cycle latency
        for _ in range(cfg.substeps):
            v = float(ramp(v, target[0], cfg.trans_accel_m_s2, cfg.trans_accel_m_s2, h))
            w = float(ramp(w, target[1], cfg.rot_accel_rad_s2, cfg.rot_accel_rad_s2, h))
            x, y, th = (float(q) for q in integrate_pose(x, y, th, v, w, h))
        np.testing.assert_allclose(sim.pose[0, :2] - shift, (x, y), atol=1e-9)
        assert sim.pose[0, 2] == pytest.approx(th, abs=1e-12)
        np.testing.assert_allclose(sim.vel[0], (v, w), atol=1e-12)


def test_latency_and_acceleration_limit() -> None:
    sim = make(box_world(), quiet(), (2.0, 4.0, 0.0), (9.0, 4.0))
    sim.step(np.array([[0.5, 0.0]]))
    assert sim.vel[0, 0] == 0.0  # the first action only takes effect next cycle
    sim.step(np.array([[0.5, 0.0]]))
    assert sim.vel[0, 0] == pytest.approx(0.03)  # 0.3 m/s^2 for 0.1 s
    assert sim.obs[0, 23] == pytest.approx(1.0)  # previous action in the state: v / v_max


def test_collision_with_wall_terminates() -> None:
    spec = box_world(walls=[(4.0, 0.0, 4.2, 8.0)])
    sim = make(spec, quiet(), (2.0, 4.0, 0.0), (8.0, 4.0))
    shift = sim.atlas.shifts[0]
    for k in range(200):
        _, r, term, trunc, info = sim.step(np.array([[0.5, 0.0]]))
        if term[0]:
            break
    assert info["collision"][0] and not info["success"][0] and r[0] == -100.0
    assert k > 10
    # the robot disc stopped at contact, no deeper than one sweep sample
    assert sim.steps[0] == 0  # auto-reset happened
    # The final view is the one at contact, not the next episode's first: the wall is at the laser's
    # front, the waypoint still the old one, 8 - 3.79 m off and straight ahead.
    x_hit = info["final_obs"][0]
    front = x_hit[: sc.N_SECTORS][8:12].min() * sc.MAX_RANGE_M
    assert front == pytest.approx(0.21 - 0.021, abs=0.02)
    assert x_hit[sc.N_SECTORS] * sc.GOAL_DIST_CLIP_M == pytest.approx(8.0 - (4.0 - 0.21), abs=0.02)
    assert x_hit[sc.N_SECTORS + 1] == pytest.approx(1.0, abs=1e-3)
    del shift


def test_collision_stops_at_contact() -> None:
    spec = box_world(walls=[(4.0, 0.0, 4.2, 8.0)])
    sim = make(spec, quiet(), (3.0, 4.0, 0.0), (8.0, 4.0))
    shift = sim.atlas.shifts[0]
    xs = []
    for _ in range(100):
        before = sim.pose[0, 0] - shift[0]
        _, _, term, _, _ = sim.step(np.array([[0.5, 0.0]]))
        xs.append(before)
        if term[0]:
            break
    assert term[0]
    assert 4.0 - 0.21 - 0.01 < max(xs) < 4.0 - 0.21  # the body's front (0.21 m ahead) stops at the wall, not in it


def test_turn_in_place_collides_with_the_rear_corner() -> None:
    """The wall is 0.05 m behind the rear face, outside the old 0.25 m disc; the rear corners (0.37 m from
    the turning centre) hit it when the robot turns in place: the same polygon as the emulator's truth."""
    spec = box_world(walls=[(4.0, 0.0, 4.2, 8.0)])
    sim = make(spec, quiet(), (4.2 + 0.301 + 0.05, 4.0, 0.0), (8.0, 4.0))
    collided = False
    for _ in range(40):
        _, _, term, _, info = sim.step(np.array([[0.0, 1.0]]))
        if term[0]:
            collided = bool(info["collision"][0])
            break
    assert collided


def test_a_wall_within_the_body_margin_costs_every_step_and_one_beyond_it_nothing() -> None:
    """The shaping term that stands in for what the front scan cannot see: a wall 0.02 m behind the rear
    face is inside the 0.04 m margin, one 0.06 m behind it is not; the robot stands still facing away."""
    rewards = []
    for gap in (0.02, 0.06):
        spec = box_world(walls=[(4.0, 0.0, 4.2, 8.0)])
        sim = make(spec, quiet(), (4.2 + 0.301 + gap, 4.0, 0.0), (8.0, 4.0))
        _, r, term, _, _ = sim.step(np.array([[0.0, 0.0]]))
        assert not term[0]
        rewards.append(float(r[0]))
    assert rewards[1] - rewards[0] == pytest.approx(sim.rew.body_margin_weight, abs=1e-5)


def test_success_and_reward() -> None:
    sim = make(box_world(), quiet(), (2.0, 4.0, 0.0), (3.5, 4.0))
    total = 0.0
    for _ in range(100):
        _, r, term, _, info = sim.step(np.array([[0.5, 0.0]]))
        if term[0]:
            break
        total += r[0]
    assert info["success"][0] and r[0] == 100.0
    assert total > 0  # v - |w| plus progress dominates; no obstacle within 1 m


def test_timeout_truncates() -> None:
    sim = make(box_world(), quiet(max_steps=5), (2.0, 4.0, 0.0), (8.0, 4.0))
    for k in range(5):
        _, _, term, trunc, info = sim.step(np.zeros((1, 2)))
    assert trunc[0] and not term[0] and info["timeout"][0] and not info["collision"][0]
    assert sim.steps[0] == 0 and sim.episodes[0] == 1


def test_laser_geometry_noise_free() -> None:
    spec = box_world(walls=[(5.0, 0.0, 5.2, 8.0)])
    sim = make(spec, quiet(), (2.0, 4.0, 0.0), (4.0, 4.0))
    ranges = sim.scan(sim.pose, sim._people_xy(), sim.person_on)[0]
    ahead = ranges[sim.beam_angles.size // 2]
    assert ahead == pytest.approx(5.0 - 2.0 - 0.021, abs=RES)  # laser mount 21 mm ahead
    assert len(sim.beam_angles) == 181 and sim.beam_angles[0] == pytest.approx(-np.pi / 2)


def test_dropouts_read_as_max_range() -> None:
    spec = box_world(walls=[(3.0, 0.0, 3.2, 8.0)])
    sim = make(spec, quiet(dropout_prob=1.0), (2.0, 4.0, 0.0), (2.5, 5.0))
    ranges = sim.scan(sim.pose, sim._people_xy(), sim.person_on)[0]
    assert np.isinf(ranges).all()
    obs, *_ = sim.step(np.zeros((1, 2)))
    np.testing.assert_array_equal(obs[0, : sc.N_SECTORS], 1.0)


def test_person_seen_and_collided() -> None:
    # a person standing still (speed 0) 2 m ahead of the robot
    spec = box_world(people=[[4.0, 4.0, 4.0, 4.0, 0.0]])
    cfg = quiet(n_people_max=1)
    sim = make(spec, cfg, (2.0, 4.0, 0.0), (8.0, 4.0))
    sim.person_on[:] = True
    sim.person_s[:] = 0.0
    ranges = sim.scan(sim.pose, sim._people_xy(), sim.person_on)[0]
    assert ranges[90] == pytest.approx(2.0 - 0.25 - 0.021, abs=1e-3)
    for _ in range(200):
        _, r, term, _, info = sim.step(np.array([[0.5, 0.0]]))
        if term[0]:
            break
    assert info["collision"][0] and r[0] == -100.0


def test_many_envs_random_worlds_run() -> None:
    from explorer.train.batch_sim import procedural_world

    cfg = SimConfig(n_envs=16, world_size_m=(5.0, 6.0, 5.0, 6.0), pairs_per_world=64)
    atlas = Atlas([procedural_world(s, cfg) for s in (1, 2)], cfg, seed=1)
    # pools: endpoints clear of walls, in range, in sight
    d = np.hypot(*(atlas.pool_goal - atlas.pool_start).transpose(2, 0, 1))
    assert d.min() >= 1.0 and d.max() <= 5.0
    assert not atlas.world.collides(atlas.pool_start.reshape(-1, 2), 0.4, dynamic=False).any()
    sim = BatchSim(atlas, cfg, seed=2)
    obs = sim.reset()
    assert obs.shape == (16, sc.STATE_DIM) and np.isfinite(obs).all()
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(60):
        obs, r, term, trunc, info = sim.step(np.c_[rng.uniform(0, 0.5, 16), rng.uniform(-1, 1, 16)])
        assert np.isfinite(obs).all() and np.isfinite(r).all()
        ends += int((term | trunc).sum())
    assert ends > 0
    assert dataclasses.replace(cfg, n_envs=1).n_envs == 1


def test_cave_worlds_are_one_region_with_pairs() -> None:
    from scipy.ndimage import label

    from explorer.train.batch_sim import cave_world, training_specs
    from p3dx_driver.sim.world import World

    cfg = SimConfig(world_size_m=(5.0, 6.0, 5.0, 6.0), pairs_per_world=32)
    for seed in (0, 1, 2):
        spec = cave_world(seed, cfg)
        _, n = label(World.from_map(spec.grid).traversable(0.3))
        assert n == 1
    names = [s.name for s in training_specs([10, 11, 12, 13], cfg)]
    assert names == ["proc:10", "proc:11", "proc:12", "cave:13"]


def _ray_discs_brute(ranges, laser, beams, centres, radius, on, max_range):
    out = ranges.copy()
    for i in range(len(laser)):
        for p in range(centres.shape[1]):
            if not on[i, p]:
                continue
            for j, a in enumerate(beams):
                u = np.array([np.cos(laser[i, 2] + a), np.sin(laser[i, 2] + a)])
                m = centres[i, p] - laser[i, :2]
                b, c = m @ u, m @ m - radius**2
                if c <= 0:
                    out[i, j] = 0.0
                elif b * b - c >= 0 and b - np.sqrt(b * b - c) >= 0 and b - np.sqrt(b * b - c) <= max_range:
                    out[i, j] = min(out[i, j], b - np.sqrt(b * b - c))
    return out


def test_windowed_ray_disc_matches_brute_force() -> None:
    from explorer.train.batch_sim import _min_ray_discs

    rng = np.random.default_rng(4)
    beams = np.radians(np.arange(-90, 91, 1.0))
    n, p = 40, 3
    laser = np.c_[rng.uniform(-1, 1, (n, 2)), rng.uniform(-np.pi, np.pi, n)]
    centres = laser[:, None, :2] + rng.uniform(-4, 4, (n, p, 2))
    centres[0, 0] = laser[0, :2] + 0.1  # the laser inside a disc
    on = rng.random((n, p)) < 0.8
    base = rng.uniform(0.5, 7.0, (n, beams.size)).astype(np.float32)
    base[rng.random(base.shape) < 0.3] = np.inf
    got = base.copy()
    _min_ray_discs(got, laser, beams, centres, 0.25, on, 7.0)
    want = _ray_discs_brute(base, laser, beams, centres, 0.25, on, 7.0)
    np.testing.assert_allclose(got, want.astype(np.float32), rtol=1e-5, atol=1e-5)
    assert (got < base).any()
