"""The Hokuyo SCIP 2.0 client (URG-04LX, UTM-30LX): identify, stream MD scans, stop, recover.

Over any :class:`~p3dx_driver.transport.link.Link` (a USB CDC-ACM port such as ``/dev/ttyACM0``, an
emulated scanner on a pty or in lockstep). Wire decoding is :mod:`p3dx_driver.lasers.hokuyo.protocol`.

* :meth:`connect`: ``QT`` (stop a stream a dead client left running) and flush, then ``VV`` (status
  ``00`` and a ``PROT`` field naming SCIP 2.0) and ``PP`` (the geometry). A classic URG that boots in
  SCIP 1.1 is sent ``SCIP2.0`` once before the second ``VV``. A silent port or one that answers with
  something else gives one :class:`LaserError` line within about 3 s.
* :meth:`start`: ``BM`` (``00``, or ``02`` = already on), then ``MD<amin><amax>01000`` (3-character
  values, every scan until ``QT``) and its ``00`` ack.
* Each ``99`` message is one scan; every line's checksum is verified by the codec, and a damaged scan
  is dropped (counted in :attr:`HokuyoClient.scans_rejected`). The stamp is the link-clock time of the
  first beam: arrival minus the time the mirror took from the first to the last requested step.
* :meth:`stop`: ``QT`` (laser off).
"""

from __future__ import annotations

import logging

from p3dx_driver.errors import LaserError, ProtocolError
from p3dx_driver.lasers.client_base import STALL_TIMEOUT_S, STARTUP_GRACE_S, LaserClient
from p3dx_driver.lasers.hokuyo import protocol as scip
from p3dx_driver.transport.link import Link

log = logging.getLogger(__name__)

#: Seconds to wait for each identification reply.
QUERY_TIMEOUT_S = 1.0

#: Models the client can be told to expect: name -> the prefix of PP's MODL field.
MODEL_PREFIXES: dict[str, str] = {
    "URG-04LX": scip.URG_04LX.model.split("(")[0],
    "UTM-30LX": scip.UTM_30LX.model[: len("UTM-30LX")],
}


