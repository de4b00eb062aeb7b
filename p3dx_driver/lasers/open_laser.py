"""``open_laser("rplidar:/dev/ttyUSB1")``: the CLI's laser spec to a connected :class:`LaserClient`.

Spec grammar: ``KIND[-MODEL]:PORT[@BAUD]``

* KIND ``rplidar``, MODEL one of :data:`p3dx_driver.lasers.rplidar.protocol.MODELS` (a1, a2, a3, s1);
  the default baud is the model's (115200 A1/A2, 256000 A3/S1; 115200 with no model named).
  ``rplidar-express`` / ``rplidar-a2-express`` use EXPRESS_SCAN.
* KIND ``hokuyo``, MODEL ``urg-04lx`` or ``utm-30lx`` (the protocol module's parameter sets); default
  115200 baud (moot over USB).
* KIND ``lms200`` or ``lms291`` (SICK LMS2xx over RS-232 / RS-422), MODEL ``half`` for 0.5 deg (361
  values) instead of 1 deg (181); BAUD is the rate to stream at (default 38400; 500000 for an LMS291 on
  RS-422): the port opens at the scanner's power-on 9600 and the client switches it.
* PORT a device path (``/dev/ttyUSB1``), ``tcp://HOST:PORT``, or ``lockstep://`` for an emulated scanner
  on a fake clock (``clock``, shared with the robot's lockstep link so both run on one time base), in a
  round room of 3 m radius unless ``range_source`` supplies the truth.

Examples: ``rplidar:/dev/ttyUSB1``, ``rplidar-a2:/dev/ttyUSB1``, ``rplidar-a3:/dev/ttyUSB1@256000``,
``hokuyo:/dev/ttyACM0``, ``hokuyo-utm-30lx:lockstep://``, ``lms200:/dev/ttyUSB1``,
``lms291-half:/dev/ttyUSB1@500000``.
"""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from p3dx_driver.clock import Clock, FakeClock
from p3dx_driver.errors import ConfigError
from p3dx_driver.lasers.client_base import LaserClient
from p3dx_driver.lasers.hokuyo.client import MODEL_PREFIXES, HokuyoClient
from p3dx_driver.lasers.lms2xx import protocol as lms
from p3dx_driver.lasers.lms2xx.client import Lms2xxClient
from p3dx_driver.lasers.rplidar import protocol as rp
from p3dx_driver.lasers.rplidar.client import RplidarClient
from p3dx_driver.transport.link import Link, open_link

if TYPE_CHECKING:
    from p3dx_driver.emulator.rplidar_device import RangeSource

_SPEC = re.compile(r"^(?P<kind>[a-z][a-z0-9]*?)(?:-(?P<model>[a-z0-9-]+?))?(?P<express>-express)?:(?P<port>.+?)(?:@(?P<baud>\d+))?$")
_HOKUYO = {name.lower(): name for name in MODEL_PREFIXES}
LOCKSTEP = "lockstep://"
#: The SICK kinds: one protocol, the LMS291 also on RS-422 at 500 kbaud.
LMS_KINDS = ("lms200", "lms291")
#: The module that registers the emulated scanners (loaded on the first ``lockstep://`` spec).
EMULATOR_LASERS = "p3dx_driver.emulator.lasers"
#: ``lockstep://`` scanners: (the spec's kind part, baud, fake clock, truth or None) -> a link to an
#: emulated device. Filled by the emulator's module :data:`EMULATOR_LASERS` when it is imported, so the
#: drivers name none of its device classes.
LockstepOpener = Callable[[str, int, FakeClock, Any], Link]
_LOCKSTEP_LASERS: dict[str, LockstepOpener] = {}


def register_lockstep_laser(kind: str, opener: LockstepOpener) -> None:
    """Serve ``KIND[-MODEL]:lockstep://`` with ``opener`` (the emulator registers each scanner it has)."""
    _LOCKSTEP_LASERS[kind] = opener


