"""ROS map_server maps (YAML + PGM) in and out, with map_server's own pixel semantics.

A map file is the contract between the mapper, the world model and every ROS tool a user already has, so
loading follows ``map_server``'s ``image_loader`` exactly: a pixel's occupancy probability is
``(255 - value) / 255`` (or ``value / 255`` when ``negate`` is set), above ``occupied_thresh`` it is occupied,
below ``free_thresh`` free, in between unknown (``trinary``) or a scaled 1..99 (``scale``). The image's first
row is the map's top, so rows are flipped: in memory row 0 is the *bottom* row, which makes
``occupancy[iy, ix]`` grow with world y like every other array in the stack.

The YAML is parsed by a small strict reader of the flat ``key: value`` subset map_server writes, so loading a
map costs no YAML dependency; anything outside that subset is refused rather than guessed at.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from p3dx_driver.errors import ConfigError

#: Occupancy values, as in ``nav_msgs/OccupancyGrid``.
UNKNOWN = -1
FREE = 0
OCCUPIED = 100

#: What :func:`save_map` writes: map_server's defaults, which make a trinary round trip exact.
SAVE_FREE_THRESH = 0.196
SAVE_OCCUPIED_THRESH = 0.65
#: The same thresholds on the 0..100 scale: a ``scale`` value at or above this blocks, below it is free.
OCCUPIED_AT = 65
FREE_BELOW = 20
_PIXEL_FREE, _PIXEL_UNKNOWN, _PIXEL_OCCUPIED = 254, 205, 0

_REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MODES = ("trinary", "scale", "raw")


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """A 2D occupancy grid with its placement in the world.

    :ivar occupancy: int8 array (H, W), indexed ``[iy, ix]``; row 0 is the bottom (smallest world y).
        Values: -1 unknown, 0 free, 100 occupied (1..99 only from ``scale`` maps). Stored read-only.
    :ivar resolution: cell edge length (m).
    :ivar origin: world pose (x m, y m, yaw rad) of the lower-left corner of cell [0, 0]. Like most of the
        ROS stack, the conversions here ignore yaw; it is kept so a saved map says what it was loaded with.
    """

    occupancy: np.ndarray
    resolution: float
    origin: tuple[float, float, float]

    def __post_init__(self) -> None:
        grid = np.array(self.occupancy, dtype=np.int8, copy=True)
        if grid.ndim != 2 or grid.size == 0:
            raise ConfigError(f"occupancy must be a non-empty 2D array, got shape {grid.shape}")
        if int(grid.min()) < UNKNOWN or int(grid.max()) > OCCUPIED:
            raise ConfigError("occupancy values must lie in -1..100")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise ConfigError(f"resolution must be a positive number of metres, got {self.resolution!r}")
        origin = tuple(float(v) for v in self.origin)
        if len(origin) != 3 or not all(math.isfinite(v) for v in origin):
            raise ConfigError(f"origin must be three finite numbers (x, y, yaw), got {self.origin!r}")
        grid.setflags(write=False)
        object.__setattr__(self, "occupancy", grid)
        object.__setattr__(self, "resolution", float(self.resolution))
        object.__setattr__(self, "origin", origin)

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) in cells."""
        return self.occupancy.shape  # type: ignore[return-value]

    @cached_property
    def occupied_mask(self) -> np.ndarray:
        """Bool (H, W), read-only: cells that block a beam or a robot (value >= :data:`OCCUPIED_AT`).
        Computed once: the map never changes, and a 100 m map's mask costs 0.4 ms a time."""
        return _read_only(self.occupancy >= OCCUPIED_AT)

    @cached_property
    def free_mask(self) -> np.ndarray:
        """Bool (H, W), read-only: cells known to be free (0 <= value < :data:`FREE_BELOW`)."""
        return _read_only((self.occupancy >= FREE) & (self.occupancy < FREE_BELOW))

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """Cell indices ``(iy, ix)`` (int64, shape (..., 2)) containing world points ``(x, y)`` (..., 2).

        Indices are not clipped: use :meth:`in_bounds` before indexing.
        """
        p = np.asarray(xy, dtype=np.float64)
        ix = np.floor((p[..., 0] - self.origin[0]) / self.resolution)
        iy = np.floor((p[..., 1] - self.origin[1]) / self.resolution)
        return np.stack([iy, ix], axis=-1).astype(np.int64)

    def cell_to_world(self, ij: np.ndarray) -> np.ndarray:
        """World centres ``(x, y)`` (float64, shape (..., 2)) of cells ``(iy, ix)`` (..., 2)."""
        c = np.asarray(ij, dtype=np.float64)
        x = self.origin[0] + (c[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (c[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def in_bounds(self, ij: np.ndarray) -> np.ndarray:
        """Bool (...,): which cell indices ``(iy, ix)`` lie inside the grid."""
        c = np.asarray(ij)
        h, w = self.shape
        return (c[..., 0] >= 0) & (c[..., 0] < h) & (c[..., 1] >= 0) & (c[..., 1] < w)


@dataclass(frozen=True)
class MapMetadata:
    """A map_server YAML's fields, checked."""

    image: str
    resolution: float
    origin: tuple[float, float, float]
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str


def parse_map_yaml(text: str, path: Path) -> MapMetadata:
    """The fields of a map_server YAML (pure: ``path`` only names the file in messages).

    :raises ConfigError: malformed, a key missing, a value of the wrong kind or out of range.
    """
    fields = _parse_flat_yaml(text, path)
    missing = [k for k in _REQUIRED_KEYS if k not in fields]
    if missing:
        raise ConfigError(f"{path}: map YAML lacks {', '.join(missing)}")
    image = _as_str(fields["image"], "image", path)
    resolution = _as_float(fields["resolution"], "resolution", path)
    origin = fields["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ConfigError(f"{path}: origin must be a list [x, y, yaw]")
    origin_xyz = tuple(_as_float(v, "origin", path) for v in origin)
    if not all(math.isfinite(v) for v in origin_xyz):
        raise ConfigError(f"{path}: origin must be finite")
    negate = _as_bool(fields["negate"], path)
    occ_th = _as_float(fields["occupied_thresh"], "occupied_thresh", path)
    free_th = _as_float(fields["free_thresh"], "free_thresh", path)
    mode = _as_str(fields.get("mode", "trinary"), "mode", path)
    if mode not in _MODES:
        raise ConfigError(f"{path}: mode must be one of {', '.join(_MODES)}, got {mode!r}")
    if not 0.0 <= free_th <= occ_th <= 1.0:
        raise ConfigError(f"{path}: need 0 <= free_thresh <= occupied_thresh <= 1")
    if not (math.isfinite(resolution) and resolution > 0):
        raise ConfigError(f"{path}: resolution must be positive")
    return MapMetadata(image, resolution, origin_xyz, negate, occ_th, free_th, mode)  # type: ignore[arg-type]


def load_map(yaml_path: str | Path) -> OccupancyMap:
    """Load a map_server map.

    :raises ConfigError: the YAML is malformed or lacks a key, or the image is missing or not a valid PGM;
        the message names the offending file.
    """
    path = Path(yaml_path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read map YAML ({exc})") from None
    meta = parse_map_yaml(text, path)
    image_path = Path(meta.image) if Path(meta.image).is_absolute() else path.parent / meta.image
    pixels = read_pgm(image_path)
    grid = _pixels_to_occupancy(pixels, negate=meta.negate, occ_th=meta.occupied_thresh, free_th=meta.free_thresh,
                                mode=meta.mode)
    return OccupancyMap(np.flipud(grid), meta.resolution, meta.origin)


def save_map(stem_path: str | Path, occupancy_map: OccupancyMap) -> tuple[Path, Path]:
    """Write ``<stem>.yaml`` and ``<stem>.pgm`` (P5, trinary, map_server thresholds).

    -1/0/100 survive a reload exactly; a ``scale`` value 1..99 is written as the class
    :attr:`OccupancyMap.occupied_mask` / :attr:`OccupancyMap.free_mask` give it, else unknown.

    :returns: (yaml_path, pgm_path).
    """
    stem = Path(stem_path)
    if stem.suffix in (".yaml", ".pgm"):
        stem = stem.with_suffix("")
    yaml_path, pgm_path = stem.with_suffix(".yaml"), stem.with_suffix(".pgm")
    pixels = np.full(occupancy_map.shape, _PIXEL_UNKNOWN, dtype=np.uint8)
    pixels[occupancy_map.free_mask] = _PIXEL_FREE
    pixels[occupancy_map.occupied_mask] = _PIXEL_OCCUPIED
    pixels = np.flipud(pixels)
    h, w = pixels.shape
    pgm_path.write_bytes(f"P5\n{w} {h}\n255\n".encode("ascii") + pixels.tobytes())
    ox, oy, oyaw = occupancy_map.origin
    yaml_path.write_text(
        f"image: {pgm_path.name}\n"
        f"resolution: {occupancy_map.resolution!r}\n"
        f"origin: [{ox!r}, {oy!r}, {oyaw!r}]\n"
        "negate: 0\n"
        f"occupied_thresh: {SAVE_OCCUPIED_THRESH}\n"
        f"free_thresh: {SAVE_FREE_THRESH}\n"
        "mode: trinary\n",
        encoding="utf-8",
    )
    return yaml_path, pgm_path


def read_pgm(path: Path) -> np.ndarray:
    """Read a P5 (binary) or P2 (ASCII) greymap as uint8 (H, W), top row first, scaled to 0..255.

    :raises ConfigError: missing file, not a PGM, or a truncated/corrupt body.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read map image ({exc.strerror or exc})") from None
    return decode_pgm(data, path)


def decode_pgm(data: bytes, path: Path) -> np.ndarray:
    """:func:`read_pgm` on bytes already read (pure: ``path`` only names the file in messages)."""
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise ConfigError(f"{path}: not a PGM image (magic {magic!r}; only P5 and P2 are supported)")
    tokens, body_start = _pgm_header(data, path)
    width, height, maxval = tokens
    if width <= 0 or height <= 0 or not 0 < maxval < 65536:
        raise ConfigError(f"{path}: bad PGM header (width {width}, height {height}, maxval {maxval})")
    count = width * height
    if magic == b"P5":
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        body = data[body_start : body_start + count * dtype.itemsize]
        if len(body) < count * dtype.itemsize:
            raise ConfigError(f"{path}: PGM body truncated ({len(body)} of {count * dtype.itemsize} bytes)")
        values = np.frombuffer(body, dtype=dtype).astype(np.int64)
    else:
        words = _strip_comments(data[body_start:]).split()
        if len(words) < count:
            raise ConfigError(f"{path}: PGM body truncated ({len(words)} of {count} values)")
        try:
            values = np.array([int(w) for w in words[:count]], dtype=np.int64)
        except ValueError:
            raise ConfigError(f"{path}: PGM body holds a non-integer value") from None
        except OverflowError:  # found by fuzzing: a value of 20 digits or more
            raise ConfigError(f"{path}: PGM body holds a value above maxval {maxval}") from None
    if values.size and int(values.max()) > maxval:
        raise ConfigError(f"{path}: PGM value above maxval {maxval}")
    if maxval != 255:
        values = (values * 255 + maxval // 2) // maxval
    return values.astype(np.uint8).reshape(height, width)


def _pgm_header(data: bytes, path: Path) -> tuple[tuple[int, int, int], int]:
    """Width, height, maxval and the offset of the body: three integers after the magic, comments allowed."""
    pos, found = 2, []
    while len(found) < 3:
        while pos < len(data) and (data[pos : pos + 1].isspace() or data[pos : pos + 1] == b"#"):
            if data[pos : pos + 1] == b"#":
                end = data.find(b"\n", pos)
                pos = len(data) if end < 0 else end
            pos += 1
        start = pos
        while pos < len(data) and data[pos : pos + 1].isdigit():
            pos += 1
        if start == pos:
            raise ConfigError(f"{path}: corrupt PGM header")
        found.append(int(data[start:pos]))
    if pos >= len(data) or not data[pos : pos + 1].isspace():
        raise ConfigError(f"{path}: corrupt PGM header")
    return (found[0], found[1], found[2]), pos + 1


def _strip_comments(data: bytes) -> bytes:
    return re.sub(rb"#[^\n]*", b" ", data)


def _pixels_to_occupancy(
    pixels: np.ndarray, *, negate: bool, occ_th: float, free_th: float, mode: str
) -> np.ndarray:
    """map_server's per-pixel rule (image_loader.cpp), vectorised."""
    value = pixels.astype(np.float64)
    if mode == "raw":
        return np.where(value <= OCCUPIED, value, UNKNOWN).astype(np.int8)
    p = value / 255.0 if negate else (255.0 - value) / 255.0
    out = np.full(pixels.shape, UNKNOWN, dtype=np.int8)
    if mode == "scale" and occ_th > free_th:
        between = (p >= free_th) & (p <= occ_th)
        out[between] = (1 + 98 * (p[between] - free_th) / (occ_th - free_th)).astype(np.int8)
    out[p > occ_th] = OCCUPIED
    out[p < free_th] = FREE
    return out


_YamlValue = str | list[str]
_KEY_LINE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\s*:\s*(.*)$")


def _parse_flat_yaml(text: str, path: Path) -> dict[str, _YamlValue]:
    """The map_server subset of YAML: ``key: scalar`` or ``key: [a, b, c]`` per line, ``#`` comments."""
    fields: dict[str, _YamlValue] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = _drop_comment(raw).strip()
        if not line or line == "---":
            continue
        match = _KEY_LINE.match(line)
        if match is None:
            raise ConfigError(f"{path}:{number}: not a 'key: value' line: {raw.strip()!r}")
        key, value = match.group(1), match.group(2).strip()
        if key in fields:
            raise ConfigError(f"{path}:{number}: duplicate key {key!r}")
        if value.startswith("["):
            if not value.endswith("]"):
                raise ConfigError(f"{path}:{number}: unterminated list for {key!r}")
            inner = value[1:-1].strip()
            fields[key] = [_unquote(v.strip()) for v in inner.split(",")] if inner else []
        elif not value:
            raise ConfigError(f"{path}:{number}: {key!r} has no value")
        else:
            fields[key] = _unquote(value)
    return fields


def _drop_comment(line: str) -> str:
    """Cut a ``#`` comment that is outside quotes and starts the line or follows whitespace."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def _unquote(value: str) -> str:
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    return value


def _as_str(value: _YamlValue, key: str, path: Path) -> str:
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{path}: {key} must be a non-empty string")
    return value


def _as_float(value: _YamlValue, key: str, path: Path) -> float:
    try:
        if isinstance(value, list):
            raise ValueError
        return float(value)
    except ValueError:
        raise ConfigError(f"{path}: {key} must be a number, got {value!r}") from None


def _as_bool(value: _YamlValue, path: Path) -> bool:
    text = value.lower() if isinstance(value, str) else ""
    if text in ("0", "false", "no"):
        return False
    if text in ("1", "true", "yes"):
        return True
    raise ConfigError(f"{path}: negate must be 0 or 1, got {value!r}")
