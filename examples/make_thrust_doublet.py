"""Write examples/thrust-roll-doublet.csv: an open-loop roll maneuver for ``ionocraft simulate --thrust-file``.

The paper's ionocraft (preset ``paper-ehdav``) hovers on its trim thrust, then
asks for a roll torque of +TORQUE, -TORQUE, -TORQUE, +TORQUE for 10 ms each
(a doublet of roll rate), and hovers again: the thrusts of each phase are the
least-norm solution of the allocation for (vertical force m g, the roll
torque, zero pitch and yaw torque).  The vehicle rolls out to about 0.2 deg
and back, and ends level with zero roll rate, but drifting sideways: the
tilt pointed its thrust sideways for 40 ms, and there is no feedback.

Run ``python examples/make_thrust_doublet.py`` from the repository root.
"""

from __future__ import annotations

import numpy as np

import ionocraft
from ionocraft.model.vehicle import load_vehicle

TORQUE_NM = 2e-8          # roll torque of each half of the doublet (N m)
PHASE_S = 0.01            # duration of each of the four torque phases (s)
END_S = 0.3               # the last row's time: the run's default duration (s)


def main(path="examples/thrust-roll-doublet.csv"):
    vehicle = load_vehicle("paper-ehdav")
    alloc = vehicle.allocation_matrix()[2:]          # rows: force z, torque roll, pitch, yaw
    weight = vehicle.mass * vehicle.gravity

    def thrust(roll_torque):
        return np.linalg.pinv(alloc) @ np.array([weight, roll_torque, 0.0, 0.0])

    start = 0.05
    signs = [0.0, 1.0, -1.0, -1.0, 1.0, 0.0]
    rows = [(0.0, thrust(0.0))] + [(start + k * PHASE_S, thrust(s * TORQUE_NM)) for k, s in enumerate(signs[1:])]
    rows.append((END_S, thrust(0.0)))
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(f"# made by examples/make_thrust_doublet.py (ionocraft {ionocraft.__version__}): vehicle paper-ehdav,"
                 f" roll torque +, -, -, + {TORQUE_NM:g} N m for {PHASE_S:g} s each from t = {start:g} s; each row held"
                 " until the next\n")
        fh.write("time_s," + ",".join(f"thrust_{k}_N" for k in range(1, vehicle.n_thrusters + 1)) + "\n")
        for t, u in rows:
            fh.write(f"{t:g}," + ",".join(f"{x:.10g}" for x in u) + "\n")


if __name__ == "__main__":
    main()
