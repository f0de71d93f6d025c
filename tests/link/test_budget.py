"""Link budget against hand-counted frame sizes and against real encoded frames."""

from __future__ import annotations

import numpy as np

from sphere_mpc.control.base import Command, CommandMode
from sphere_mpc.link.budget import DEFAULT_BAUD, Rates, budget, budget_warning, utilisation
from sphere_mpc.link.wire import Encoder


def test_budget_matches_hand_count():
    b = budget(Rates(), signed=True)
    # SET_ATTITUDE_TARGET: header 10 + payload 39 + CRC 2 + signature 13 = 64 B at 100 Hz
    assert b["uplink"]["SET_ATTITUDE_TARGET"] == 6400
    # ATTITUDE and LOCAL_POSITION_NED: 10 + 28 + 2 + 13 = 53 B at 100 Hz each
    assert b["downlink"]["ATTITUDE"] == b["downlink"]["LOCAL_POSITION_NED"] == 5300
    unsigned = budget(Rates(), signed=False)
    assert b["uplink"]["SET_ATTITUDE_TARGET"] - unsigned["uplink"]["SET_ATTITUDE_TARGET"] == 1300


def test_real_frames_never_exceed_budgeted_size():
    key = bytes(32)
    enc = Encoder(1, 1, key)
    big = np.array([1.0e3, -2.0e3, 3.5e3])
    sizes = {
        "ATTITUDE": len(enc.attitude(1e6, big, big)),
        "LOCAL_POSITION_NED": len(enc.local_position_ned(1e6, 1.5, -0.5)),
        "SYS_STATUS": len(enc.sys_status(12.6)),
        "SET_ATTITUDE_TARGET": len(enc.set_attitude_target(1e6, Command(CommandMode.RATES, big / 1e3, 20.0), 9.5)),
        "TIMESYNC": len(enc.timesync(2**62, 2**62)),
    }
    rates = Rates(command_hz=1, attitude_hz=1, position_hz=1, battery_hz=1, heartbeat_hz=0, timesync_hz=1,
                  statustext_hz=0)
    b = budget(rates, signed=True)
    for name, n in sizes.items():
        budgeted = b["uplink"].get(name) or b["downlink"][name]
        assert n <= budgeted, name


def test_57600_radio_cannot_carry_signed_100hz_but_default_baud_can():
    assert budget_warning(57600) is not None
    assert "57600" in budget_warning(57600)
    assert budget_warning(DEFAULT_BAUD) is None
    u = utilisation(DEFAULT_BAUD)
    assert max(u["uplink"], u["downlink"]) < 0.5  # at least 2x margin each way
