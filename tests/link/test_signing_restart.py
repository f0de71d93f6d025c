"""Replay protection survives a SITL restart: signed packets recorded in run 1 are refused by run 2, after a
clean stop and after a kill (the state the last periodic save left), and the genuine sender still gets in."""

from __future__ import annotations

import json
import shutil
import socket
import time

import numpy as np
import pytest
from linkhelpers import start_sitl, stop_sitl

from sphere_mpc.control.base import Command, CommandMode
from sphere_mpc.errors import ConfigError
from sphere_mpc.link.security import load_signing_state
from sphere_mpc.link.sitl import SitlConfig
from sphere_mpc.link.transport import UdpTransport
from sphere_mpc.link.wire import Encoder
from sphere_mpc.params import load_params

PARAMS = load_params()
KEY = bytes(range(11, 43))


def _sitl(state_path):
    return start_sitl(SitlConfig(PARAMS, key=KEY, signing_state_path=state_path), UdpTransport(("127.0.0.1", 0)))


def _send_for(sock, target, enc, seconds: float) -> list[bytes]:
    """Signed level-hover commands at 100 Hz; returns them as recorded on the wire."""
    cmd = Command(CommandMode.RATES, np.zeros(3), PARAMS.vehicle.hover_thrust_n)
    sent = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        raw = enc.set_attitude_target(0.0, cmd, PARAMS.vehicle.rotor_thrust_max_n)
        sock.sendto(raw, target)
        sent.append(raw)
        time.sleep(0.01)
    return sent


def _wait_counts(sitl, total: int) -> None:
    end = time.monotonic() + 3.0
    while sitl.stats.commands_accepted + sitl.stats.commands_rejected < total and time.monotonic() < end:
        time.sleep(0.02)


@pytest.mark.parametrize("ending", ["clean stop", "killed"])
def test_packets_recorded_in_run_1_are_replays_in_run_2(tmp_path, ending):
    state = tmp_path / "key.signing-state.json"
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        sitl, th = _sitl(state)
        enc = Encoder(255, 190, KEY, link_id=1)
        recorded = _send_for(sock, sitl.transport.local_address, enc, 1.5)
        _wait_counts(sitl, len(recorded))
        assert sitl.stats.commands_accepted == len(recorded)
        if ending == "killed":  # what SIGKILL leaves: the last once-a-second save, not the one at exit
            shutil.copy(state, tmp_path / "killed.json")
            state = tmp_path / "killed.json"
        stop_sitl(sitl, th)

        sitl2, th2 = _sitl(state)
        try:
            for raw in recorded:
                sock.sendto(raw, sitl2.transport.local_address)
                time.sleep(0.002)
            _wait_counts(sitl2, len(recorded))
            assert sitl2.stats.commands_accepted == 0
            assert sitl2.stats.commands_rejected_replay == len(recorded)
            assert sitl2.mode == "standby"
            # the genuine sender, with new timestamps, still gets in (after the lease, if killed)
            time.sleep(2.0 if ending == "killed" else 0.0)
            fresh = _send_for(sock, sitl2.transport.local_address, enc, 0.2)
            _wait_counts(sitl2, len(recorded) + len(fresh))
            assert sitl2.stats.commands_accepted == len(fresh)
        finally:
            stop_sitl(sitl2, th2)
    finally:
        sock.close()


def test_a_damaged_state_file_is_refused_not_forgotten(tmp_path):
    bad = tmp_path / "s.json"
    for text in ("", "{", "[]", json.dumps({"local_timestamp": 1}), json.dumps({"local_timestamp": 1,
                                                                                 "streams": {"1/2": 3}})):
        bad.write_text(text)
        with pytest.raises(ConfigError, match="not a signing state file"):
            load_signing_state(bad)
    assert load_signing_state(tmp_path / "absent.json") is None


def test_cli_signing_state_needs_a_key_and_defaults_beside_it(tmp_path):
    import argparse

    from sphere_mpc.link.cli import add_sitl_arguments, build_sitl

    p = argparse.ArgumentParser()
    add_sitl_arguments(p)
    with pytest.raises(ConfigError, match="--signing-state needs --key"):
        build_sitl(p.parse_args(["--udp", "127.0.0.1:0", "--signing-state", str(tmp_path / "s.json")]))
    key = tmp_path / "k.key"
    key.write_bytes(KEY)
    sitl, _ = build_sitl(p.parse_args(["--udp", "127.0.0.1:0", "--key", str(key)]))
    sitl.transport.close()
    assert (tmp_path / "k.key.signing-state.json").is_file()  # written at start: an unwritable place fails early
