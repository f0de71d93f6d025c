"""Signing: our verifier against the MAVLink 2 spec, and against pymavlink's lock-out weakness."""

from __future__ import annotations

import hashlib
import os

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from sphere_mpc.errors import LinkError
from sphere_mpc.link.security import KEY_LEN, SignatureVerifier, Verdict, load_key
from sphere_mpc.link.wire import Encoder, FrameParser

KEY = bytes(range(32))


def _frame(raw: bytes):
    (f,) = FrameParser().feed(raw)
    return f


def _attitude(enc: Encoder) -> bytes:
    return enc.attitude(0.0, np.zeros(3), np.zeros(3))


def _forge_future(raw: bytes, key: bytes | None, future_10us: int = 10**12) -> bytes:
    """Same header, a far-future timestamp, and a signature made with ``key`` (None: garbage)."""
    b = bytearray(raw)
    ts = int.from_bytes(b[-12:-6], "little") + future_10us
    b[-12:-6] = ts.to_bytes(6, "little")
    b[-6:] = hashlib.sha256(key + bytes(b[:-6])).digest()[:6] if key else b"\x00" * 6
    return bytes(b)


def test_signature_matches_spec_formula_computed_independently():
    raw = _attitude(Encoder(255, 190, KEY, link_id=7))
    assert raw[2] & 1  # signed flag
    assert raw[-13] == 7
    assert raw[-6:] == hashlib.sha256(KEY + raw[:-6]).digest()[:6]
    assert SignatureVerifier(KEY).check(_frame(raw)) is Verdict.ACCEPTED


def test_unsigned_wrong_key_and_replay_rejected():
    v = SignatureVerifier(KEY)
    assert v.check(_frame(_attitude(Encoder(255, 190)))) is Verdict.UNSIGNED
    assert v.check(_frame(_attitude(Encoder(255, 190, b"x" * 32)))) is Verdict.BAD_SIGNATURE
    good = _attitude(Encoder(255, 190, KEY))
    assert v.check(_frame(good)) is Verdict.ACCEPTED
    assert v.check(_frame(good)) is Verdict.REPLAY
    assert v.counts == {"accepted": 1, "unsigned": 1, "bad_signature": 1, "replay": 1, "stream_table_full": 0}


def test_old_recording_on_new_stream_rejected():
    enc = Encoder(255, 190, KEY, link_id=2)
    raw = bytearray(_attitude(enc))
    ts = int.from_bytes(raw[-12:-6], "little") - 2 * 60 * 100_000  # two minutes old
    raw[-12:-6] = ts.to_bytes(6, "little")
    raw[-6:] = hashlib.sha256(KEY + bytes(raw[:-6])).digest()[:6]
    assert SignatureVerifier(KEY).check(_frame(bytes(raw))) is Verdict.REPLAY


def test_forged_future_timestamp_cannot_lock_out_genuine_sender():
    enc = Encoder(255, 190, KEY, link_id=0)
    v = SignatureVerifier(KEY)
    assert v.check(_frame(_attitude(enc))) is Verdict.ACCEPTED
    forged = _forge_future(_attitude(enc), key=None)
    assert v.check(_frame(forged)) is Verdict.BAD_SIGNATURE
    assert v.check(_frame(_forge_future(_attitude(enc), key=b"y" * 32))) is Verdict.BAD_SIGNATURE
    for _ in range(3):
        assert v.check(_frame(_attitude(enc))) is Verdict.ACCEPTED


def test_pymavlink_check_signature_is_locked_out_by_one_forged_packet():
    """Why security.py verifies itself. If pymavlink fixes this, this test says so (and still passes
    our own verifier test above); it documents the installed library's behaviour."""
    enc = Encoder(255, 190, KEY, link_id=0)
    rx = mavlink2.MAVLink(None)
    rx.signing.secret_key = KEY
    assert rx.parse_buffer(_attitude(enc))
    try:
        rx.parse_buffer(_forge_future(_attitude(enc), key=None))
    except mavlink2.MAVError:
        pass
    try:
        locked_out = not rx.parse_buffer(_attitude(enc))
    except mavlink2.MAVError:
        locked_out = True
    if not locked_out:
        pytest.skip("installed pymavlink no longer advances timestamps on bad signatures")
    assert locked_out


def test_streams_are_per_link_id_and_source():
    v = SignatureVerifier(KEY)
    a, b = Encoder(255, 190, KEY, link_id=1), Encoder(255, 190, KEY, link_id=2)
    ra = _attitude(a)
    rb = _attitude(b)
    assert v.check(_frame(rb)) is Verdict.ACCEPTED
    assert v.check(_frame(ra)) is Verdict.ACCEPTED  # another stream: own history, not b's
    assert v.check(_frame(ra)) is Verdict.REPLAY


def test_load_key(tmp_path):
    p = tmp_path / "k.bin"
    p.write_bytes(os.urandom(KEY_LEN))
    assert len(load_key(p)) == KEY_LEN
    with pytest.raises(LinkError, match="does not exist"):
        load_key(tmp_path / "missing")
    (tmp_path / "short").write_bytes(b"abc")
    with pytest.raises(LinkError, match="exactly 32 bytes"):
        load_key(tmp_path / "short")
    with pytest.raises(LinkError, match="cannot read"):
        load_key(tmp_path)  # a directory
    for exc_msg in ("does not exist",):
        try:
            load_key(tmp_path / "missing")
        except LinkError as exc:
            assert "\n" not in str(exc) and exc_msg in str(exc)
