"""The numbers Section 7 prints (Tables 1 and 2), for side-by-side comparison.

Units as printed: Table 1 RMS in 1e-2 rad and computation period in ms;
Table 2 adjusting and recovery times in s, steady-state error and maximum
deviation in 1e-4 rad, RMS in rad.
"""

from __future__ import annotations

__all__ = ["PAPER_TABLE1", "PAPER_TABLE2", "TABLE2_CONTROLLERS"]

#: Table 1: RMS of the estimation error (1e-2 rad) and computation period (ms).
PAPER_TABLE1: dict[str, dict[str, float]] = {
    "conventional": {"e1": 0.951, "e2": 0.998, "e": 1.379, "period_ms": 6.8},
    "new": {"e1": 0.998, "e2": 0.934, "e": 1.367, "period_ms": 5.0},
}

#: Run keys of Table 2's columns, with the paper's names.
TABLE2_CONTROLLERS: dict[str, str] = {
    "smc_rbf_ekf": "SMC+RBF+EKF",
    "smc_do": "SMC+DO",
    "spc_ffc": "SPC+FFC",
}

#: Table 2 as printed, per controller: [link 1, link 2] (RMS: [e1, e2, e]).
PAPER_TABLE2: dict[str, dict[str, list[float]]] = {
    "smc_rbf_ekf": {
        "adjusting_time_s": [0.771, 0.847],
        "recovery_time_s": [0.199, 0.187],
        "steady_state_error_1e-4rad": [0.38, 1.1],
        "maximum_deviation_1e-4rad": [0.4, 1.3],
        "rms_rad": [0.0558, 0.0458, 0.0721],
    },
    "smc_do": {
        "adjusting_time_s": [0.948, 0.860],
        "recovery_time_s": [0.213, 0.191],
        "steady_state_error_1e-4rad": [1.8, 3.6],
        "maximum_deviation_1e-4rad": [2.2, 4.3],
        "rms_rad": [0.0624, 0.0905, 0.0859],
    },
    "spc_ffc": {
        "adjusting_time_s": [1.377, 1.275],
        "recovery_time_s": [1.773, 1.876],
        "steady_state_error_1e-4rad": [22.6, 30.2],
        "maximum_deviation_1e-4rad": [39.0, 72.0],
        "rms_rad": [0.1666, 0.1840, 0.2072],
    },
}
