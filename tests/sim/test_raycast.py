"""The fast caster against exact per-ray traversal, plus the geometry a scanner relies on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.sim.map_file import load_map
from p3dx_driver.sim.raycast import RayField, cast, cast_reference
from p3dx_driver.sim.world_spec import BUNDLED_WORLDS

SHARED_WORLDS = BUNDLED_WORLDS  # the dev worlds shipped with the package


def _agree(fast: np.ndarray, ref: np.ndarray, res: float, max_range: float) -> None:
    """Within one cell; a hit/miss disagreement is allowed only within one cell of max_range."""
    both = np.isfinite(fast) & np.isfinite(ref)
    assert np.all(np.abs(fast[both] - ref[both]) <= res), np.max(np.abs(fast[both] - ref[both]))
    only = np.isfinite(fast) ^ np.isfinite(ref)
    edge = np.where(np.isfinite(fast), fast, ref)[only]
    assert np.all(edge >= max_range - res), edge


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    h=st.integers(1, 40),
    w=st.integers(1, 40),
    density=st.floats(0.0, 0.4),
    res=st.sampled_from([0.05, 0.1, 0.37]),
)
def test_matches_exact_traversal_on_random_maps(seed: int, h: int, w: int, density: float, res: float) -> None:
    rng = np.random.default_rng(seed)
    mask = rng.random((h, w)) < density
    origin = (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)))
    field = RayField.from_mask(mask, res, origin)
    # poses inside, on and outside the grid
    lo = np.array(origin) - 2 * res
    hi = np.array(origin) + np.array([w, h]) * res + 2 * res
    xy = rng.uniform(lo, hi, size=(6, 2))
    angles = rng.uniform(-np.pi, np.pi, size=(6, 40))
    max_range = float(rng.uniform(0.5, 1.5) * max(h, w) * res)
    fast = cast(field, xy, angles, max_range)
    ref = cast_reference(field, xy, angles, max_range)
    assert fast.shape == (6, 40) and fast.dtype == np.float32
    _agree(fast, ref, res, max_range)


def test_axis_aligned_and_diagonal_rays_exact() -> None:
    mask = np.zeros((30, 20), dtype=bool)
    mask[:, 15] = True  # wall: x in [1.5, 1.6) at 0.1 m cells
    field = RayField.from_mask(mask, 0.1, (0.0, 0.0))
    xy = np.array([[0.55, 1.05]])
    r = cast(field, xy, np.array([0.0, np.pi, np.pi / 2, np.pi / 4]), 5.0)[0]
    assert r[0] == pytest.approx(0.95, abs=1e-5)
    assert np.isinf(r[1]) and np.isinf(r[2])  # leaving the grid = free space
    assert r[3] == pytest.approx(0.95 * np.sqrt(2), abs=1e-4)


def test_miss_value_max_range_and_inside_wall() -> None:
    mask = np.zeros((10, 10), dtype=bool)
    mask[5, 5] = True
    field = RayField.from_mask(mask, 0.1, (0.0, 0.0))
    assert cast(field, np.array([[0.15, 0.15]]), np.array([0.0]), 0.3, miss=0.3)[0, 0] == pytest.approx(0.3)
    assert cast(field, np.array([[0.15, 0.55]]), np.array([0.0]), 0.3)[0, 0] == np.inf  # wall at 0.35 m
    assert cast(field, np.array([[0.15, 0.55]]), np.array([0.0]), 0.36)[0, 0] == pytest.approx(0.35, abs=1e-5)
    assert cast(field, np.array([[0.55, 0.55]]), np.array([1.0]), 3.0)[0, 0] == 0.0


def test_empty_and_degenerate_inputs() -> None:
    field = RayField.from_mask(np.zeros((4, 4), dtype=bool), 0.05, (0.0, 0.0))
    assert np.isinf(cast(field, np.zeros((3, 2)), np.linspace(0, 6, 7), 10.0)).all()
    assert cast(field, np.zeros((0, 2)), np.zeros((0, 5)), 10.0).shape == (0, 5)


def test_matches_reference_on_a_real_map() -> None:
    m = load_map(SHARED_WORLDS / "simple_rooms.yaml")
    field = RayField.from_map(m)
    rng = np.random.default_rng(7)
    free = np.argwhere(m.free_mask)
    xy = m.cell_to_world(free[rng.integers(0, len(free), 8)])
    angles = np.linspace(-np.pi, np.pi, 90, endpoint=False)
    fast = cast(field, xy, angles, 10.0)
    ref = cast_reference(field, xy, angles, 10.0)
    _agree(fast, ref, m.resolution, 10.0)
    assert np.isfinite(fast).mean() > 0.5


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), density=st.floats(0.0, 0.3))
def test_a_rays_range_does_not_depend_on_its_batch(seed: int, density: float) -> None:
    """The last few rays of a batch finish on scalars; one ray alone runs only there: bit for bit the same."""
    rng = np.random.default_rng(seed)
    mask = rng.random((30, 45)) < density
    field = RayField.from_mask(mask, 0.1, (-1.0, 0.5))
    xy = rng.uniform([-1.5, 0.0], [4.0, 4.0], size=(3, 2))
    angles = rng.uniform(-np.pi, np.pi, size=(3, 60))
    batch = cast(field, xy, angles, 4.0)
    alone = [[cast(field, xy[i : i + 1], angles[i, j : j + 1], 4.0)[0, 0] for j in range(60)] for i in range(3)]
    np.testing.assert_array_equal(batch, alone)
