"""The project's single exception tree.

Every failure the stack raises on purpose derives from :class:`P3dxError`, so the CLI can turn any of
them into one line and a non-zero exit code with a single ``except`` clause::

    P3dxError
    ├── LinkError (also OSError)          opening, reading or writing a link failed
    │   └── LinkTimeout (also TimeoutError)
    ├── ProtocolError                      bytes that do not form a valid packet
    │   ├── ChecksumError                  a frame whose checksum does not match
    │   └── PacketError                    a well-framed packet whose payload is malformed or too short
    ├── HandshakeError                     the far end did not complete the ARCOS sync/open sequence
    ├── NotAPioneerError (HandshakeError)  the far end answered, but is not a Pioneer
    ├── ConnectionLost                     the SIP stream stopped; commands are refused until reconnect
    ├── LaserError                         a scanner misbehaved or is not the named model
    │   └── ScannerStalled                 a streaming scanner went silent, or could not be restarted yet
    ├── BagError                           a bag could not be written or recovered
    ├── PolicyError                        a model file is missing, corrupt or breaks the state contract
    └── ConfigError (also ValueError)      bad URL, parameter, map file or model card

Errors carry their context (raw bytes, stage) as attributes; nothing here logs.
"""

from __future__ import annotations


class P3dxError(Exception):
    """Root of every error this project raises on purpose."""


class LinkError(P3dxError, OSError):
    """Opening, reading or writing a link failed."""


class LinkTimeout(LinkError, TimeoutError):
    """A link operation did not complete in time."""


class ProtocolError(P3dxError):
    """Bytes that do not form a valid packet.

    :ivar raw: the offending bytes, when known.
    """

    def __init__(self, message: str, raw: bytes = b"") -> None:
        super().__init__(message)
        self.raw = bytes(raw)


class ChecksumError(ProtocolError):
    """A frame whose checksum does not match its contents."""

    def __init__(self, raw: bytes, expected: int, actual: int) -> None:
        super().__init__(f"checksum mismatch: computed 0x{expected:04X}, received 0x{actual:04X}", raw)
        self.expected = expected
        self.actual = actual


class PacketError(ProtocolError):
    """A correctly framed packet whose payload is malformed, too short or out of range."""


class HandshakeError(P3dxError):
    """The far end did not complete the ARCOS handshake.

    :ivar stage: the handshake step that failed (``"sync0"``, ``"config"``, ...).
    """

    def __init__(self, message: str, stage: str = "") -> None:
        super().__init__(message)
        self.stage = stage


class NotAPioneerError(HandshakeError):
    """The far end answered, but not as a Pioneer (wrong identity or an unknown subtype)."""


class ConnectionLost(P3dxError):
    """No SIP arrived within the lost-link timeout; commands are refused until a reconnect."""


class LaserError(P3dxError):
    """A laser scanner failed, stopped streaming, or is not the model that was named."""


class ScannerStalled(LaserError):
    """A streaming scanner sent no valid data for the stall timeout, or could not be restarted yet."""


class BagError(P3dxError):
    """A bag could not be written, or an unfinalised one could not be recovered."""


class PolicyError(P3dxError):
    """A policy model is missing, corrupt, or does not match its card and the state contract."""


class ConfigError(P3dxError, ValueError):
    """A bad URL, parameter, map file or model card given by the user."""
