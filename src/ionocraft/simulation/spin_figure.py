"""The figure of a run that loses a thruster: the path, the spin rate, the thrusts, the tilt of the spin axis.

For the ``lose-thruster`` scenario (:mod:`ionocraft.simulation.scenarios`)
and any run with a detection (:mod:`ionocraft.simulation.reconfigure`): four
panels against time, each with its unit,

* the position error (x, y, z, mm) from the reference;
* the spin rate: the body rate about the relaxed hover's axis ``n``
  (rad/s; about body z for a run without a relaxed hover);
* the applied thrusts (mN);
* the tilt of the axis from the vertical, ``acos(e_z . R n)`` (deg).

Dashed lines mark the fault and the detection.
"""

from __future__ import annotations

import numpy as np

from ..model.dynamics import quaternion_state
from .figures import _check, _check_vehicle, _figure, _record, _save

__all__ = ["plot_spin"]


def _rotate(q, v):
    """R v (T, 3) for unit quaternions q (T, 4), scalar first, and a body vector v (3,)."""
    w, x, y, z = (q[:, k] for k in range(4))
    vx, vy, vz = v
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    return np.stack([vx + 2 * (w * cx + y * cz - z * cy), vy + 2 * (w * cy + z * cx - x * cz),
                     vz + 2 * (w * cz + x * cy - y * cx)], axis=1)


def plot_spin(result, path=None, vehicle=0, provenance=None):
    """The figure of a run that loses a thruster (see the module).

    Parameters
    ----------
    result : SimulationResult
    path : str, optional
        Write the figure there (.png, .pdf, .svg, ...).
    vehicle : int, optional
        Which vehicle (default 0).
    provenance : dict, optional
        Embedded in the file instead of the result's.

    Returns
    -------
    matplotlib.figure.Figure
    """
    _check(path)
    i = _check_vehicle(result, vehicle)
    settings = (result.provenance or {}).get("settings", {})
    designs = settings.get("relaxed_hover", {}).get("designs", [])
    axis = np.array(designs[0]["axis_body"]) if designs else np.array([0.0, 0.0, 1.0])
    t = result.time
    states = result.states[i]
    ok = np.all(np.isfinite(states), axis=1)
    q = quaternion_state(np.where(ok[:, None], states, 0.0))
    if result.attitude is not None:
        q[:, 6:13] = np.where(ok[:, None], result.attitude[i], q[:, 6:13])
    quat = q[:, 6:10] / np.linalg.norm(q[:, 6:10], axis=1, keepdims=True)
    spin = q[:, 10:13] @ axis
    tilt = np.degrees(np.arccos(np.clip(_rotate(quat, axis)[:, 2], -1.0, 1.0)))
    error = (states[:, [0, 2, 4]] - result.reference[i][[0, 2, 4]]) * 1e3
    fig = _figure(figsize=(9.0, 7.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    for k, name in enumerate("xyz"):
        axes[0].plot(t[ok], error[ok, k], label=name)
    axes[0].set_ylabel("position error (mm)")
    axes[0].legend(loc="upper right", ncols=3)
    axes[1].plot(t[ok], spin[ok])
    axes[1].set_ylabel("spin rate about n (rad/s)")
    thrust = result.thrust_applied[i] * 1e3
    for j in range(thrust.shape[1]):
        axes[2].plot(t[ok], thrust[ok, j], label=f"thruster {j + 1}")
    axes[2].set_ylabel("applied thrust (mN)")
    axes[2].legend(loc="center right", ncols=min(4, thrust.shape[1]))
    axes[3].plot(t[ok], tilt[ok])
    axes[3].set_ylabel("tilt of the axis n (deg)")
    axes[3].set_xlabel("time (s)")
    marks = [(f["at"], "fault") for f in settings.get("faults", []) if f.get("kind") == "off"]
    marks += [(s["detected_s"], "detected") for s in (settings.get("detection") or {}).get("switches", [])]
    for ax in axes:
        for when, _label in marks:
            ax.axvline(when, color="0.5", linestyle="--", linewidth=0.8)
        ax.grid(True, alpha=0.3)
    n_text = ", ".join(f"{c:+.3f}" for c in axis)
    name = result.vehicle_names[i]
    held = np.linalg.norm(error[ok], axis=1)
    fig.suptitle(f"{name}: {result.scenario} ({result.model} model), spin axis n = ({n_text}) in body axes\n"
                 f"largest position error {held.max() if held.size else float('nan'):.3g} mm")
    _save(fig, path, _record(result, provenance))
    return fig