class HokuyoClient(LaserClient):
    """A SCIP 2.0 Hokuyo scanner on a link.

    :param model: "URG-04LX" or "UTM-30LX" to insist on that model; None accepts any SCIP 2.0 scanner.
    :param start_step, end_step: the steps to stream (default: PP's AMIN..AMAX, the whole field of view).
    :param cluster: adjacent steps merged per beam (1 = none).
    """

    kind = "Hokuyo"

    def __init__(self, link: Link, *, model: str | None = None, start_step: int | None = None,
                 end_step: int | None = None, cluster: int = 1, stall_timeout_s: float = STALL_TIMEOUT_S,
                 auto_recover: bool = True, startup_grace_s: float = STARTUP_GRACE_S) -> None:
        super().__init__(link, stall_timeout_s=stall_timeout_s, auto_recover=auto_recover,
                         startup_grace_s=startup_grace_s)
        if model is not None and model.upper() not in MODEL_PREFIXES:
            raise LaserError(f"unknown Hokuyo model {model!r}; known: {', '.join(MODEL_PREFIXES)}")
        self.model = model.upper() if model else None
        self.start_step, self.end_step, self.cluster = start_step, end_step, cluster
        self.version: dict[str, str] = {}
        self.params: scip.SensorParams | None = None
        self.scans_rejected = 0
        self._decoder = scip.ReplyDecoder()
        self._received = 0
        self._awaiting: bytes | None = None  # echo line of the reply _command waits for
        self._reply: scip.Reply | None = None
        self._request: scip.ScanRequest | None = None

    # ------------------------------------------------------------------ identification
    def _identify(self) -> None:
        self._quit_and_flush()
        vv = self._command(scip.version(), QUERY_TIMEOUT_S)
        if vv is None and not self._received:
            self.link.write(b"SCIP2.0\n")  # a classic URG-04LX may boot in SCIP 1.1
            self._flush(max_s=0.2)
            vv = self._command(scip.version(), QUERY_TIMEOUT_S)
        if vv is None:
            raise LaserError(self._no_answer("VV"))
        if vv.status != scip.STATUS_OK:
            raise LaserError(f"{self.url}: Hokuyo VV refused with status {vv.status!r}")
        try:
            self.version = scip.parse_info(vv)
        except ProtocolError as exc:
            raise LaserError(f"{self.url} answers VV, but not as a SCIP 2.0 scanner: {exc}") from None
        if "SCIP" not in self.version.get("PROT", "").upper().replace(" ", ""):
            raise LaserError(f"{self.url} is not a SCIP 2.0 scanner (PROT {self.version.get('PROT')!r})")
        pp = self._command(scip.parameters(), QUERY_TIMEOUT_S)
        if pp is None or pp.status != scip.STATUS_OK:
            raise LaserError(self._no_answer("PP") if pp is None else f"{self.url}: PP refused ({pp.status!r})")
        try:
            params = scip.SensorParams.from_pp(scip.parse_info(pp))
        except ProtocolError as exc:
            raise LaserError(f"{self.url}: unusable Hokuyo PP reply: {exc}") from None
        if self.model is not None and not params.model.upper().startswith(MODEL_PREFIXES[self.model]):
            raise LaserError(f"{self.url} is a Hokuyo {params.model}, not the {self.model} that was named")
        self.params = params
        self.identity = (f"Hokuyo {params.model} (firmware {self.version.get('FIRM', '?')}, serial "
                         f"{self.version.get('SERI', '?')})")
        log.info("%s on %s", self.identity, self.url)

    def _no_answer(self, what: str) -> str:
        if self._received:
            return (f"{self.url} answers, but not as a SCIP 2.0 scanner ({self._received} bytes that are no "
                    f"reply to {what}: wrong device or baud rate?)")
        return f"no answer from {self.url} to Hokuyo {what} (unplugged, wrong port, or not a Hokuyo?)"

    # ------------------------------------------------------------------ streaming
    def scan_request(self) -> scip.Command:
        """The MD command :meth:`start` sends."""
        p = self.params
        if p is None:
            raise LaserError("connect() first: the scan geometry comes from PP")
        start = p.amin if self.start_step is None else self.start_step
        end = p.amax if self.end_step is None else self.end_step
        return scip.continuous_scan(start, end, self.cluster)

    def _start_stream(self, timeout: float) -> None:
        self._quit_and_flush(max_s=min(0.1, timeout / 3))
        bm = self._command(scip.laser_on(), timeout / 2)
        if bm is None:
            raise LaserError(self._no_answer("BM"))
        if bm.status not in ("00", "02"):
            raise LaserError(f"Hokuyo on {self.url} refused BM with status {bm.status!r} (laser malfunction?)")
        md = self.scan_request()
        self._request = scip.ScanRequest.from_command(md)
        ack = self._command(md, timeout / 2)
        if ack is None:
            raise LaserError(self._no_answer(md.name))
        if ack.status != scip.STATUS_OK:
            raise LaserError(f"Hokuyo on {self.url} refused {md.encode()[:-1].decode()} with status {ack.status!r}")

    def _stop_stream(self) -> None:
        self._quit_and_flush(max_s=0.1)

    def _feed(self, data: bytes, now: float) -> None:
        self._received += len(data)
        before = self._decoder.rejected
        replies = self._decoder.feed(data)
        self.scans_rejected += self._decoder.rejected - before
        p = self.params
        for reply in replies:
            if self._awaiting is not None and reply.echo == self._awaiting:
                self._reply = reply
                continue
            if reply.status != scip.STATUS_SCAN or p is None or reply.echo[:2] not in (b"MD", b"MS"):
                continue
            try:
                data_ = scip.parse_scan(reply)
            except ProtocolError as exc:
                self.scans_rejected += 1
                log.debug("dropped a Hokuyo scan: %s", exc)
                continue
            self._data_seen(now)
            req = data_.request
            sweep = (req.end - req.start + 1) / p.ares * p.scan_time
            self._deliver(scip.to_scan(data_, p, stamp=now - sweep))

    # ------------------------------------------------------------------ commands
    def _command(self, command: scip.Command, timeout: float) -> scip.Reply | None:
        """Send one command and wait for the reply that echoes it (None on timeout)."""
        line = command.encode()
        self._received = 0
        return self._send_and_wait(line, line[:-1], timeout)

    def _quit_and_flush(self, max_s: float = 0.5) -> None:
        self.link.write(scip.quit_().encode())
        self._flush(max_s=max_s)
        self._decoder = scip.ReplyDecoder()
