"""Monte Carlo of the paper's ionocraft under each controller, at thrust-to-weight 1.5, 2 and 3.

For alpha = 0.3 and each thrust-to-weight ratio (max_thrust = ratio x m g / 4),
``--n`` vehicles with 5 % thrust-gain and 5 % mass errors (the options of
``ionocraft simulate --thrust-gain-std 0.05 --mass-std 0.05``, the same
draws for every controller: seed 1) fly the 90-degree yaw step for
``--duration`` seconds under ``lqr``, ``lqr-allocation``, ``lqr-integral`` and
``mpc`` (``--mpc-n`` vehicles: one QP per vehicle and step).  Per controller:
the fraction of runs completed, the median over vehicles of the RMS (over
the run) position error and yaw error, and the median fraction of the time
a thruster sits at a limit.  Prints a Markdown table and writes a figure of
the RMS position error per vehicle (``--plot``).

    python examples/compare_controllers.py --n 1000 --mpc-n 50 --plot controllers.png
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from ionocraft.model.states import state_index
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import Uncertainty, simulate

RATIOS = (1.5, 2.0, 3.0)
CONTROLLERS = ("lqr", "lqr-allocation", "lqr-integral", "mpc")


def figures(run, vehicle):
    """Per vehicle: completed, RMS position error (m), RMS yaw error (rad), fraction of records at a limit."""
    pos = [state_index(s) for s in ("x", "y", "z")]
    x = run.states
    err = x[:, :, pos] - run.reference[:, None, pos]
    yaw = x[:, :, state_index("yaw")] - run.reference[:, None, state_index("yaw")]
    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    with np.errstate(invalid="ignore"):
        rms_pos = np.sqrt(np.nanmean(np.sum(err ** 2, axis=2), axis=1))
        rms_yaw = np.sqrt(np.nanmean(yaw ** 2, axis=1))
    lo, hi = vehicle.thrust_limits.T
    tol = 1e-6 * hi.max()
    app = run.thrust_applied / np.maximum(run.plant["thrust_gain"][:, None, :], 1e-300)   # the command sent
    at_limit = np.any((app <= lo + tol) | (app >= hi - tol), axis=2)
    frac = np.nanmean(np.where(np.isfinite(app[..., 0]), at_limit, np.nan), axis=1)
    completed = np.array([s == "completed" for s in run.stop_reason])
    return completed, rms_pos, rms_yaw, frac


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, default=1000, help="vehicles per ratio and LQR controller")
    parser.add_argument("--mpc-n", type=int, default=50, help="vehicles per ratio for mpc")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated time (s)")
    parser.add_argument("--plot", help="figure of the RMS position errors (.png, .pdf, .svg)")
    args = parser.parse_args(argv)
    base = load_vehicle("paper-ehdav", {"alpha": "0.3"})
    unc = Uncertainty(thrust_gain_std=0.05, mass_std=0.05)
    rows, spread = [], {}
    for ratio in RATIOS:
        vehicle = load_vehicle("paper-ehdav", {"alpha": "0.3", "max_thrust": repr(ratio * base.weight / 4)})
        for name in CONTROLLERS:
            n = args.mpc_n if name == "mpc" else args.n
            run = simulate(vehicle, "yaw-step", duration=args.duration, n_vehicles=n, uncertainty=unc, seed=1,
                           controller=name, progress=False)
            done, rms_pos, rms_yaw, frac = figures(run, vehicle)
            spread[(ratio, name)] = rms_pos
            rows.append((ratio, name, n, done.mean(), np.nanmedian(rms_pos), np.nanpercentile(rms_pos, 95),
                         np.degrees(np.nanmedian(rms_yaw)), np.nanmedian(frac)))
    print("| thrust-to-weight | controller | vehicles | completed | RMS position error, median (p95) | "
          "RMS yaw error, median | time at a limit, median |")
    print("|---|---|---|---|---|---|---|")
    for ratio, name, n, done, med, p95, yaw, frac in rows:
        print(f"| {ratio:g} | {name} | {n} | {100 * done:.1f} % | {1e3 * med:.3g} mm ({1e3 * p95:.3g} mm) | "
              f"{yaw:.3g} deg | {100 * frac:.2f} % |")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(8, 4.5))
        labels, data = [], []
        for ratio in RATIOS:
            for name in CONTROLLERS:
                labels.append(f"{name}\nT/W {ratio:g}")
                data.append(1e3 * spread[(ratio, name)][np.isfinite(spread[(ratio, name)])])
        ax.boxplot(data, whis=(5, 95), showfliers=False)
        ax.set_xticks(range(1, len(labels) + 1), labels, fontsize=7, rotation=90)
        ax.set_yscale("log")
        ax.set_ylabel("RMS position error over the run (mm)")
        ax.set_title(f"paper-ehdav, alpha = 0.3, yaw step, 5 % thrust and mass errors ({args.duration:g} s; "
                     "boxes: quartiles, whiskers 5-95 %)", fontsize=9)
        fig.tight_layout()
        from ionocraft.io.outputs import provenance, save_figure

        record = provenance("figure", vehicle=base, model="paper", seed=1,
                            settings={"script": "examples/compare_controllers.py", "n": args.n, "mpc_n": args.mpc_n,
                                      "duration": args.duration, "ratios": list(RATIOS),
                                      "controllers": list(CONTROLLERS), "scenario": "yaw-step",
                                      "thrust_gain_std": 0.05, "mass_std": 0.05})
        save_figure(fig, args.plot, record)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
