"""MAVLink 2 message signing: key files and our own signature verification.

Why not pymavlink's ``MAVLink.check_signature`` (2.4.50, the version this project pins): it stores the
packet's timestamp for the ``(link_id, sysid, compid)`` stream *before* it compares the signature. A
forged packet with a wrong signature, the genuine sender's ids and a timestamp far in the future therefore
advances the stored timestamp, and every later genuine packet is rejected as a replay: one forged packet
locks the genuine sender out (demonstrated in ``tests/link/test_security.py``; see also pymavlink issue
#961 / PR #1087 on how that timestamp is updated). :class:`SignatureVerifier` checks the HMAC first and
updates the stream's timestamp only after a valid signature.

Verification per the MAVLink 2 signing spec (https://mavlink.io/en/guide/message_signing.html):
``signature = sha256(secret_key + header + payload + crc + link_id + timestamp)[:6]``;
a packet is a replay if its timestamp is not above the last accepted one of its
``(sysid, compid, link_id)`` stream; a new stream is accepted if its timestamp is at most one minute
behind the local timestamp (the largest accepted timestamp, or the clock).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import LinkError
from .wire import SIGNATURE_LEN, Frame, signing_timestamp_now

KEY_LEN = 32
NEW_STREAM_WINDOW = 60 * 100_000  # one minute in 10 us units
MAX_STREAMS = 256  # bounded table; full -> new streams are refused (existing ones keep working)


def load_key(path: str | Path) -> bytes:
    """Read a 32-byte shared secret key file; LinkError (one line) if missing, unreadable or wrong size."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise LinkError(f"key file '{p}' does not exist") from None
    except OSError as exc:
        raise LinkError(f"cannot read key file '{p}': {exc.strerror or exc}") from None
    if len(data) != KEY_LEN:
        raise LinkError(f"key file '{p}' must hold exactly {KEY_LEN} bytes, it has {len(data)}")
    return data


class Verdict(enum.Enum):
    ACCEPTED = "accepted"
    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad_signature"
    REPLAY = "replay"
    STREAM_TABLE_FULL = "stream_table_full"


def signature_of(key: bytes, raw_without_signature_tail: bytes) -> bytes:
    """The 6-byte MAVLink 2 signature of everything up to (not including) the signature itself."""
    return hashlib.sha256(key + raw_without_signature_tail).digest()[:6]


@dataclass
class SignatureVerifier:
    """Checks signed frames against one shared key with per-stream replay protection."""

    key: bytes
    local_timestamp: int = field(default_factory=signing_timestamp_now)
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=lambda: {v.value: 0 for v in Verdict})

    def check(self, frame: Frame) -> Verdict:
        verdict = self._check(frame)
        self.counts[verdict.value] += 1
        return verdict

    def _check(self, frame: Frame) -> Verdict:
        if not frame.signed:
            return Verdict.UNSIGNED
        raw = frame.raw
        if not hmac.compare_digest(signature_of(self.key, raw[:-6]), raw[-6:]):
            return Verdict.BAD_SIGNATURE  # no state changes on a bad signature
        ts = frame.signing_timestamp
        stream = (frame.sysid, frame.compid, raw[-SIGNATURE_LEN])
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return Verdict.REPLAY
        else:
            if ts + NEW_STREAM_WINDOW < self.local_timestamp:
                return Verdict.REPLAY  # an old recording played on a stream we have not seen yet
            if len(self.streams) >= MAX_STREAMS:
                return Verdict.STREAM_TABLE_FULL
        self.streams[stream] = ts
        self.local_timestamp = max(self.local_timestamp, ts)
        return Verdict.ACCEPTED
