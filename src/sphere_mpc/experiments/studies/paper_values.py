"""The paper's own numbers: real-flight Table IV, the Fig. 18 ARPI values and the figure values the claims quote.

Shown only in columns and claim texts labelled as the paper's; nothing here is computed.
"""

from __future__ import annotations

#: Table IV, angle RMSE [deg] mean and SD over 20 real-flight tracking experiments: (MPC-PID, PID)
PAPER_TABLE4: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "baseline": ((1.01, 0.58), (2.75, 1.02)),
    "+50% drag": ((2.61, 1.24), (3.94, 1.69)),
    "+100% drag": ((4.87, 3.56), (6.11, 2.32)),
    "-30% mass": ((0.81, 0.61), (1.76, 1.10)),
    "+30% mass": ((1.49, 0.64), (3.57, 1.12)),
    "10 ms latency": ((2.15, 0.26), (3.09, 0.11)),
    "30 ms latency": ((2.89, 0.16), (3.98, 0.89)),
    "50 ms latency": ((3.09, 0.69), (4.87, 1.66)),
}
#: Fig. 18 text: "consistently averaging approximately 13" (MPC-PID), "around 9" (PID); no definition given
PAPER_ARPI = {"MPC-PID": 13.0, "PID": 9.0}

#: Fig. 9 text: MPC-PID's overshoot "within 1 degree" for every delay of 0-5 steps
PAPER_FIG9_OVERSHOOT_BOUND_DEG = 1.0


def paper_table4_rows_mpc_pid_lower() -> int:
    """Rows of the paper's Table IV in which MPC-PID's mean RMSE is below its PID's (all of them)."""
    return sum(1 for (mpc_pid, _), (pid, _) in PAPER_TABLE4.values() if mpc_pid < pid)

#: Section V (real-world experiments on the caged vehicle), the numbers its text quotes:
#: Fig. 14 "significant changes in state (30°)"
PAPER_FIG14_ATTITUDE_CHANGE_DEG = 30.0
#: Fig. 15 "a notable reduction of 1.5 seconds in the time required to revert to the initial angle"
PAPER_FIG15_SOONER_S = 1.5
#: Fig. 17 "the desired angles are 12° on the lawn, 10° on hardwood flooring, and 15° on gravel"
PAPER_FIG17_TARGETS_DEG: dict[str, float] = {"lawn": 12.0, "hardwood": 10.0, "gravel": 15.0}
#: Fig. 18 counts "approximately 50 experiments"
PAPER_FIG18_EXPERIMENTS = 50
