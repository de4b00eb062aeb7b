"""The emulated scanners, by the laser spec's kind (``rplidar-a2``, ``hokuyo``, ``lms200``, ...): one place
that turns a kind into a device speaking that scanner's bytes.

Registered with :func:`p3dx_driver.lasers.open_laser.register_lockstep_laser` when this module is
imported (``open_laser`` loads it on the first ``lockstep://`` spec), so ``open_laser("hokuyo:lockstep://")`` gets an emulated scanner while the drivers know
nothing of the emulator's device classes.
"""

from __future__ import annotations

from collections.abc import Callable

from p3dx_driver.clock import FakeClock
from p3dx_driver.emulator.hokuyo_device import HokuyoConfig, HokuyoDevice
from p3dx_driver.emulator.lms2xx_device import Lms2xxConfig, Lms2xxDevice
from p3dx_driver.emulator.rplidar_device import RangeSource, RplidarConfig, RplidarDevice, circular_room
from p3dx_driver.emulator.site import Site
from p3dx_driver.lasers.client_base import LaserClient
from p3dx_driver.lasers.open_laser import LMS_KINDS, connect_laser, parse_laser_spec, register_lockstep_laser
from p3dx_driver.transport.lockstep import LockstepLink

LaserDevice = RplidarDevice | HokuyoDevice | Lms2xxDevice
#: Truth for an open ``lockstep://`` scanner that was given none: a round room of this radius (m).
DEFAULT_ROOM_RADIUS_M = 3.0


def emulated_laser(kind: str, source_for_range: Callable[[float], RangeSource], now: float, noise: float = 0.0,
                   dropout: float = 0.0, seed: int = 0, baud: int | None = None) -> LaserDevice:
    """The device a laser spec's kind names. ``source_for_range`` gives the truth cast to the scanner's
    own maximum range (12 m for an RPLIDAR A1, 5.6 m for a URG-04LX, ...); ``baud`` the spec's rate, else
    the model's.

    :raises ConfigError: a kind no scanner has."""
    name, model, _, _, default_baud = parse_laser_spec(f"{kind}:emulated")
    baud = baud or default_baud
    if name == "rplidar":
        config = RplidarConfig(model=model or "A1", baud=baud, noise_std_m=noise, dropout_prob=dropout, seed=seed)
        return RplidarDevice(source_for_range(config.limits.range_max), config, now=now)
    if name in LMS_KINDS:
        lconfig = Lms2xxConfig(model=name.upper(), noise_std_m=noise, dropout_prob=dropout, seed=seed)
        return Lms2xxDevice(source_for_range(lconfig.range_max_m), lconfig, now=now)
    hconfig = HokuyoConfig(model=model or "URG-04LX", baud=baud, noise_std_m=noise, dropout_prob=dropout, seed=seed)
    return HokuyoDevice(source_for_range(hconfig.params.dmax_mm / 1000.0), hconfig, now=now)


def laser_device(kind: str, site: Site, noise: float, dropout: float, seed: int) -> LaserDevice:
    """An emulated scanner of the kind a laser spec names, on the site's robot (its pose, its world)."""
    return emulated_laser(kind, site.laser_source, site.robot.now, noise, dropout, seed)


def lockstep_scanner(kind: str, site: Site, clock: FakeClock, noise: float = 0.0, dropout: float = 0.0,
                     seed: int = 0) -> LaserClient:
    """A connected client for an emulated scanner on the site's robot, in lockstep on ``clock``: the dry
    run's, the benchmarks' and the tests' scanner, over the same bytes as a serial port."""
    device = laser_device(kind, site, noise, dropout, seed)
    return connect_laser(kind, LockstepLink(device, clock, baud=device.baud, url=f"{kind}+lockstep://"))


def _lockstep_link(kind: str, baud: int, clock: FakeClock, range_source: RangeSource | None) -> LockstepLink:
    source = range_source or circular_room(DEFAULT_ROOM_RADIUS_M)
    device = emulated_laser(kind, lambda _range_m: source, clock.now(), baud=baud)
    return LockstepLink(device, clock, url=f"{kind}+lockstep://", baud=device.baud)


for _kind in ("rplidar", "hokuyo", *LMS_KINDS):
    register_lockstep_laser(_kind, _lockstep_link)
