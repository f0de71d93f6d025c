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

Across restarts (the spec: "the last timestamp should be stored in non-volatile memory"): the SITL keeps the
verifier's state in a small JSON file (:func:`save_signing_state`, written atomically) and restores it at
start, so packets recorded in an earlier run are replays in the next one too. While running it stores each
stream's last timestamp plus a two-second lease (``LEASE``), refreshed every second: after a SIGKILL, packets
from the last unsaved second are still refused (and the genuine sender's are refused for at most the rest of
the lease after a restart); a clean exit stores the exact values.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import json
from dataclasses import dataclass, field
from pathlib import Path

from ..atomic import atomic_write_text
from ..errors import ConfigError, LinkError
from .wire import SIGNATURE_LEN, Frame, signing_timestamp_now

KEY_LEN = 32
NEW_STREAM_WINDOW = 60 * 100_000  # one minute in 10 us units
LEASE = 200_000  # 2 s in 10 us units (two save periods): the saved state runs this far ahead while running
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

    def state(self, lease: int = 0) -> dict:
        """What must survive a restart: the local timestamp and every stream's last one (+ ``lease``)."""
        return {"local_timestamp": self.local_timestamp + lease,
                "streams": {f"{s}/{c}/{link}": ts + lease for (s, c, link), ts in self.streams.items()}}

    def restore(self, state: dict) -> None:
        """Resume from :meth:`state` of an earlier run (timestamps only move forward)."""
        self.local_timestamp = max(self.local_timestamp, int(state["local_timestamp"]))
        for name, ts in list(state["streams"].items())[:MAX_STREAMS]:
            key = tuple(int(x) for x in name.split("/"))
            if len(key) != 3:
                raise ValueError(name)
            self.streams[key] = max(self.streams.get(key, 0), int(ts))


def load_signing_state(path: Path) -> dict | None:
    """The state saved by an earlier run, or None if there is none; ConfigError if the file is unreadable
    or not ours (refusing is safer than forgetting: a forgotten state re-opens the replay window)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise ConfigError(f"--signing-state: cannot read '{path}': {exc.strerror or exc}") from None
    try:
        state = json.loads(text)
        SignatureVerifier(b"").restore(state)  # validates the shape
    except (ValueError, KeyError, TypeError, AttributeError):
        raise ConfigError(f"--signing-state: '{path}' is not a signing state file (move it away to start "
                          "afresh)") from None
    return state


def save_signing_state(path: Path, verifier: SignatureVerifier, lease: int = 0) -> None:
    try:
        atomic_write_text(path, json.dumps(verifier.state(lease)))
    except OSError as exc:
        raise ConfigError(f"--signing-state: cannot write '{path}': {exc.strerror or exc}") from None


def default_signing_state_path(key_path: str | Path) -> Path:
    """Beside the key file: ``KEY.signing-state.json``."""
    p = Path(key_path)
    return p.with_name(p.name + ".signing-state.json")
