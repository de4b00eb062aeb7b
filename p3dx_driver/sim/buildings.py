"""Procedural buildings: offices and corridor buildings with narrow doors, thin partitions, long corridors,
dead ends, clutter and walking people.

Why a second generator beside :func:`p3dx_driver.sim.world.generate_world`: its offices have 0.9-1.2 m
doors, 0.1 m walls and rooms no longer than 12 m, so a policy trained and tested only there never meets
what real buildings add: 0.65-0.8 m doors (older buildings; the dev world ``hospital_narrow``), free-standing
partitions whose thin ends a laser sees edge-on, corridors of 15-40 m, and dead ends. Each feature has a
frozen params dataclass; :func:`training_building` and :func:`generalisation_building` are the two presets.

Connectivity guarantee: every cell where the P3-DX fits (cell centre clearance > ``robot_half_width`` +
``margin``, 0.2625 m by default) lies in one 4-connected component. Walls are built with door slots whose
keep-out zones later walls, partitions and clutter avoid (as in world.py's ``_Planner``), so the plan is
connected by construction, and the narrowest door, 0.65 m, leaves 0.325 m either side of its centre line;
a partition or clutter box is kept only if it splits no component near it (:func:`_splits_nothing`); a
final guard fills any pocket that is left (world.py's ``_keep_largest_component``).

Conventions as in world.py: 0.05 m cells, a solid frame (1 m) around the interior, cell (0, 0) with its
lower-left corner at (-frame, -frame), so the interior spans [0, W] x [0, H] in world metres. Cell boxes
are ``(y0, y1, x0, x1)``, half-open, indexed ``[iy, ix]`` with row 0 at the bottom.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.ndimage import label

from p3dx_driver.sim.map_file import FREE, OCCUPIED, OccupancyMap
from p3dx_driver.sim.world import World, _cells, _keep_largest_component, _walkers, centre_clearance

Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class WallParams:
    """:ivar thickness_m: wall thickness range (m), drawn per wall and rounded to whole cells (0.1 or 0.15 m
        at 0.05 m): plasterboard to brick."""

    thickness_m: tuple[float, float] = (0.1, 0.15)


@dataclass(frozen=True)
class DoorParams:
    """Door widths and the space kept clear around them.

    :ivar narrow_m: a narrow door's width range (m), ``[lo, hi)``: older buildings, the hospital_narrow world.
    :ivar wide_m: a wide door's width range (m), ``[lo, hi]``: today's 0.8-1.2 m doorways.
    :ivar narrow_fraction: share of a building's doors that are narrow, rounded up, so every building has at
        least this share (a per-building quota rather than a coin per door, which would leave small offices
        with none).
    :ivar jamb_m: least distance from a door to the end of its wall (m): corners stay corners.
    :ivar approach_m: depth kept free of walls, partitions and clutter in front of and behind a door (m).
    :ivar side_m: how far that keep-out reaches beyond the door's jambs (m).
    """

    narrow_m: tuple[float, float] = (0.65, 0.8)
    wide_m: tuple[float, float] = (0.8, 1.2)
    narrow_fraction: float = 0.4
    jamb_m: float = 0.3
    approach_m: float = 0.8
    side_m: float = 0.2


@dataclass(frozen=True)
class OfficeParams:
    """The office plan: a binary space partition into rooms, a cut across a wide region being a corridor.

    :ivar min_room_m: no room is narrower than this (m).
    :ivar leaf_span_m: a region narrower than this may stay one room even though it could be split...
    :ivar leaf_p: ...with this probability; larger values leave open-plan areas.
    :ivar corridor_span_m: a cut across a region wider than this may be a corridor (two walls)...
    :ivar corridor_p: ...with this probability.
    :ivar corridor_width_m: corridor width range (m).
    """

    min_room_m: float = 2.4
    leaf_span_m: float = 6.0
    leaf_p: float = 0.15
    corridor_span_m: float = 7.2
    corridor_p: float = 1.0
    corridor_width_m: tuple[float, float] = (1.6, 2.2)


@dataclass(frozen=True)
class CorridorParams:
    """The corridor plan: a lobby at one end, one long corridor with rooms off both sides through doors, and
    either a block of rooms behind a door at the far end or a doorless dead-end stub.

    :ivar width_m: corridor width range (m).
    :ivar length_m: corridor length range (m), capped by the building.
    :ivar room_width_m: width range (m) of the rooms along the corridor (each is split further when deep).
    :ivar lobby_m: depth range (m) of the open lobby the corridor starts from.
    :ivar stub_m: length range (m) of the doorless last stretch of a dead-end corridor.
    :ivar lobby_door_p: chance that the first room on a side also opens onto the lobby (a loop).
    """

    width_m: tuple[float, float] = (1.6, 2.2)
    length_m: tuple[float, float] = (15.0, 40.0)
    room_width_m: tuple[float, float] = (2.5, 5.0)
    lobby_m: tuple[float, float] = (3.0, 6.0)
    stub_m: tuple[float, float] = (2.0, 4.0)
    lobby_door_p: float = 0.5


@dataclass(frozen=True)
class PartitionParams:
    """Free-standing thin walls inside rooms and open areas (office screens, half-height dividers).

    :ivar count: partitions to place (fewer when the rooms leave no room for them).
    :ivar thickness_m: thickness range (m), rounded to whole cells (0.05 or 0.1 m).
    :ivar length_m: length range (m).
    :ivar end_gap_m: free gap (m) kept beyond each open end, and beside the partition when it is placed.
    :ivar both_open_p: chance that both ends are open; otherwise one end touches the room's wall.
    """

    count: int = 0
    thickness_m: tuple[float, float] = (0.05, 0.1)
    length_m: tuple[float, float] = (1.5, 5.0)
    end_gap_m: float = 0.7
    both_open_p: float = 0.5


@dataclass(frozen=True)
class ClutterParams:
    """:ivar count: boxes to drop (fewer when they would block a door or cut off free space).
    :ivar size_m: box edge range (m), drawn per edge."""

    count: int = 8
    size_m: tuple[float, float] = (0.3, 0.8)


@dataclass(frozen=True)
class BuildingParams:
    """Everything :func:`generate_building` draws from.

    :ivar size_m: free interior (width, height) in metres.
    :ivar plan: ``"office"`` (space partition) or ``"corridor"`` (lobby, long corridor, rooms off it).
    :ivar people: walkers on straight out-and-back paths (world.py's walkers: 1-6 m, 0.4-1.2 m/s).
    :ivar robot_half_width: half the P3-DX's width (m): 0.425 m / 2.
    :ivar margin: added to ``robot_half_width`` for the connectivity guarantee (m).
    """

    size_m: tuple[float, float] = (12.0, 10.0)
    plan: str = "office"
    resolution: float = 0.05
    frame_m: float = 1.0
    walls: WallParams = field(default_factory=WallParams)
    doors: DoorParams = field(default_factory=DoorParams)
    office: OfficeParams = field(default_factory=OfficeParams)
    corridor: CorridorParams = field(default_factory=CorridorParams)
    partitions: PartitionParams = field(default_factory=PartitionParams)
    clutter: ClutterParams = field(default_factory=ClutterParams)
    people: int = 3
    robot_half_width: float = 0.2125
    margin: float = 0.05

    def __post_init__(self) -> None:
        if self.plan not in ("office", "corridor"):
            raise ValueError(f"plan must be 'office' or 'corridor', got {self.plan!r}")
        narrowest = _cells(self.doors.narrow_m[0], self.resolution) * self.resolution
        if narrowest / 2 <= self.robot_half_width + self.margin:
            raise ValueError(f"a {narrowest} m door leaves no room for the robot "
                             f"({self.robot_half_width} m half width + {self.margin} m margin)")


@dataclass(frozen=True)
class Door:
    """One door as built.

    :ivar cells: the opening's cell box (y0, y1, x0, x1), through the full wall thickness.
    :ivar in_vertical_wall: the wall runs along y, so the door is passed along x.
    :ivar width_m: clear width (m).
    :ivar centre: world (x, y) of the opening's centre (m).
    """

    cells: Box
    in_vertical_wall: bool
    width_m: float
    centre: tuple[float, float]


@dataclass(frozen=True)
class Partition:
    """One free-standing partition.

    :ivar cells: its cell box.
    :ivar open_ends: cell boxes of the gaps kept free beyond its open ends (``end_gap_m`` long, as wide as
        the partition is thick): one or two.
    """

    cells: Box
    open_ends: tuple[Box, ...]


@dataclass(frozen=True, eq=False)
class Building:
    """A generated building: the world and the record of what was built in it.

    :ivar world: the world (static map and people).
    :ivar params: what it was drawn from.
    :ivar doors: every door.
    :ivar partitions: every partition.
    """

    world: World
    params: BuildingParams
    doors: tuple[Door, ...]
    partitions: tuple[Partition, ...]


def generate_building(seed: int, params: BuildingParams = BuildingParams()) -> Building:
    """A building drawn from ``params``; the same seed and params give the same bytes."""
    rng = np.random.default_rng(seed)
    res = params.resolution
    w, h = _cells(params.size_m[0], res), _cells(params.size_m[1], res)
    transpose = params.plan == "corridor" and h > w  # the corridor plan is laid out along its longer side
    layout = _Layout(rng, params, (w, h) if transpose else (h, w))
    if params.plan == "office":
        layout.split(layout.interior)
    else:
        layout.corridor_plan()
    layout.open_doors()
    for _ in range(4 * params.partitions.count):
        if len(layout.partitions) >= params.partitions.count:
            break
        layout.partition()
    layout.clutter(params.clutter.count)
    if params.plan == "corridor":  # lobby at either end, rooms mirrored
        layout.orient(transpose, bool(rng.random() < 0.5), bool(rng.random() < 0.5))
    occ = _keep_largest_component(layout.occ, res, layout.fit_radius)
    grid = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    origin = -layout.border * res
    world = World.from_map(OccupancyMap(grid, res, (origin, origin, 0.0)))
    world = replace(world, people=_walkers(rng, world, params.people))
    doors = tuple(Door(box, vertical, ((box[1] - box[0]) if vertical else (box[3] - box[2])) * res,
                       (origin + 0.5 * (box[2] + box[3]) * res, origin + 0.5 * (box[0] + box[1]) * res))
                  for box, vertical in layout.doors)
    partitions = tuple(Partition(box, ends) for box, ends in layout.partitions)
    return Building(world, params, doors, partitions)


def training_params(seed: int) -> BuildingParams:
    """The training preset's draw: a small office of 6-12 m x 5-10 m interior (the training worlds' size,
    ``SimConfig.world_size_m``) with 4-14 clutter boxes (``SimConfig.clutter``), 0-4 people
    (``SimConfig.n_people_max``), 0-2 partitions, and the narrow-door quota."""
    rng = np.random.default_rng([seed, 29])
    size = (float(rng.uniform(6.0, 12.0)), float(rng.uniform(5.0, 10.0)))
    return BuildingParams(size_m=size, plan="office",
                          partitions=PartitionParams(count=int(rng.integers(0, 3))),
                          clutter=ClutterParams(count=int(rng.integers(4, 15))),
                          people=int(rng.integers(0, 5)))


def training_building(seed: int) -> World:
    """A small office like the training worlds, with narrow doors and partitions (:func:`training_params`)."""
    return generate_building(seed, training_params(seed)).world


def generalisation_params(seed: int) -> BuildingParams:
    """The generalisation preset's draw: 20-45 m x 12-30 m, an office plan for even seeds and a corridor
    plan for odd ones (so any run of consecutive seeds mixes both evenly), rooms of at least 3 m with
    some open-plan areas, 3-8 partitions, 10-30 clutter boxes and 2-5 people."""
    rng = np.random.default_rng([seed, 31])
    size = (float(rng.uniform(20.0, 45.0)), float(rng.uniform(12.0, 30.0)))
    return BuildingParams(size_m=size, plan=("office", "corridor")[seed % 2],
                          office=OfficeParams(min_room_m=3.0, leaf_span_m=12.0, leaf_p=0.25, corridor_p=0.7),
                          partitions=PartitionParams(count=int(rng.integers(3, 9))),
                          clutter=ClutterParams(count=int(rng.integers(10, 31))),
                          people=int(rng.integers(2, 6)))


def generalisation_building(seed: int) -> World:
    """A large building unlike the training offices (:func:`generalisation_params`): narrow doors, long
    corridors, partitions, dead ends and people."""
    return generate_building(seed, generalisation_params(seed)).world


def _box_slices(box: Box) -> tuple[slice, slice]:
    return slice(box[0], box[1]), slice(box[2], box[3])


def _splits_nothing(occ: np.ndarray, box: Box, radius: float, resolution: float) -> bool:
    """Whether filling ``box`` leaves every component of the robot's free cells near it in one piece.

    Filling only lowers clearances, and only within ``radius`` of the box. So in a window 1 m wider than
    that on every side (its clearances computed with enough context to be exact), it suffices that the
    cells of each component that still fit afterwards lie in one component: any path that crossed the
    window enters and leaves it through unchanged cells of one component, which are still joined. It can
    refuse a box that a detour outside the window would have made harmless; it never accepts a split.
    """
    reach = math.ceil(radius / resolution) + 1
    look = reach + _cells(1.0, resolution)
    h, w = occ.shape
    y0, y1 = max(box[0] - look - reach, 0), min(box[1] + look + reach, h)
    x0, x1 = max(box[2] - look - reach, 0), min(box[3] + look + reach, w)
    before = occ[y0:y1, x0:x1]
    after = before.copy()
    after[box[0] - y0:box[1] - y0, box[2] - x0:box[3] - x0] = True
    # the window's edge rows lack context unless they are the grid's edge (where the frame is)
    crop = (slice(reach if y0 > 0 else 0, (y1 - y0) - (reach if y1 < h else 0)),
            slice(reach if x0 > 0 else 0, (x1 - x0) - (reach if x1 < w else 0)))
    fits_before = (centre_clearance(before) * resolution > radius)[crop]
    fits_after = (centre_clearance(after) * resolution > radius)[crop]
    lab_before, _ = label(fits_before)
    lab_after, n_after = label(fits_after)
    pairs = np.unique(lab_before[fits_after].astype(np.int64) * (n_after + 1) + lab_after[fits_after])
    return len(np.unique(pairs // (n_after + 1))) == len(pairs)


class _Layout:
    """The occupancy grid under construction, with door keep-outs and the record of what was built.

    Doors are first reserved as slots as wide as the widest door, with their keep-outs; widths are drawn
    only when every slot is known (:meth:`open_doors`), which is what makes the narrow share a quota.
    """

    def __init__(self, rng: np.random.Generator, params: BuildingParams, interior: tuple[int, int]) -> None:
        self.rng, self.p, self.res = rng, params, params.resolution
        b = self.border = self.cells(params.frame_m)
        h, w = interior
        self.occ = np.ones((h + 2 * b, w + 2 * b), dtype=bool)
        self.occ[b:b + h, b:b + w] = False
        self.interior: Box = (b, b + h, b, b + w)
        self.keepout = np.zeros_like(self.occ)
        self.fit_radius = params.robot_half_width + params.margin
        self.slot_cells = self.cells(max(params.doors.wide_m[1], params.doors.narrow_m[1]))
        self.slots: list[tuple[Box, bool]] = []
        self.doors: list[tuple[Box, bool]] = []
        self.rooms: list[Box] = []
        self.partitions: list[tuple[Box, tuple[Box, ...]]] = []

    def cells(self, metres: float) -> int:
        return _cells(metres, self.res)

    def thickness(self) -> int:
        return max(1, self.cells(self.rng.uniform(*self.p.walls.thickness_m)))

    def slot(self, wall: Box, vertical: bool) -> bool:
        """Reserve a door slot in ``wall`` (a box of wall cells; vertical: the wall runs along y), at least
        ``jamb_m`` from its ends when it is long enough; False when the slot does not fit at all."""
        d = self.p.doors
        lo, hi = (wall[0], wall[1]) if vertical else (wall[2], wall[3])
        room = hi - lo - self.slot_cells
        if room < 0:
            return False
        jamb = min(self.cells(d.jamb_m), room // 2)
        start = int(self.rng.integers(lo + jamb, hi - self.slot_cells - jamb + 1))
        stop = start + self.slot_cells
        approach, side = self.cells(d.approach_m), self.cells(d.side_m)
        if vertical:
            box = (start, stop, wall[2], wall[3])
            keep = (start - side, stop + side, wall[2] - approach, wall[3] + approach)
        else:
            box = (wall[0], wall[1], start, stop)
            keep = (wall[0] - approach, wall[1] + approach, start - side, stop + side)
        self.keepout[max(keep[0], 0):keep[1], max(keep[2], 0):keep[3]] = True
        self.slots.append((box, vertical))
        return True

    def open_doors(self) -> None:
        """Draw every slot's door width (the narrow quota first), place it in its slot and open it."""
        d = self.p.doors
        n = len(self.slots)
        narrow = set(self.rng.permutation(n)[:math.ceil(d.narrow_fraction * n - 1e-9)].tolist())
        for k, (box, vertical) in enumerate(self.slots):
            if k in narrow:
                width = int(self.rng.integers(self.cells(d.narrow_m[0]), self.cells(d.narrow_m[1])))
            else:
                width = int(self.rng.integers(self.cells(d.wide_m[0]), self.cells(d.wide_m[1]) + 1))
            start = (box[0] if vertical else box[2]) + int(self.rng.integers(0, self.slot_cells - width + 1))
            door = (start, start + width, box[2], box[3]) if vertical else (box[0], box[1], start, start + width)
            self.occ[_box_slices(door)] = False
            self.doors.append((door, vertical))

    def split(self, region: Box) -> None:
        """Binary space partition of a free region into rooms; every cut wall gets a door slot (a corridor
        cut, two walls, gets one in each), and each cut joins two connected halves, so the whole is connected."""
        o = self.p.office
        y0, y1, x0, x1 = region
        vertical = (x1 - x0) >= (y1 - y0)  # cut across the longer side
        span = (x1 - x0) if vertical else (y1 - y0)
        t = self.thickness()
        min_room = self.cells(o.min_room_m)
        corridor = 0
        if span > self.cells(o.corridor_span_m) and self.rng.random() < o.corridor_p:
            corridor = self.cells(self.rng.uniform(*o.corridor_width_m))
        lo, hi = min_room, span - min_room - t - (corridor + t if corridor else 0)
        if hi < lo or (span < self.cells(o.leaf_span_m) and self.rng.random() < o.leaf_p):
            self.rooms.append(region)
            return
        for _ in range(12):
            at = int(self.rng.integers(lo, hi + 1))
            offsets = [at] + ([at + t + corridor] if corridor else [])
            walls = [(y0, y1, x0 + a, x0 + a + t) if vertical else (y0 + a, y0 + a + t, x0, x1) for a in offsets]
            if not any(self.keepout[_box_slices(wall)].any() for wall in walls):
                break
        else:
            self.rooms.append(region)
            return
        for wall in walls:
            self.occ[_box_slices(wall)] = True
            self.slot(wall, vertical)
        first, after = offsets[0], offsets[-1] + t
        if vertical:
            self.split((y0, y1, x0, x0 + first))
            self.split((y0, y1, x0 + after, x1))
        else:
            self.split((y0, y0 + first, x0, x1))
            self.split((y0 + after, y1, x0, x1))

    def corridor_plan(self) -> None:
        """Lobby at low x, a corridor along x from it, rooms off both sides, the far end a door into a block
        of rooms or a dead-end stub; laid out along x (the caller transposes and mirrors).

        Each room along the corridor gets a door onto it, except in the stub, where a room opens into its
        neighbour instead (a room with one door behind another). Rooms are then split further like offices.
        """
        c, o, rng = self.p.corridor, self.p.office, self.rng
        y_lo, y_hi, x_lo, x_hi = self.interior
        t = self.thickness()
        min_room, min_width = self.cells(o.min_room_m), self.cells(c.room_width_m[0])
        width = self.cells(rng.uniform(*c.width_m))
        xl = x_lo + self.cells(rng.uniform(*c.lobby_m))  # lobby wall
        xa = xl + t  # rooms and corridor walls start here
        lo_y, hi_y = y_lo + min_room + t, y_hi - min_room - t - width
        if hi_y < lo_y or x_hi - xa < min_width + self.slot_cells:
            raise ValueError(f"a {self.p.size_m} m building is too small for the corridor plan")
        yc0 = int(rng.integers(lo_y, hi_y + 1))
        yc1 = yc0 + width
        xb = xl + min(self.cells(rng.uniform(*c.length_m)), x_hi - xl)  # corridor end
        end_block = x_hi - (xb + t) >= min_room
        if not end_block:
            xb = x_hi
        for wall in ((y_lo, yc0, xl, xa), (yc1, y_hi, xl, xa), (yc0 - t, yc0, xa, xb), (yc1, yc1 + t, xa, xb)):
            self.occ[_box_slices(wall)] = True
        approach, side = self.cells(self.p.doors.approach_m), self.cells(self.p.doors.side_m)
        self.keepout[yc0 - side:yc1 + side, xl - approach:xa + approach] = True  # the corridor's mouth
        if end_block:
            self.occ[y_lo:y_hi, xb:xb + t] = True
            self.slot((yc0, yc1, xb, xb + t), vertical=True)
        stub_end = xb if end_block else xb - self.cells(rng.uniform(*c.stub_m))
        rooms = []
        for sy0, sy1, wall_rows in ((y_lo, yc0 - t, (yc0 - t, yc0)), (yc1 + t, y_hi, (yc1, yc1 + t))):
            x = xa
            while x < xb:
                seg = self.cells(rng.uniform(*c.room_width_m))
                if xb - (x + seg + t) < min_width:
                    seg = xb - x
                else:
                    self.occ[sy0:sy1, x + seg:x + seg + t] = True
                room = (sy0, sy1, x, x + seg)
                if not self.slot((*wall_rows, x, min(x + seg, stub_end)), vertical=False):
                    self.slot((sy0, sy1, x - t, x), vertical=True)  # into the room before (or the lobby)
                elif x == xa and rng.random() < c.lobby_door_p:
                    self.slot((sy0, sy1, xl, xa), vertical=True)
                rooms.append(room)
                x += seg + t
        for room in rooms:
            self.split(room)
        if end_block:
            self.split((y_lo, y_hi, xb + t, x_hi))
        self.rooms.append((y_lo, y_hi, x_lo, xl))  # the lobby: an open area

    def partition(self) -> None:
        """Try once to stand a partition in a room (drawn by area): at least ``end_gap_m`` from everything
        beside it and beyond its open ends, off every door's keep-out, splitting nothing."""
        pp, rng = self.p.partitions, self.rng
        if not self.rooms:
            return
        area = np.array([(r[1] - r[0]) * (r[3] - r[2]) for r in self.rooms], dtype=np.float64)
        ry0, ry1, rx0, rx1 = self.rooms[int(rng.choice(len(area), p=area / area.sum()))]
        along_x = bool(rng.random() < 0.5)
        thick = max(1, self.cells(rng.uniform(*pp.thickness_m)))
        gap = self.cells(pp.end_gap_m)
        both = bool(rng.random() < pp.both_open_p)
        extent, across = (rx1 - rx0, ry1 - ry0) if along_x else (ry1 - ry0, rx1 - rx0)
        length = min(self.cells(rng.uniform(*pp.length_m)), extent - (2 if both else 1) * gap)
        if length < self.cells(pp.length_m[0]) or across - 2 * gap - thick < 0:
            return
        c = int(rng.integers(gap, across - gap - thick + 1))
        if both:
            s = int(rng.integers(gap, extent - gap - length + 1))
        else:
            s = 0 if rng.random() < 0.5 else extent - length  # one end against the room's wall
        low_open, high_open = s > 0, s + length < extent

        def box(a0: int, a1: int, c0: int, c1: int) -> Box:
            """(along, across) offsets in the room to a grid box."""
            return (ry0 + c0, ry0 + c1, rx0 + a0, rx0 + a1) if along_x else (ry0 + a0, ry0 + a1, rx0 + c0, rx0 + c1)

        part = box(s, s + length, c, c + thick)
        zone = box(s - gap if low_open else s, s + length + gap if high_open else s + length, c - gap, c + thick + gap)
        if self.occ[_box_slices(zone)].any() or self.keepout[_box_slices(part)].any():
            return
        if not _splits_nothing(self.occ, part, self.fit_radius, self.res):
            return
        ends = tuple(box(a0, a1, c, c + thick) for a0, a1, is_open in
                     ((s - gap, s, low_open), (s + length, s + length + gap, high_open)) if is_open)
        self.occ[_box_slices(part)] = True
        for end in ends:
            self.keepout[_box_slices(end)] = True
        self.partitions.append((part, ends))

    def clutter(self, count: int) -> None:
        """Drop up to ``count`` boxes (3 tries each) where they touch no keep-out and split nothing."""
        cp, rng = self.p.clutter, self.rng
        y_lo, y_hi, x_lo, x_hi = self.interior
        placed = 0
        for _ in range(3 * count):
            if placed >= count:
                return
            bw, bh = self.cells(rng.uniform(*cp.size_m)), self.cells(rng.uniform(*cp.size_m))
            x, y = int(rng.integers(x_lo, x_hi - bw + 1)), int(rng.integers(y_lo, y_hi - bh + 1))
            box = (y, y + bh, x, x + bw)
            if self.keepout[_box_slices(box)].any() or self.occ[_box_slices(box)].all():
                continue
            if _splits_nothing(self.occ, box, self.fit_radius, self.res):
                self.occ[_box_slices(box)] = True
                placed += 1

    def orient(self, transpose: bool, flip_x: bool, flip_y: bool) -> None:
        """Transpose and mirror the grid and the record of doors and partitions (rooms and keep-outs are
        construction state and are not carried over)."""
        occ = self.occ.T if transpose else self.occ
        h, w = occ.shape

        def moved(b: Box) -> Box:
            y0, y1, x0, x1 = (b[2], b[3], b[0], b[1]) if transpose else b
            if flip_x:
                x0, x1 = w - x1, w - x0
            if flip_y:
                y0, y1 = h - y1, h - y0
            return y0, y1, x0, x1

        self.occ = np.ascontiguousarray(occ[::-1 if flip_y else 1, ::-1 if flip_x else 1])
        self.doors = [(moved(b), vertical != transpose) for b, vertical in self.doors]
        self.partitions = [(moved(b), tuple(moved(e) for e in ends)) for b, ends in self.partitions]


