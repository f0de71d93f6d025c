"""Figures drawn from saved runs (simulation code never plots; this module only reads results)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..atomic import atomic_write_bytes  # noqa: E402


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save atomically (see :mod:`sphere_mpc.atomic`) and close the figure."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def plot_runs(results: Sequence, path: str | Path, title: str | None = None) -> Path:
    """Reference and angle, body rate, rotor speeds and altitude of one or more SimResults; runs on the contact
    backend (their counters carry ``contact_fraction``) also get the horizontal position of the cage."""
    contact = any("contact_fraction" in r.counters for r in results)
    n = 5 if contact else 4
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.5 * n), sharex=True)
    ax_name = results[0].scenario.axis
    ai = results[0].scenario.axis_index
    axes[0].plot(results[0].t_s, np.degrees(results[0].reference[:, 1 + ai]), "k--", lw=1.2, label="reference")
    for r in results:
        lbl = r.controller_name
        axes[0].plot(r.t_s, np.degrees(r.euler_rad[:, ai]), lw=1.3, label=lbl)
        axes[1].plot(r.t_s, np.degrees(r.rates_rad_s[:, ai]), lw=1.1, label=lbl)
        axes[3].plot(r.t_s, r.z_m, lw=1.1, label=lbl)
        if contact:
            frac = r.counters.get("contact_fraction")
            extra = f", in contact {frac:.1%} of steps" if frac is not None else ""
            axes[4].plot(r.t_s, r.column("x_m"), lw=1.1, label=f"x ({lbl}{extra})")
            axes[4].plot(r.t_s, r.column("y_m"), lw=1.1, ls="--", label=f"y ({lbl})")
    for r in results:  # a wall hit: where it happened
        t_hit = r.counters.get("impact_time_s")
        if r.scenario.kind == "wall-hit" and t_hit is not None:
            for a in axes:
                a.axvline(t_hit, color="0.5", lw=0.8, ls=":")
            axes[0].annotate("impact", (t_hit, 0.0), xytext=(4, 4), textcoords="offset points", fontsize=8)
    last = results[-1]
    for i in range(4):
        axes[2].plot(last.t_s, last.rotor_speed_rad_s[:, i], lw=1.0, label=f"w{i + 1} ({last.controller_name})")
    axes[0].set_ylabel(f"{ax_name} angle [deg]")
    axes[1].set_ylabel(f"{ax_name} body rate [deg/s]")
    axes[2].set_ylabel("rotor speed [rad/s]")
    axes[3].set_ylabel("altitude z [m]")
    if contact:
        axes[4].set_ylabel("position [m]")
    axes[-1].set_xlabel("time [s]")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    sc = results[0].scenario
    if sc.kind == "wall-hit":
        what = f"wall-hit at {sc.speed_m_s:g} m/s, {sc.wall_angle_deg:g} deg from the wall's normal, {sc.axis} axis"
    elif sc.kind == "ground-roll":
        what = f"ground-roll {sc.axis} {sc.angle_deg:g} deg, thrust {sc.effective_thrust_fraction:g} x hover"
    else:
        what = f"{sc.kind} {sc.axis} {sc.angle_deg:g} deg"
    fig.suptitle(title or f"{what}, latency {sc.latency_s * 1e3:g} ms, loss {sc.loss:g}, seed {sc.seed}, "
                 f"params {results[0].params_name}")
    return save_figure(fig, path)
