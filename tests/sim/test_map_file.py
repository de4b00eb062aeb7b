"""map_server map IO: semantics, round trips, and one-line ConfigErrors for broken files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from p3dx_driver.errors import ConfigError
from p3dx_driver.sim.map_file import OccupancyMap, load_map, save_map
from p3dx_driver.sim.world_spec import BUNDLED_WORLDS

SHARED_WORLDS = BUNDLED_WORLDS  # the dev worlds shipped with the package


def _write(tmp_path: Path, yaml: str, pgm: bytes, name: str = "m") -> Path:
    (tmp_path / f"{name}.pgm").write_bytes(pgm)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml)
    return path


YAML = "image: m.pgm\nresolution: 0.1\norigin: [-1.0, -2.0, 0.0]\nnegate: {neg}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{mode}"


def test_p5_semantics_and_row_flip(tmp_path: Path) -> None:
    # 3 wide x 2 high; the file's first row is the map's top.
    pgm = b"P5\n# a comment\n3 2\n255\n" + bytes([0, 254, 205, 254, 254, 0])
    m = load_map(_write(tmp_path, YAML.format(neg=0, mode="mode: trinary\n"), pgm))
    assert m.occupancy.dtype == np.int8
    np.testing.assert_array_equal(m.occupancy, [[0, 0, 100], [100, 0, -1]])
    assert m.resolution == 0.1 and m.origin == (-1.0, -2.0, 0.0)
    # cell [1, 0] (top-left in the file) is occupied; its centre is at origin + 0.5 cell, 1.5 cells up.
    np.testing.assert_allclose(m.cell_to_world(np.array([1, 0])), [-0.95, -1.85])
    np.testing.assert_array_equal(m.world_to_cell(np.array([-0.95, -1.85])), [1, 0])
    assert m.occupied_mask[1, 0] and not m.occupied_mask[0, 0]


def test_p2_negate_and_maxval(tmp_path: Path) -> None:
    pgm = b"P2\n2 1\n# c\n15\n15 0\n"  # negate: bright = occupied
    m = load_map(_write(tmp_path, YAML.format(neg=1, mode=""), pgm))
    np.testing.assert_array_equal(m.occupancy, [[100, 0]])


def test_scale_mode(tmp_path: Path) -> None:
    pgm = b"P5\n1 1\n255\n" + bytes([128])
    m = load_map(_write(tmp_path, YAML.format(neg=0, mode="mode: scale\n"), pgm))
    assert 1 <= int(m.occupancy[0, 0]) <= 99


@settings(max_examples=30, deadline=None)
@given(
    st.integers(1, 12).flatmap(
        lambda h: st.integers(1, 12).flatmap(
            lambda w: st.lists(st.sampled_from([-1, 0, 100]), min_size=h * w, max_size=h * w).map(
                lambda v: np.array(v, dtype=np.int8).reshape(h, w)
            )
        )
    ),
    st.floats(0.001, 2.0),
    st.tuples(st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-3.2, 3.2)),
)
def test_round_trip_is_exact(tmp_path_factory: pytest.TempPathFactory, grid, res, origin) -> None:
    tmp = tmp_path_factory.mktemp("rt")
    original = OccupancyMap(grid, res, origin)
    yaml_path, pgm_path = save_map(tmp / "out", original)
    assert pgm_path.read_bytes().startswith(b"P5\n")
    back = load_map(yaml_path)
    np.testing.assert_array_equal(back.occupancy, original.occupancy)
    assert back.resolution == original.resolution and back.origin == original.origin


@pytest.mark.parametrize(
    ("yaml", "pgm", "needle"),
    [
        ("image: m.pgm\nresolution: 0.1\n", b"P5\n1 1\n255\n\x00", "lacks origin"),
        ("image: m.pgm\n  - nested\n", b"", "not a 'key: value'"),
        (YAML.format(neg=0, mode="").replace("0.1", "abc"), b"P5\n1 1\n255\n\x00", "resolution"),
        (YAML.format(neg=0, mode="").replace("[-1.0, -2.0, 0.0]", "[1, 2"), b"", "unterminated"),
        (YAML.format(neg=0, mode="mode: fancy\n"), b"P5\n1 1\n255\n\x00", "mode"),
        (YAML.format(neg=0, mode=""), b"P5\n4 4\n255\n\x00\x00", "truncated"),
        (YAML.format(neg=0, mode=""), b"P6\n1 1\n255\n\x00\x00\x00", "not a PGM"),
        (YAML.format(neg=0, mode=""), b"P5\n1 x\n255\n\x00", "corrupt PGM header"),
        (YAML.format(neg=0, mode=""), b"P2\n2 1\n255\n0 zz\n", "non-integer"),
    ],
)
def test_broken_files_raise_config_error(tmp_path: Path, yaml: str, pgm: bytes, needle: str) -> None:
    path = _write(tmp_path, yaml, pgm)
    with pytest.raises(ConfigError, match=needle) as info:
        load_map(path)
    assert "\n" not in str(info.value) and "m." in str(info.value)


def test_missing_image_and_yaml(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="nothere.yaml"):
        load_map(tmp_path / "nothere.yaml")
    path = tmp_path / "m.yaml"
    path.write_text(YAML.format(neg=0, mode="").replace("m.pgm", "gone.pgm"))
    with pytest.raises(ConfigError, match="gone.pgm"):
        load_map(path)


def test_occupancy_map_is_read_only_and_validated() -> None:
    m = OccupancyMap(np.zeros((2, 2)), 0.05, (0, 0, 0))
    with pytest.raises(ValueError):
        m.occupancy[0, 0] = 100
    with pytest.raises(ConfigError):
        OccupancyMap(np.full((2, 2), 101), 0.05, (0, 0, 0))
    with pytest.raises(ConfigError):
        OccupancyMap(np.zeros((2, 2)), 0.0, (0, 0, 0))


@pytest.mark.parametrize("name", ["simple_rooms", "cave", "autolab", "hospital_section"])
def test_shared_worlds_load(name: str) -> None:
    m = load_map(SHARED_WORLDS / f"{name}.yaml")
    assert m.resolution == pytest.approx(0.05)
    assert set(np.unique(m.occupancy)) <= {0, 100}
    # a 1 m obstacle frame surrounds every map
    assert m.occupied_mask[0, :].all() and m.occupied_mask[-1, :].all()
    assert m.occupied_mask[:, 0].all() and m.occupied_mask[:, -1].all()