def corridor_loop(length_m: float, width_m: float, *, corridor_m: float = 2.0, seed: int = 0) -> tuple[World, list[tuple[float, float]]]:
    """A ring corridor round a solid core: the loop that a localiser must close, and its centre line.

    ``length_m`` x ``width_m`` is the ring's outer interior; the corridor is ``corridor_m`` wide. Door
    recesses (0.9-1.5 m wide, 0.3 m deep) are cut into both walls every 3-8 m, as along a real
    corridor: they give a matcher features along the axis, but a corridor of recesses at similar spacings
    is also where a matcher can slip by one. Returns the world and the corridor's centre line as
    waypoints, counter-clockwise from the middle of the south leg (where the robot should start, facing
    east); one lap is ``2 (length + width) - 4 corridor`` m.
    """
    rng = np.random.default_rng(seed)
    res, frame = 0.05, 1.0
    w_cells, h_cells = _cells(length_m + 2 * frame, res), _cells(width_m + 2 * frame, res)
    occ = np.ones((h_cells, w_cells), dtype=bool)

    def box(x0: float, y0: float, x1: float, y1: float, value: bool) -> None:
        occ[_cells(y0 + frame, res):_cells(y1 + frame, res), _cells(x0 + frame, res):_cells(x1 + frame, res)] = value

    c = corridor_m
    box(0.0, 0.0, length_m, width_m, False)
    box(c, c, length_m - c, width_m - c, True)  # the core
    legs = (((c, 0.0), (length_m - c, 0.0), "y"), ((c, width_m - c), (length_m - c, width_m - c), "y"),
            ((0.0, c), (0.0, width_m - c), "x"), ((length_m - c, c), (length_m - c, width_m - c), "x"))
    for (ax, ay), (bx, by), across in legs:
        span = (bx - ax) if across == "y" else (by - ay)
        s = rng.uniform(1.0, 4.0)
        while s < span - 2.0:
            wd = rng.uniform(0.9, 1.5)
            for side in (0, 1):
                if rng.random() < 0.5:
                    continue
                if across == "y":  # recess into the outer (side 0) or core (side 1) wall of an east-west leg
                    x0 = ax + s
                    y0 = (ay - 0.3 if ay == 0.0 else ay + c) if side == 0 else (ay + c if ay == 0.0 else ay - 0.3)
                    box(x0, y0, x0 + wd, y0 + 0.3, False)
                else:
                    y0 = ay + s
                    x0 = (ax - 0.3 if ax == 0.0 else ax + c) if side == 0 else (ax + c if ax == 0.0 else ax - 0.3)
                    box(x0, y0, x0 + 0.3, y0 + wd, False)
            s += wd + rng.uniform(3.0, 8.0)
    grid = np.where(occ, OCCUPIED, FREE).astype(np.int8)
    world = World.from_map(OccupancyMap(grid, res, (-frame, -frame, 0.0)))
    h = 0.5 * c
    x_mid = 0.5 * length_m
    route = [(x_mid, h), (length_m - h, h), (length_m - h, width_m - h), (h, width_m - h), (h, h), (x_mid, h)]
    return world, route
