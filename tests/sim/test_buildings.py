"""Procedural buildings: deterministic, narrow-door quota kept, one component for the robot, partitions
with open ends, corridor and office plans both drawn."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from scipy.ndimage import label

from p3dx_driver.sim.buildings import (
    Building,
    BuildingParams,
    DoorParams,
    generalisation_building,
    generalisation_params,
    generate_building,
    training_building,
    training_params,
)

FIT_RADIUS = 0.2125 + 0.05  # robot_half_width + margin
TRAINING_SEEDS = range(24)
GENERALISATION_SEEDS = (7_000_000, 7_000_001, 7_000_003)  # two corridor plans, one office


@lru_cache(maxsize=None)
def _training(seed: int) -> Building:
    return generate_building(seed, training_params(seed))


@lru_cache(maxsize=None)
def _generalisation(seed: int) -> Building:
    return generate_building(seed, generalisation_params(seed))


def _all() -> list[Building]:
    return [_training(s) for s in TRAINING_SEEDS] + [_generalisation(s) for s in GENERALISATION_SEEDS]


def test_same_seed_same_bytes() -> None:
    for make, seed in ((training_building, 11), (generalisation_building, 7_000_001)):
        a, b = make(seed), make(seed)
        assert a.static_map.occupancy.tobytes() == b.static_map.occupancy.tobytes()
        assert a.static_map.origin == b.static_map.origin
        assert [(p.path.tobytes(), p.speed, p.phase) for p in a.people] == \
            [(p.path.tobytes(), p.speed, p.phase) for p in b.people]
    assert training_building(11).static_map.occupancy.tobytes() != training_building(12).static_map.occupancy.tobytes()


def test_presets_cover_their_sizes_and_both_plans() -> None:
    for seed in TRAINING_SEEDS:
        m = _training(seed).world.static_map
        w, h = np.array(m.shape[::-1]) * m.resolution - 2.0  # less the 1 m frame
        assert 6.0 - 0.05 <= w <= 12.0 + 0.05 and 5.0 - 0.05 <= h <= 10.0 + 0.05
        assert m.origin == (-1.0, -1.0, 0.0)
    plans = {generalisation_params(7_000_000 + k).plan for k in range(4)}
    assert plans == {"office", "corridor"}
    for seed in GENERALISATION_SEEDS:
        b = _generalisation(seed)
        w, h = np.array(b.world.static_map.shape[::-1]) * 0.05 - 2.0
        assert 20.0 - 0.05 <= w <= 45.0 + 0.05 and 12.0 - 0.05 <= h <= 30.0 + 0.05
        assert 2 <= len(b.world.people) <= 5


def test_doors_are_065_to_12_m_and_at_least_a_third_narrower_than_08_m() -> None:
    total = narrow = 0
    for b in _all():
        widths = np.array([d.width_m for d in b.doors])
        assert len(widths) > 0
        assert widths.min() >= 0.65 - 1e-9 and widths.max() <= 1.2 + 1e-9
        assert (widths < 0.8 - 1e-9).mean() >= 1 / 3  # the quota holds per building, not only on average
        total, narrow = total + len(widths), narrow + int((widths < 0.8 - 1e-9).sum())
    assert narrow / total >= 1 / 3


def test_doors_on_the_map_are_as_wide_as_recorded() -> None:
    """The opening is free through the wall and a wall cell stands at each jamb: nothing was dropped into
    a door and the width on the map is the recorded one."""
    for b in _all():
        occ = b.world.static_map.occupied_mask
        for d in b.doors:
            y0, y1, x0, x1 = d.cells
            assert not occ[y0:y1, x0:x1].any()
            if d.in_vertical_wall:
                assert occ[y0 - 1, x0:x1].all() and occ[y1, x0:x1].all()
                assert d.width_m == pytest.approx((y1 - y0) * 0.05)
            else:
                assert occ[y0:y1, x0 - 1].all() and occ[y0:y1, x1].all()
                assert d.width_m == pytest.approx((x1 - x0) * 0.05)


def test_every_cell_the_robot_fits_in_is_one_component() -> None:
    for b in _all():
        m = b.world.static_map
        fits = b.world.traversable(FIT_RADIUS)
        assert label(fits)[1] == 1
        assert fits.mean() > 0.25
        frame = 20
        assert m.occupied_mask[:frame].all() and m.occupied_mask[-frame:].all()
        assert m.occupied_mask[:, :frame].all() and m.occupied_mask[:, -frame:].all()
        # every door centre is on a cell the robot fits in
        for d in b.doors:
            assert fits[tuple(m.world_to_cell(np.array(d.centre)))]


def test_partitions_are_thin_and_keep_open_ends() -> None:
    counted = 0
    for b in _all():
        occ = b.world.static_map.occupied_mask
        for p in b.partitions:
            y0, y1, x0, x1 = p.cells
            thick, length = sorted((y1 - y0, x1 - x0))
            assert 1 <= thick <= 2 and 1.5 - 1e-9 <= length * 0.05 <= 5.0 + 1e-9
            assert occ[y0:y1, x0:x1].all()
            assert 1 <= len(p.open_ends) <= 2
            for ey0, ey1, ex0, ex1 in p.open_ends:
                assert sorted((ey1 - ey0, ex1 - ex0)) == [thick, 14]  # 0.7 m beyond the end
                assert not occ[ey0:ey1, ex0:ex1].any()
            counted += 1
    assert counted >= 10
    assert all(len(_generalisation(s).partitions) >= 3 for s in GENERALISATION_SEEDS)


def test_a_door_the_robot_cannot_pass_is_refused() -> None:
    with pytest.raises(ValueError):
        BuildingParams(doors=DoorParams(narrow_m=(0.5, 0.8)))


def test_corridor_plan_needs_room_for_a_corridor() -> None:
    with pytest.raises(ValueError):
        generate_building(0, BuildingParams(size_m=(6.0, 5.0), plan="corridor"))
