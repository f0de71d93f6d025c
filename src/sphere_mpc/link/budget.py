"""Link budget: bytes per second each way at the configured message rates, against a serial baud rate.

Every frame costs MAVLink 2 header 10 + payload + CRC 2 (+ signature 13 when signed) bytes; payloads are
budgeted untrimmed (MAVLink 2 may drop trailing zero bytes, so real traffic is at most this). A UART
sends 10 bits per byte (8N1: start + 8 data + stop).
"""

from __future__ import annotations

from dataclasses import dataclass

from .wire import frame_overhead_bytes, wire_payload_len

BITS_PER_BYTE_8N1 = 10
#: Default serial baud: the signed budget at the default rates uses about a quarter of it (docs/link.md).
DEFAULT_BAUD = 460800
#: ``fly`` warns above this fraction of the link's capacity (radios add framing/retries on top of ours).
WARN_UTILISATION = 0.8


@dataclass(frozen=True)
class Rates:
    """Message rates (Hz) of the link's message set."""

    command_hz: float = 100.0  # SET_ATTITUDE_TARGET, GS -> FC (the outer loop's rate)
    attitude_hz: float = 100.0  # ATTITUDE, FC -> GS
    position_hz: float = 100.0  # LOCAL_POSITION_NED, FC -> GS
    battery_hz: float = 10.0  # SYS_STATUS, FC -> GS
    torque_hz: float = 100.0  # ACTUATOR_CONTROL_TARGET (applied torques, Algorithm 2's residual), FC -> GS
    heartbeat_hz: float = 1.0  # HEARTBEAT, both ways
    timesync_hz: float = 2.0  # TIMESYNC request GS -> FC and its reply FC -> GS
    statustext_hz: float = 1.0  # STATUSTEXT, FC -> GS (events; budgeted at this ceiling)


def _bytes(msg: str, signed: bool) -> int:
    return wire_payload_len(msg) + frame_overhead_bytes(signed)


def budget(rates: Rates = Rates(), signed: bool = True) -> dict:
    """Bytes/s each way, per message and in total."""
    up = {
        "SET_ATTITUDE_TARGET": rates.command_hz * _bytes("SET_ATTITUDE_TARGET", signed),
        "HEARTBEAT": rates.heartbeat_hz * _bytes("HEARTBEAT", signed),
        "TIMESYNC": rates.timesync_hz * _bytes("TIMESYNC", signed),
    }
    down = {
        "ATTITUDE": rates.attitude_hz * _bytes("ATTITUDE", signed),
        "LOCAL_POSITION_NED": rates.position_hz * _bytes("LOCAL_POSITION_NED", signed),
        "SYS_STATUS": rates.battery_hz * _bytes("SYS_STATUS", signed),
        "ACTUATOR_CONTROL_TARGET": rates.torque_hz * _bytes("ACTUATOR_CONTROL_TARGET", signed),
        "HEARTBEAT": rates.heartbeat_hz * _bytes("HEARTBEAT", signed),
        "TIMESYNC": rates.timesync_hz * _bytes("TIMESYNC", signed),
        "STATUSTEXT": rates.statustext_hz * _bytes("STATUSTEXT", signed),
    }
    return {"signed": signed, "uplink_bytes_s": sum(up.values()), "downlink_bytes_s": sum(down.values()),
            "uplink": up, "downlink": down}


def utilisation(baud: int, rates: Rates = Rates(), signed: bool = True) -> dict:
    """Fraction of a UART's capacity each way (a full-duplex link: each direction has the full baud)."""
    b = budget(rates, signed)
    cap = baud / BITS_PER_BYTE_8N1
    return {"baud": baud, "capacity_bytes_s": cap, "uplink": b["uplink_bytes_s"] / cap,
            "downlink": b["downlink_bytes_s"] / cap, "uplink_bytes_s": b["uplink_bytes_s"],
            "downlink_bytes_s": b["downlink_bytes_s"]}


def budget_warning(baud: int, rates: Rates = Rates(), signed: bool = True) -> str | None:
    """A one-line warning when the rates need more than WARN_UTILISATION of ``baud``, else None."""
    u = utilisation(baud, rates, signed)
    worst = max(u["uplink"], u["downlink"])
    if worst <= WARN_UTILISATION:
        return None
    return (f"link budget: {baud} baud carries {u['capacity_bytes_s']:.0f} B/s each way but the configured "
            f"rates need {u['uplink_bytes_s']:.0f} B/s up and {u['downlink_bytes_s']:.0f} B/s down "
            f"({100 * worst:.0f}% of the link{', signed' if signed else ''}); commands and telemetry will be "
            f"delayed or lost - use >= {DEFAULT_BAUD} baud or lower the rates")