def parse_laser_spec(spec: str) -> tuple[str, str | None, bool, str, int]:
    """``(kind, model, express, port, baud)`` of a spec. :raises ConfigError: one line, with the forms."""
    m = _SPEC.match(spec.strip())
    forms = ("use rplidar[-a1|-a2|-a3|-s1][-express]:PORT[@BAUD], hokuyo[-urg-04lx|-utm-30lx]:PORT or "
             "lms200|lms291[-half]:PORT[@BAUD]")
    if not m:
        raise ConfigError(f"bad laser spec {spec!r}: {forms}")
    kind, model, express, port = m["kind"], m["model"], bool(m["express"]), m["port"]
    if kind == "rplidar":
        if model is not None and model.upper() not in rp.MODELS:
            raise ConfigError(f"unknown RPLIDAR model {model!r} in {spec!r}; known: "
                              f"{', '.join(k.lower() for k in rp.MODELS)}")
        name = model.upper() if model else None
        default_baud = rp.MODELS[name].baudrate if name else 115200
    elif kind == "hokuyo":
        if express:
            raise ConfigError(f"bad laser spec {spec!r}: '-express' is an RPLIDAR mode")
        if model is not None and model not in _HOKUYO:
            raise ConfigError(f"unknown Hokuyo model {model!r} in {spec!r}; known: {', '.join(_HOKUYO)}")
        name = _HOKUYO[model] if model else None
        default_baud = 115200
    elif kind in LMS_KINDS:
        if express or model not in (None, "half"):
            raise ConfigError(f"bad laser spec {spec!r}: an LMS2xx takes only '-half' (0.5 deg)")
        name = model
        default_baud = 38400
        top = 500000 if kind == "lms291" else 38400
        if m["baud"] and (int(m["baud"]) not in lms.BAUD_CODES or int(m["baud"]) > top):
            raise ConfigError(f"an {kind.upper()} streams at {', '.join(str(b) for b in sorted(lms.BAUD_CODES) if b <= top)}"
                              f" baud, not {m['baud']}")
    else:
        raise ConfigError(f"unknown laser kind {kind!r} in {spec!r}: {forms}")
    return kind, name, express, port, int(m["baud"]) if m["baud"] else default_baud


def open_laser(spec: str, *, clock: Clock | None = None, range_source: RangeSource | None = None,
               connect: bool = True) -> LaserClient:
    """Open the port a spec names and (unless ``connect=False``) identify the scanner on it.

    :param clock: for ``lockstep://``, the fake clock the emulated scanner runs on; for a real port it
        must be None or a real clock (the link's own monotonic clock stamps the scans).
    :raises ConfigError: a bad spec, or a fake clock with a real port.
    :raises LinkError: the port cannot be opened.
    :raises LaserError: the port does not answer as the named scanner.
    """
    kind, _, _, port, baud = parse_laser_spec(spec)
    link: Link
    if port.startswith(LOCKSTEP):
        link = _emulated(spec, kind, port, baud, clock, range_source)
    else:
        if isinstance(clock, FakeClock):
            raise ConfigError(f"a fake clock needs a lockstep:// port, not {port!r}")
        link = open_link(port, baud=lms.POWER_ON_BAUD if kind in LMS_KINDS else baud)
    return connect_laser(spec, link, connect=connect)


def connect_laser(spec: str, link: Link, *, connect: bool = True) -> LaserClient:
    """The client a spec names (``rplidar-a2``, ``hokuyo``, ... ; the port part is ignored) on an open link.

    :raises ConfigError: a bad spec. :raises LaserError: the link does not answer as that scanner.
    """
    kind, model, express, _, baud = parse_laser_spec(spec if ":" in spec else f"{spec}:link")
    client: LaserClient
    if kind == "rplidar":
        client = RplidarClient(link, model=model, express=express)
    elif kind in LMS_KINDS:
        client = Lms2xxClient(link, baud=baud, resolution_deg=0.5 if model == "half" else 1.0)
    else:
        client = HokuyoClient(link, model=model)
    if connect:
        try:
            client.connect()
        except BaseException:
            link.close()
            raise
    return client


def _emulated(spec: str, kind: str, port: str, baud: int, clock: Clock | None,
              range_source: RangeSource | None) -> Link:
    if port != LOCKSTEP:
        raise ConfigError(f"emulated lasers take no lockstep options ({port!r}); use {LOCKSTEP}")
    if clock is not None and not isinstance(clock, FakeClock):
        raise ConfigError("a lockstep:// laser needs a FakeClock (or none)")
    if kind not in _LOCKSTEP_LASERS:
        importlib.import_module(EMULATOR_LASERS)  # the emulator registers its scanners on import
    if kind not in _LOCKSTEP_LASERS:
        raise ConfigError(f"no emulated {kind} scanner for {spec!r}")
    return _LOCKSTEP_LASERS[kind](spec.strip().split(":", 1)[0], baud, clock or FakeClock(), range_source)
