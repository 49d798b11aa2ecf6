"""Make the synthetic flight logs of docs/identify.md: a hidden "real" berkeley-2018 flown open loop.

The real vehicle differs from the file: tilt alpha 0.25 rad (the file, as built: 0.2), inertias 6.0e-10,
5.2e-10, 1.08e-9 kg m^2 (the file's flat plate: 5.58e-10, 5.58e-10, 1.12e-9), roll damping 1e-12 and yaw
damping 2e-12 N m s/rad (the file: 0); its mass is the file's 67 mg (weighed).  It flies the designed input
(``flight.csv``, from ``thrust-design.csv``) and a held-out doublet input (``heldout.csv``); every state column
of ``simulate --csv`` gets Gaussian sensor noise (seeded): 0.1 mm, 1 mm/s, 1 mrad, 10 mrad/s.

    python examples/identify/make_logs.py      (from the repository's root)
"""

from __future__ import annotations

import pathlib

import numpy as np

from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate
from ionocraft.simulation.thrust_input import read_thrust_file

HERE = pathlib.Path(__file__).resolve().parent
TRUTH = {"alpha": 0.25, "inertia": [6.0e-10, 5.2e-10, 1.08e-9], "damping_roll": 1e-12, "damping_yaw": 2e-12}
NOISE = np.array([1e-4, 1e-3] * 3 + [1e-3, 1e-2] * 3)


def fly(thrust_file, out, seed):
    v = load_vehicle("berkeley-2018", {"alpha": TRUTH["alpha"]})
    inp = read_thrust_file(thrust_file, 4)
    res = simulate(v, thrust=inp, inertia_scale=np.array(TRUTH["inertia"]) / v.inertia,
                   damping=[0, 0, 0, TRUTH["damping_roll"], 0, TRUTH["damping_yaw"]], hold="step")
    res.to_csv(out)
    lines = out.read_text().splitlines()
    head, rows = lines[:2], np.loadtxt(lines[2:], delimiter=",")
    rows[:, 1:13] += NOISE * np.random.default_rng(seed).standard_normal((rows.shape[0], 12))
    with open(out, "w") as fh:
        fh.write("# synthetic log: examples/identify/make_logs.py (truth and noise there)\n"
                 + ",".join(head[1].split(",")[:17]) + "\n")
        np.savetxt(fh, rows[:, :17], delimiter=",", fmt=["%.6g"] + ["%.8g"] * 12 + ["%.12g"] * 4)  # time, states, commands


def doublets(path):
    v = load_vehicle("berkeley-2018", {"alpha": 0.2})
    t = np.arange(1501) * 1e-3
    hover = v.weight / 4 / np.cos(0.2)
    d = 0.003 * hover * (((t > 0.1) & (t < 0.2)).astype(float) - ((t >= 0.2) & (t < 0.3))
                        + ((t > 0.5) & (t < 0.6)) - ((t >= 0.6) & (t < 0.7)))
    late = np.roll(d, 800)                           # the same doublets again at 0.9 s, about roll
    u = (hover + np.column_stack([d, -d, d, -d]) + 0.5 * np.column_stack([d, d, -d, -d])
         + 0.5 * np.column_stack([-late, late, late, -late]))
    np.savetxt(path, np.column_stack([t, u]), delimiter=",", fmt="%.10g",
               header="time_s,thrust_1_N,thrust_2_N,thrust_3_N,thrust_4_N", comments="")


if __name__ == "__main__":
    fly(HERE / "thrust-design.csv", HERE / "flight.csv", 1)
    doublets(HERE / "thrust-heldout.csv")
    fly(HERE / "thrust-heldout.csv", HERE / "heldout.csv", 2)
