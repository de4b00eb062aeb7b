"""N navigation episodes in one vectorised numpy state: the fast path the local policy is trained on.

Every environment is a P3-DX in one of K worlds. The worlds are packed side by side into one *atlas* grid
(each keeps its own 1 m obstacle frame, so no beam or robot can pass from one to the next), which lets the
shared ray caster (:func:`p3dx_driver.sim.raycast.cast`) and the shared collision queries
(:meth:`p3dx_driver.sim.world.World.sweep`) answer for all environments in one call. People are discs on
out-and-back segments, vectorised here over (env, person); they pause instead of walking into the robot.

One :meth:`BatchSim.step`, for all environments at once:

1. the action chosen ``latency_steps`` periods ago becomes the velocity target;
2. :func:`~p3dx_driver.sim.kinematics.ramp` and :func:`~p3dx_driver.sim.kinematics.integrate_pose` move the
   robot in ``substeps`` sub-steps under the ARCOS acceleration limits (the emulator's own functions);
3. the robot's footprint (the polygon of :mod:`p3dx_driver.params`, as in the emulator) is tested at every
   sub-step pose against the walls, and against the people at the end: contact ends the episode (the
   robot stops at the last free sub-step);
4. people walk, the scanner casts the front 180 deg from its mount, adds Gaussian noise and no-return
   dropouts (``+inf``);
5. the state contract (:mod:`explorer.policy.state`) builds the observation; done environments restart.

Conventions: SI units, world frame per environment's world, actions (v m/s, w rad/s) in physical units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import binary_dilation, gaussian_filter, label

from explorer.policy import state as contract
from explorer.train.config import RewardConfig, SimConfig
from p3dx_driver.sim.kinematics import integrate_pose, ramp
from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap, load_map
from p3dx_driver.sim.buildings import training_building
from p3dx_driver.sim.world import World, centre_clearance

#: Person disc radius (m), as in the world model.
PERSON_RADIUS_M = 0.25
#: A person pauses when its next position would come this close (m, gap between discs) to the robot, as people
#: keep their distance from a moving machine. With the front-only scanner a person who walked up to the
#: robot's back or flank would otherwise be run into unseen; 0.3 m keeps every contact the robot's own doing.
PERSON_YIELD_GAP_M = 0.3


@dataclass(frozen=True, eq=False)
class WorldSpec:
    """One world of the atlas: a static map and its walkers.

    :ivar name: label for reports (``proc:<seed>`` or a map's stem).
    :ivar grid: the occupancy map.
    :ivar people: (P, 5) rows ``(ax, ay, bx, by, speed)`` in the map's world frame (P may be 0).
    """

    name: str
    grid: OccupancyMap
    people: np.ndarray


def procedural_world(seed: int, config: SimConfig) -> WorldSpec:
    """A :func:`~p3dx_driver.sim.buildings.training_building` office: doors of 0.65-1.2 m (at least a
    third under 0.8 m), thin partitions with open ends, clutter and people, drawn from ``seed``."""
    world = training_building(seed)
    rows = [np.r_[p.path[0], p.path[-1], p.speed] for p in world.people[: config.n_people_max]]
    return WorldSpec(f"proc:{seed}", world.static_map, np.array(rows, dtype=np.float64).reshape(-1, 5))


def cave_world(seed: int, config: SimConfig) -> WorldSpec:
    """An irregular world: smoothed random blobs as obstacles (rock-like walls, bottlenecks down to the robot's
    width), inside a 1 m frame; only the largest region the robot fits in stays free. Complements the
    rectilinear offices of :func:`generate_world` with the shapes of scanned maps (caves, clutter)."""
    rng = np.random.default_rng([seed, 23])
    w0, w1, h0, h1 = config.world_size_m
    res, coarse = 0.05, 4
    wc = int(rng.uniform(w0, w1) / res / coarse)
    hc = int(rng.uniform(h0, h1) / res / coarse)
    field = gaussian_filter(rng.random((hc, wc)), sigma=rng.uniform(1.5, 3.0), mode="constant", cval=0.5)
    blocked = field > np.quantile(field, 1.0 - rng.uniform(0.15, 0.3))
    inner = np.kron(blocked, np.ones((coarse, coarse), dtype=bool))
    border = int(round(1.0 / res))
    occ = np.ones((inner.shape[0] + 2 * border, inner.shape[1] + 2 * border), dtype=bool)
    occ[border:-border, border:-border] = inner
    fits = centre_clearance(occ) * res > 0.3
    lab, n = label(fits)
    if n > 1:
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        # cells no robot-sized disc can reach from the main region become rock
        keep = binary_dilation(lab == int(np.argmax(sizes)), iterations=int(0.3 / res) + 1)
        occ |= ~keep
    grid = OccupancyMap(np.where(occ, OCCUPIED, FREE).astype(np.int8), res, (-border * res, -border * res, 0.0))
    n_people = int(rng.integers(0, config.n_people_max + 1))
    return WorldSpec(f"cave:{seed}", grid, _walkers(World.from_map(grid), n_people, rng))


def map_world(yaml_path: str | Path, n_people: int, seed: int) -> WorldSpec:
    """A map_server map with ``n_people`` walkers on random free straight segments (1-6 m, 0.4-1.2 m/s)."""
    grid = load_map(yaml_path)
    rng = np.random.default_rng([seed, 29])
    return WorldSpec(Path(yaml_path).stem, grid, _walkers(World.from_map(grid), n_people, rng))


def _walkers(world: World, n_people: int, rng: np.random.Generator) -> np.ndarray:
    """(P, 5) walkers on random straight free segments of 1-6 m at 0.4-1.2 m/s."""
    grid = world.static_map
    fits = np.argwhere(world.traversable(PERSON_RADIUS_M + 0.1))
    rows: list[np.ndarray] = []
    for _ in range(50 * n_people):
        if len(rows) >= n_people or fits.size == 0:
            break
        a = grid.cell_to_world(fits[rng.integers(len(fits))])
        heading, length = rng.uniform(-np.pi, np.pi), rng.uniform(1.0, 6.0)
        u = np.array([np.cos(heading), np.sin(heading)])
        free = float(world.sweep(a, a + length * u, PERSON_RADIUS_M, dynamic=False)) * length
        if free >= 1.0:
            rows.append(np.r_[a, a + (free - 0.05) * u, rng.uniform(0.4, 1.2)])
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


class Atlas:
    """K worlds packed into one grid, with per-world walkers and start/waypoint pools (all in atlas metres).

    :ivar world: the atlas as a static :class:`World` (no people; they are simulated here).
    :ivar names: world labels.
    :ivar pool_start, pool_goal: (K, M, 2) start and waypoint positions.
    :ivar people: (K, P, 5) walkers ``(ax, ay, bx, by, speed)``, padded rows have speed 0 and ``valid`` False.
    :ivar people_valid: (K, P) bool.
    """

    def __init__(self, specs: list[WorldSpec], config: SimConfig, seed: int) -> None:
        if not specs:
            raise ValueError("an atlas needs at least one world")
        res = specs[0].grid.resolution
        if any(abs(s.grid.resolution - res) > 1e-12 for s in specs):
            raise ValueError("all worlds of an atlas must share one resolution")
        self.names = [s.name for s in specs]
        # Shelf packing: rows of worlds, a row at most ~sqrt(total area) wide (keeps float32 cell indices exact).
        shapes = [s.grid.shape for s in specs]
        row_limit = max(max(w for _, w in shapes), int(math.sqrt(sum(h * w for h, w in shapes)) * 1.2))
        cell_offsets: list[tuple[int, int]] = []
        x = y = row_h = width = 0
        for h, w in shapes:
            if x > 0 and x + w > row_limit:
                y, x, row_h = y + row_h, 0, 0
            cell_offsets.append((y, x))
            x += w
            row_h = max(row_h, h)
            width = max(width, x)
        height = y + row_h
        occ = np.ones((height, width), dtype=bool)
        shifts = np.zeros((len(specs), 2))
        for k, (spec, (oy, ox)) in enumerate(zip(specs, cell_offsets)):
            h, w = spec.grid.shape
            occ[oy : oy + h, ox : ox + w] = spec.grid.occupied_mask
            # atlas metres = local metres + shift (atlas origin is (0, 0))
            shifts[k] = (ox * res - spec.grid.origin[0], oy * res - spec.grid.origin[1])
        self.shifts = shifts
        grid = OccupancyMap(np.where(occ, OCCUPIED, FREE).astype(np.int8), res, (0.0, 0.0, 0.0))
        self.world = World.from_map(grid)
        self.resolution = res

        n_people = max(1, max(len(s.people) for s in specs))
        self.people = np.zeros((len(specs), n_people, 5))
        self.people_valid = np.zeros((len(specs), n_people), dtype=bool)
        for k, spec in enumerate(specs):
            p = spec.people.copy()
            if len(p):
                p[:, 0:2] += shifts[k]
                p[:, 2:4] += shifts[k]
                self.people[k, : len(p)] = p
                self.people_valid[k, : len(p)] = True
        rng = np.random.default_rng([seed, 31])
        # traversable() is exact clearance of cell centres: the body fits there heading along a passage.
        fits_all = self.world.traversable(config.footprint.half_width)
        clear_all = self.world.traversable(config.endpoint_clearance_m)
        starts, goals = [], []
        for k, (spec, (oy, ox)) in enumerate(zip(specs, cell_offsets)):
            s, g = self._pairs(spec.grid.shape, (oy, ox), config, rng, fits_all, clear_all)
            starts.append(s)
            goals.append(g)
        self.pool_start = np.stack(starts)
        self.pool_goal = np.stack(goals)

    def _pairs(
        self,
        shape: tuple[int, int],
        offset: tuple[int, int],
        config: SimConfig,
        rng: np.random.Generator,
        fits_all: np.ndarray,
        clear_all: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``pairs_per_world`` (start, waypoint) pairs in one world: clear endpoints, one component, in sight."""
        h, w = shape
        oy, ox = offset
        sub = (slice(oy, oy + h), slice(ox, ox + w))
        grid = self.world.static_map
        comp, _ = label(fits_all[sub])  # 4-connected components of the cells the robot disc fits on
        clear = np.argwhere(clear_all[sub])
        if len(clear) < 2:
            raise ValueError("a world has no room for start and waypoint")
        lo, hi = config.goal_distance_m
        got_s: list[np.ndarray] = []
        got_g: list[np.ndarray] = []
        need = config.pairs_per_world
        for _ in range(200):
            m = 4 * need
            a = clear[rng.integers(len(clear), size=m)]
            b = clear[rng.integers(len(clear), size=m)]
            same = comp[a[:, 0], a[:, 1]] == comp[b[:, 0], b[:, 1]]
            pa = grid.cell_to_world(a + (oy, ox))
            pb = grid.cell_to_world(b + (oy, ox))
            d = np.hypot(*(pb - pa).T)
            ok = same & (d >= lo) & (d <= hi)
            pa, pb, d = pa[ok], pb[ok], d[ok]
            if len(pa) == 0:
                continue
            seen = self._in_sight(pa, pb, d, config.visibility_margin_m)
            got_s.append(pa[seen])
            got_g.append(pb[seen])
            if sum(len(s) for s in got_s) >= need:
                break
        s, g = np.concatenate(got_s), np.concatenate(got_g)
        if len(s) == 0:
            raise ValueError("no start/waypoint pair in sight in a world")
        pick = rng.integers(len(s), size=need) if len(s) < need else np.arange(need)
        return s[pick], g[pick]

    def _in_sight(self, a: np.ndarray, b: np.ndarray, d: np.ndarray, margin: float) -> np.ndarray:
        """Three parallel rays (centre and +-margin) from a reach b without a wall."""
        u = (b - a) / d[:, None]
        n = np.stack([-u[:, 1], u[:, 0]], axis=1)
        ok = np.ones(len(a), dtype=bool)
        ang = np.arctan2(u[:, 1], u[:, 0])[:, None]
        for off in (0.0, margin, -margin):
            r = self.world.ranges(np.c_[a + off * n, ang], np.zeros(1), float(d.max()) + 0.1, dynamic=False)
            ok &= r[:, 0] >= d
        return ok


def training_specs(seeds: list[int], config: SimConfig) -> list[WorldSpec]:
    """Procedural worlds for these seeds: offices, and every ``config.cave_every``-th one a cave."""
    every = config.cave_every
    return [cave_world(s, config) if every and k % every == every - 1 else procedural_world(s, config) for k, s in enumerate(seeds)]


class BatchSim:
    """``config.n_envs`` episodes stepped together; see the module docstring for one step.

    :param atlas: the worlds to draw episodes from.
    :param config: simulator parameters.
    :param reward: reward parameters.
    :param seed: seeds the episode draws and the sensor noise.
    :param worlds: optional (n_envs,) fixed world index per environment (evaluation); else drawn per episode.
    """

    def __init__(
        self,
        atlas: Atlas,
        config: SimConfig,
        reward: RewardConfig | None = None,
        seed: int = 0,
        worlds: np.ndarray | None = None,
    ) -> None:
        self.atlas, self.cfg = atlas, config
        self.footprint = config.footprint
        self.rew = reward or RewardConfig()
        self.margin_body = self.footprint.grown(self.rew.body_margin_m) if self.rew.body_margin_weight > 0 else None
        self.n = config.n_envs
        self.rng = np.random.default_rng([seed, 41])
        self.fixed_worlds = None if worlds is None else np.asarray(worlds, dtype=np.int64)
        step = 2 * math.pi / config.beams_per_rev
        half = int(round(contract.FOV_RAD / 2 / step))
        #: beam angles of the simulated scan (laser frame): -90..+90 deg inclusive
        self.beam_angles = np.arange(-half, half + 1) * step
        self.pooler = contract.SectorPooler(self.beam_angles)
        self.low = np.array([0.0, -contract.W_MAX_RAD_S])
        self.high = np.array([contract.V_MAX_M_S, contract.W_MAX_RAD_S])
        n, p = self.n, atlas.people.shape[1]
        self.world_idx = np.zeros(n, dtype=np.int64)
        self.pose = np.zeros((n, 3))
        self.vel = np.zeros((n, 2))
        self.pending = np.zeros((n, 2))
        self.prev_action = np.zeros((n, 2))
        self.goal = np.zeros((n, 2))
        self.goal_dist = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.person_s = np.zeros((n, p))
        self.person_on = np.zeros((n, p), dtype=bool)
        self.episodes = np.zeros(n, dtype=np.int64)
        self.obs = np.zeros((n, contract.STATE_DIM), dtype=np.float32)

    # ----------------------------------------------------------------------------------------- episodes
    def reset(self) -> np.ndarray:
        """Start a fresh episode in every environment; returns the (n_envs, STATE_DIM) observations."""
        self.episodes[:] = 0
        self._reset_envs(np.arange(self.n))
        self.obs = self._observe(self.pose, self.goal, self.prev_action, self._people_xy(), self.person_on)
        return self.obs.copy()

    def _reset_envs(self, idx: np.ndarray) -> None:
        if idx.size == 0:
            return
        a, rng = self.atlas, self.rng
        k = self.fixed_worlds[idx] if self.fixed_worlds is not None else rng.integers(len(a.names), size=idx.size)
        j = rng.integers(a.pool_start.shape[1], size=idx.size)
        self.world_idx[idx] = k
        self.pose[idx, :2] = a.pool_start[k, j]
        self.pose[idx, 2] = rng.uniform(-np.pi, np.pi, size=idx.size)
        self.goal[idx] = a.pool_goal[k, j]
        self.goal_dist[idx] = np.hypot(*(self.goal[idx] - self.pose[idx, :2]).T)
        self.vel[idx] = 0.0
        self.pending[idx] = 0.0
        self.prev_action[idx] = 0.0
        self.steps[idx] = 0
        length = self._person_length(k)
        self.person_s[idx] = rng.uniform(0.0, 1.0, size=length.shape) * 2 * length
        self.person_on[idx] = a.people_valid[k]
        # People too close to the start or the waypoint stay out of this episode.
        xy = self._people_xy(idx)
        clear = PERSON_RADIUS_M + self.footprint.circumradius + 0.3
        for ref in (self.pose[idx, None, :2], self.goal[idx, None, :]):
            self.person_on[idx] &= np.hypot(*(xy - ref).transpose(2, 0, 1)) > clear

    def _person_length(self, k: np.ndarray) -> np.ndarray:
        p = self.atlas.people[k]
        return np.hypot(p[..., 2] - p[..., 0], p[..., 3] - p[..., 1])

    def _people_xy(self, idx: np.ndarray | None = None, s: np.ndarray | None = None) -> np.ndarray:
        """(n, P, 2) people centres for arc positions ``s`` on their out-and-back loops."""
        idx = np.arange(self.n) if idx is None else idx
        p = self.atlas.people[self.world_idx[idx]]
        s = self.person_s[idx] if s is None else s
        length = np.hypot(p[..., 2] - p[..., 0], p[..., 3] - p[..., 1])
        safe = np.where(length > 0, length, 1.0)
        q = np.mod(s, 2 * safe)
        q = np.where(q > safe, 2 * safe - q, q) / safe
        return p[..., 0:2] + q[..., None] * (p[..., 2:4] - p[..., 0:2])

    # ------------------------------------------------------------------------------------------- step
    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Apply (n_envs, 2) actions (v m/s, w rad/s; clipped to [0, v_max] x [-w_max, w_max]).

        Returns ``(obs, reward, terminated, truncated, info)``. Done environments are reset at once, so
        ``obs`` holds their first observation of the next episode; ``info["final_obs"]`` holds every
        environment's observation *before* any reset (use it as the next state in replay), and
        ``info["success"]``, ``info["collision"]``, ``info["timeout"]`` flag how episodes ended
        (``info["collision_person"]``: the contact was with a person).
        """
        cfg, rew = self.cfg, self.rew
        act = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.n, 2), self.low, self.high)
        if cfg.latency_steps > 0:
            target, self.pending = self.pending, act.copy()
        else:
            target = act
        start = self.pose.copy()
        x, y, th = start[:, 0], start[:, 1], start[:, 2]
        v, w = self.vel[:, 0], self.vel[:, 1]
        h = cfg.dt_s / cfg.substeps
        track = np.empty((self.n, cfg.substeps, 3))
        for i in range(cfg.substeps):
            v = ramp(v, target[:, 0], cfg.trans_accel_m_s2, cfg.trans_accel_m_s2, h)
            w = ramp(w, target[:, 1], cfg.rot_accel_rad_s2, cfg.rot_accel_rad_s2, h)
            x, y, th = integrate_pose(x, y, th, v, w, h)
            track[:, i] = np.c_[x, y, th]
        first_hit = self._first_contact(start, track)
        hit_wall = first_hit < cfg.substeps
        stop = np.where(first_hit[:, None] > 0, track[np.arange(self.n), np.maximum(first_hit - 1, 0)], start)
        self.pose = np.where(hit_wall[:, None], stop, track[:, -1])
        end = self.pose[:, :2]
        self.vel = np.c_[np.where(hit_wall, 0.0, v), np.where(hit_wall, 0.0, w)]

        # People walk unless the step would bring them into the robot (they yield).
        s_new = self.person_s + self.atlas.people[self.world_idx][..., 4] * cfg.dt_s
        gap = self._body_gap(self._people_xy(s=s_new))
        self.person_s = np.where(gap > PERSON_YIELD_GAP_M, s_new, self.person_s)
        people = self._people_xy()
        people_gap = self._body_gap(people)
        hit_person = ((people_gap <= 0) & self.person_on).any(axis=1)

        self.prev_action = act
        self.steps += 1
        world_before, steps_before = self.world_idx.copy(), self.steps.copy()
        d_now = np.hypot(*(self.goal - end).T)
        collision = hit_wall | hit_person
        success = (d_now <= cfg.goal_tolerance_m) & ~collision
        terminated = collision | success
        truncated = (self.steps >= cfg.max_steps) & ~terminated

        tight = None
        if self.margin_body is not None:  # at the poses the step ended at, before any reset moves them
            tight = self.atlas.world.collides_footprint(self.pose, self.margin_body, dynamic=False)
            tight |= ((people_gap <= rew.body_margin_m) & self.person_on).any(axis=1)

        # One scan for every env's final view plus the first view of each env that starts over. The final
        # views are of copies: the reset below writes the new episodes' poses and goals into these arrays.
        done = np.flatnonzero(terminated | truncated)
        parts = [(self.pose.copy(), self.goal.copy(), self.prev_action.copy(), people, self.person_on.copy())]
        if done.size:
            self.episodes[done] += 1
            self._reset_envs(done)
            parts.append(
                (self.pose[done], self.goal[done], self.prev_action[done], self._people_xy(done), self.person_on[done])
            )
        views = self._observe(*(np.concatenate(arrays) for arrays in zip(*parts)))
        obs, final_obs = views[: self.n].copy(), views[: self.n]
        obs[done] = views[self.n :]
        d_min = final_obs[:, : contract.N_SECTORS].min(axis=1) * contract.MAX_RANGE_M
        reward = (
            rew.v_weight * act[:, 0]
            - rew.w_weight * np.abs(act[:, 1])
            - rew.obstacle_weight * np.maximum(rew.obstacle_threshold_m - d_min, 0.0)
            + rew.progress_weight * (self.goal_dist - d_now)
        )
        if tight is not None:
            reward = reward - rew.body_margin_weight * tight
        reward = np.where(success, rew.goal, np.where(collision, rew.collision, reward))
        self.goal_dist[:] = d_now
        if done.size:
            self.goal_dist[done] = np.hypot(*(self.goal[done] - self.pose[done, :2]).T)

        info = {
            "final_obs": final_obs,
            "success": success,
            "collision": collision,
            "collision_person": hit_person & ~hit_wall,
            "timeout": truncated,
            "world": world_before,
            "episode_steps": steps_before,
        }
        self.obs = obs
        return obs.copy(), reward.astype(np.float32), terminated, truncated, info

    def _first_contact(self, start: np.ndarray, track: np.ndarray) -> np.ndarray:
        """(n,) index of the first sub-step pose of ``track`` (n, S, 3) at which the footprint touches a
        wall, S when none does. Sub-steps are 0.01 s, so no body point moves more than a quarter cell
        between them at the P3-DX's speeds. Environments the ray field proves clear of every wall over
        the whole step are not sampled."""
        n, steps = track.shape[:2]
        out = np.full(n, steps, dtype=np.int64)
        world, fp = self.atlas.world, self.footprint
        grid = world.static_map
        cells = grid.world_to_cell(start[:, :2])
        moved = np.hypot(*(track[:, -1, :2] - start[:, :2]).T)
        bound = world.field.clearance[cells[:, 0], cells[:, 1]] * grid.resolution
        near = np.flatnonzero(bound <= fp.circumradius + moved + 1e-6)
        if near.size == 0:
            return out
        blocked = world.collides_footprint(track[near], fp, dynamic=False)
        out[near] = np.where(blocked.any(axis=1), np.argmax(blocked, axis=1), steps)
        return out

    def _body_gap(self, people_xy: np.ndarray) -> np.ndarray:
        """(n, P) gap (m) between each person's disc and the robot's footprint at its current pose."""
        rel = people_xy - self.pose[:, None, :2]
        c, s = np.cos(self.pose[:, 2])[:, None], np.sin(self.pose[:, 2])[:, None]
        body = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], axis=-1)
        return self.footprint.signed_distance(body.reshape(-1, 2)).reshape(rel.shape[:2]) - PERSON_RADIUS_M

    # ---------------------------------------------------------------------------------------- sensing
    def scan(self, pose: np.ndarray, people_xy: np.ndarray, person_on: np.ndarray) -> np.ndarray:
        """(n, B) noisy ranges (m, ``+inf`` = no return) of the front scan from base poses (n, 3)."""
        cfg = self.cfg
        laser = pose.copy()
        laser[:, 0] += cfg.laser_x_m * np.cos(pose[:, 2])
        laser[:, 1] += cfg.laser_x_m * np.sin(pose[:, 2])
        r = self.atlas.world.ranges(laser, self.beam_angles, cfg.cast_range_m, dynamic=False)
        _min_ray_discs(r, laser, self.beam_angles, people_xy, PERSON_RADIUS_M, person_on, cfg.cast_range_m)
        if cfg.range_noise_std_m > 0:
            noise = self.rng.standard_normal(r.shape, dtype=np.float32) * np.float32(cfg.range_noise_std_m)
            r = np.maximum(r + noise, np.float32(0.0))  # inf + noise stays inf
        if cfg.dropout_prob > 0:
            r[self.rng.random(r.shape, dtype=np.float32) < cfg.dropout_prob] = np.inf
        return r

    def _observe(
        self, pose: np.ndarray, goal: np.ndarray, prev_action: np.ndarray, people_xy: np.ndarray, person_on: np.ndarray
    ) -> np.ndarray:
        sectors = self.pooler(self.scan(pose, people_xy, person_on))
        d, b = contract.waypoint_in_robot_frame(pose, goal)
        return contract.build_state(sectors, d, b, prev_action)


def _min_ray_discs(
    ranges: np.ndarray,
    laser: np.ndarray,
    beams: np.ndarray,
    centres: np.ndarray,
    radius: float,
    on: np.ndarray,
    max_range: float,
) -> None:
    """Lower ``ranges`` (N, B) in place to where each beam meets one of its env's discs (N, P, 2) first.

    ``beams`` must be evenly spaced and increasing. Only (env, person) pairs that are on and within reach are
    computed, one person slot at a time, and for each only the window of beams inside the disc's angular
    extent; a beam starting inside a disc reads 0.
    """
    n_beams = beams.size
    step = (beams[-1] - beams[0]) / max(n_beams - 1, 1)
    rel = centres - laser[:, None, :2]  # (N, P, 2)
    dist = np.hypot(rel[..., 0], rel[..., 1])
    live = on & (dist < max_range + radius)
    for p in np.flatnonzero(live.any(axis=0)):
        env = np.flatnonzero(live[:, p])
        d = dist[env, p]
        # bearing of the disc centre from the first beam, wrapped around the fan's centre
        centre = 0.5 * (beams[0] + beams[-1])
        bearing = np.arctan2(rel[env, p, 1], rel[env, p, 0]) - laser[env, 2] - centre
        phi = np.mod(bearing + np.pi, 2 * np.pi) - np.pi + (centre - beams[0])
        half = np.arcsin(np.minimum(radius / np.maximum(d, 1e-9), 1.0))
        lo = np.clip(np.ceil((phi - half) / step - 1e-9), 0, n_beams - 1).astype(np.int64)
        hi = np.clip(np.floor((phi + half) / step + 1e-9), -1, n_beams - 1).astype(np.int64)
        hi = np.where(phi + half < 0, -1, hi)  # wholly to the right of the fan
        lo = np.where(phi - half > beams[-1] - beams[0], n_beams, lo)  # wholly to the left
        inside = d <= radius  # the laser is inside the disc: every beam reads 0
        lo, hi = np.where(inside, 0, lo), np.where(inside, n_beams - 1, hi)
        width = int((hi - lo).max()) + 1
        if width <= 0:
            continue
        keep = hi >= lo
        env, lo, hi, d = env[keep], lo[keep], hi[keep], d[keep]
        idx = np.minimum(lo[:, None] + np.arange(width)[None, :], hi[:, None])  # repeats the last beam: same value
        theta = laser[env, 2:3] + beams[idx]
        mx, my = rel[env, p, 0:1], rel[env, p, 1:2]
        b = mx * np.cos(theta) + my * np.sin(theta)  # projection of the centre on the beam
        c = d[:, None] ** 2 - radius**2
        disc = b * b - c
        root = np.sqrt(np.maximum(disc, 0.0))
        t = np.where(c <= 0, 0.0, b - root)
        hit = (disc >= 0) & (t >= 0) & (b + root >= 0) & (t <= max_range)
        rows = env[:, None]
        ranges[rows, idx] = np.minimum(ranges[rows, idx], np.where(hit, t, np.inf).astype(np.float32))
