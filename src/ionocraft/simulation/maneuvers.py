"""Simulating and drawing the nonholonomic yaw turn: cycling runs, the bracket prediction, the LQR comparison.

The loop, its thrust schedule (:mod:`ionocraft.control.schedule`) and its
plans (:mod:`ionocraft.control.planner`) are flown here open loop with
:func:`scipy.integrate.solve_ivp` (DOP853) on the ``rigid_body`` model.

**Prediction from the bracket** (second-order averaging).  With
``xi_i(t) = int_0^t (t - s) tau_i(s) ds`` the doubly integrated roll and
pitch torques of one cycle, the net motion is, to second order in the
amplitude, ``A(xi_roll, xi_pitch) [[f, g_roll], [f, g_pitch]](x0)`` where
``A = 1/2 oint (xi_r dxi_p - xi_p dxi_r)`` is the Levy area and
``g_roll``, ``g_pitch`` are the input fields of unit body torque
(:func:`bracket_prediction`).

**Comparison** (:func:`compare_yaw_turns`): the fastest unsaturated cycling
plan that turns 90 degrees in a whole number of cycles, against an LQR yaw
step of the angled-thruster vehicle (``control.lqr`` on the hover
linearization, Bryson weights, thrusts clipped, the ``yaw-step`` scenario of
:func:`~ionocraft.simulation.core.simulate` with its adaptive method on the
``rigid_body`` model): time to turn, peak roll and pitch, thrust impulse
``int sum_i F_i dt`` (N s) and, where the vehicle file has thruster
electrics, electrical energy (J).

The cycling runs and the bracket prediction are :mod:`ionocraft.simulation.cycling`'s
(re-exported here).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from ..control.planner import plan_yaw_turn
from ..control.schedule import cycling_attitude, cycling_schedule, geometric_phase
from ..errors import ParameterError
from ..io.outputs import atomic_write, check_output_path, figure_formats, jsonable, provenance, save_figure
from ..io.progress import progress_bar
from ..io.reprs import compact_repr
from ..model.states import N_STATES
from ..model.vehicle import load_vehicle
from .core import simulate
from .cycling import (
    _PITCH,
    _ROLL,
    _YAW,
    BracketPrediction,
    ManeuverRun,
    bracket_prediction,
    simulate_cycling,
)

__all__ = [
    "ManeuverRun",
    "simulate_cycling",
    "bracket_prediction",
    "BracketPrediction",
    "YawSweep",
    "yaw_sweep",
    "lqr_yaw_step",
    "compare_yaw_turns",
    "plot_sweep",
    "plot_comparison",
    "write_example_figures",
]

@dataclass(frozen=True, eq=False)
class YawSweep:
    """Yaw gained per cycle over a grid of amplitudes and frequencies.

    Attributes
    ----------
    amplitudes : numpy.ndarray, shape (A,)
        Loop amplitudes (rad).
    frequencies : numpy.ndarray, shape (F,)
        Cycle frequencies (Hz).
    yaw_per_cycle : numpy.ndarray, shape (A, F)
        Simulated yaw change of one cycle (rad).
    predicted : numpy.ndarray, shape (A, F)
        Bracket prediction (rad), from the applied torques.
    geometric : numpy.ndarray, shape (A,)
        Exact geometric phase of the ideal loop (rad).
    saturated : numpy.ndarray of bool, shape (A, F)
    time_to_90 : numpy.ndarray, shape (A, F)
        ``period * (pi/2) / yaw_per_cycle`` (s): time to turn 90 deg by repeating the cycle.
    peak_roll, peak_pitch : numpy.ndarray, shape (A,)
        Peak angles of the loop (rad).
    vehicle_name : str
    """

    __repr__ = compact_repr

    amplitudes: np.ndarray
    frequencies: np.ndarray
    yaw_per_cycle: np.ndarray
    predicted: np.ndarray
    geometric: np.ndarray
    saturated: np.ndarray
    time_to_90: np.ndarray
    peak_roll: np.ndarray
    peak_pitch: np.ndarray
    vehicle_name: str = ""

    def to_dict(self):
        """JSON-ready dictionary."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()}


def yaw_sweep(vehicle, amplitudes=None, frequencies=None, model="rigid_body", progress=None):
    """Simulate one cycle for each amplitude and frequency.

    Parameters
    ----------
    vehicle : Vehicle
    amplitudes : array_like, optional
        Loop amplitudes (rad); default 8 values from 0.01 to 0.4.
    frequencies : array_like, optional
        Frequencies (Hz); default 1, 2, 5, 10, 20, 40.
    model : {'paper', 'rigid_body'}, optional
    progress : callable, optional
        Called as ``progress(done, total)`` after each simulation.

    Returns
    -------
    YawSweep
    """
    amps = np.geomspace(0.01, 0.4, 8) if amplitudes is None else np.asarray(amplitudes, dtype=float)
    freqs = np.array([1.0, 2.0, 5.0, 10.0, 20.0, 40.0]) if frequencies is None else \
        np.asarray(frequencies, dtype=float)
    shape = (amps.size, freqs.size)
    yaw, pred, sat = np.zeros(shape), np.zeros(shape), np.zeros(shape, dtype=bool)
    total, done = amps.size * freqs.size, 0
    for i, a in enumerate(amps):
        for j, nu in enumerate(freqs):
            sch = cycling_schedule(vehicle, a, nu, 1)
            run = simulate_cycling(sch, model=model, samples_per_cycle=200, rtol=1e-9, atol=1e-12)
            yaw[i, j] = run.yaw_per_cycle[0]
            pred[i, j] = bracket_prediction(sch, model=model, samples=4001).yaw
            sat[i, j] = sch.saturated
            done += 1
            if progress is not None:
                progress(done, total)
    geo = np.array([geometric_phase(a) for a in amps])
    with np.errstate(divide="ignore"):
        t90 = np.where(yaw > 0, (math.pi / 2) / np.where(yaw > 0, yaw, 1.0) / freqs[None, :], np.inf)
    peak_r, peak_p = [], []
    for a in amps:
        s = cycling_attitude(np.linspace(0, 1, 2001), a, 1.0)
        peak_r.append(np.abs(s["roll"]).max())
        peak_p.append(np.abs(s["pitch"]).max())
    return YawSweep(amps, freqs, yaw, pred, geo, sat, t90, np.array(peak_r), np.array(peak_p), vehicle.name)


def lqr_yaw_step(vehicle, target_yaw=math.pi / 2, duration=1.0, model="rigid_body", samples=4000,
                 rtol=1e-9, atol=1e-12):
    """Yaw step of a vehicle with yaw authority (angled thrusters) under the hover LQR, thrusts clipped.

    The ``yaw-step`` closed loop of :mod:`ionocraft.simulation` (LQR of
    :func:`ionocraft.control.lqr.hover_lqr` with its Bryson weights, commands clipped
    to the thrust limits) to a given target yaw, integrated with the
    adaptive reference method (continuous control).

    Parameters
    ----------
    vehicle : Vehicle
        Must have a controllable hover linearization (e.g. alpha = 0.3).
    target_yaw : float, optional
        Yaw step (rad), default pi/2.
    duration : float, optional
        Simulated time (s), default 1.
    model : {'paper', 'rigid_body'}, optional
    samples : int, optional
        Output samples (default 4000).
    rtol, atol : float, optional
        Integrator tolerances.

    Returns
    -------
    ManeuverRun
    """
    ref = np.zeros(N_STATES)
    ref[_YAW] = float(target_yaw)
    res = simulate(vehicle, "yaw-step", duration=float(duration), dt=float(duration) / int(samples), model=model,
                   method="adaptive", reference=ref, rtol=rtol, atol=atol)
    return ManeuverRun(t=res.time, states=res.states[0], thrust=res.thrust_applied[0], target_yaw=float(target_yaw),
                       label="angled thrusters, LQR yaw step", yaw_per_cycle=np.zeros(0),
                       saturated=bool(res.saturated_time[0].sum() > 0), model=model, vehicle=vehicle)


def compare_yaw_turns(flat, angled, target_yaw=math.pi / 2, cycles=(1, 2, 3, 4, 6, 8), margin=0.9,
                      model="rigid_body", lqr_duration=0.3):
    """Fastest unsaturated cycling turn of a flat vehicle against an LQR yaw step of an angled one.

    For each cycle count the amplitude that turns `target_yaw` exactly and
    `margin` times the highest unsaturated frequency give the turn time
    ``n / frequency``; the fastest plan is simulated.

    Parameters
    ----------
    flat : Vehicle
        The vehicle without yaw torque (alpha = 0).
    angled : Vehicle
        The vehicle with angled thrusters (alpha != 0).
    target_yaw : float, optional
        Turn (rad), default pi/2.
    cycles : sequence of int, optional
        Cycle counts tried.
    margin : float, optional
        Fraction of the saturation frequency flown (default 0.9).
    model : {'paper', 'rigid_body'}, optional
    lqr_duration : float, optional
        Simulated time of the LQR step (s), default 0.3.

    Returns
    -------
    dict
        ``plans`` (per cycle count: amplitude, frequency, time), ``cycling``
        and ``lqr`` (:class:`ManeuverRun`), and ``table`` (their metrics).
    """
    plans = []
    for n in cycles:
        try:
            sch = plan_yaw_turn(flat, target_yaw, n, margin=margin)
        except ParameterError as exc:
            plans.append({"n_cycles": int(n), "feasible": False, "reason": str(exc)})
            continue
        plans.append({"n_cycles": int(n), "feasible": True, "amplitude_rad": sch.amplitude,
                      "frequency_hz": sch.frequency, "time_s": sch.duration, "schedule": sch})
    feasible = [p for p in plans if p["feasible"]]
    if not feasible:
        raise ParameterError("no cycling plan turns the vehicle without saturating; try more cycles")
    best = min(feasible, key=lambda p: p["time_s"])
    cycling = simulate_cycling(best["schedule"], model=model, extra_time=0.1 * best["time_s"])
    cycling = ManeuverRun(t=cycling.t, states=cycling.states, thrust=cycling.thrust, target_yaw=float(target_yaw),
                          label=cycling.label, yaw_per_cycle=cycling.yaw_per_cycle, saturated=cycling.saturated,
                          model=model, vehicle=flat)
    lqr = lqr_yaw_step(angled, target_yaw, duration=lqr_duration, model=model)
    return {"plans": [{k: v for k, v in p.items() if k != "schedule"} for p in plans],
            "cycling": cycling, "lqr": lqr, "table": [cycling.metrics(), lqr.metrics()]}


def plot_sweep(sweep, path, provenance=None, dpi=120):
    """Figure of a :class:`YawSweep`: yaw per cycle against amplitude, and time to 90 deg.

    Parameters
    ----------
    sweep : YawSweep
    path : str or os.PathLike
        Output image: any extension matplotlib writes (checked before
        drawing), written atomically.
    provenance : dict, optional
        Provenance record embedded in the file.
    dpi : float, optional
        Resolution of raster formats (default 120).

    Returns
    -------
    str
        The path written.
    """
    import matplotlib
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    path = check_output_path(str(path), "figure", figure_formats())
    amps_deg = np.degrees(sweep.amplitudes)
    fig = Figure(figsize=(12.5, 5.2), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    colors = matplotlib.colormaps["viridis"](np.linspace(0, 0.9, sweep.frequencies.size))
    for j, nu in enumerate(sweep.frequencies):
        y = np.degrees(sweep.yaw_per_cycle[:, j])
        ok = ~sweep.saturated[:, j]
        ax1.plot(amps_deg, y, "-", color=colors[j], lw=1, alpha=0.6)
        ax1.plot(amps_deg[ok], y[ok], "o", color=colors[j], label=f"{nu:g} Hz (simulated)")
        ax1.plot(amps_deg[~ok], y[~ok], "x", color=colors[j], ms=8)
    ax1.plot(amps_deg, np.degrees(sweep.geometric), "k-", lw=2, label="geometric phase (exact, w_z = 0)")
    small = np.degrees(2 * np.pi * sweep.amplitudes ** 2)
    ax1.plot(amps_deg, small, "r--", lw=1.5, label="bracket: 2 pi a^2 (Levy area x [[f,g_r],[f,g_p]])")
    ax1.set_xscale("log")
    ax1.set_yscale("symlog", linthresh=1e-3)
    ax1.set_xlabel("loop amplitude a (deg); peak roll 2a")
    ax1.set_ylabel("yaw per cycle (deg)")
    ax1.set_title(f"{sweep.vehicle_name}: yaw gained per roll/pitch cycle (x = saturated)", fontsize=11)
    ax1.grid(True, which="both", alpha=0.3)
    ax1.legend(fontsize=8)
    t90 = np.where(sweep.saturated | ~np.isfinite(sweep.time_to_90) | (sweep.time_to_90 <= 0), np.nan,
                   sweep.time_to_90)
    finite = t90[np.isfinite(t90)]
    norm = LogNorm(float(finite.min()), float(finite.max())) if finite.size and finite.max() > finite.min() else None
    im = ax2.pcolormesh(np.arange(sweep.frequencies.size + 1), np.arange(sweep.amplitudes.size + 1),
                        np.ma.masked_invalid(t90), cmap="magma_r", shading="flat", norm=norm)
    ax2.set_facecolor("0.85")
    for i in range(sweep.amplitudes.size):
        for j in range(sweep.frequencies.size):
            text = "sat" if sweep.saturated[i, j] else f"{sweep.time_to_90[i, j]:.2g}"
            dark = np.isfinite(t90[i, j]) and norm is not None and norm(t90[i, j]) > 0.45
            ax2.text(j + 0.5, i + 0.5, text, ha="center", va="center", fontsize=8,
                     color="0.35" if sweep.saturated[i, j] else ("white" if dark else "black"))
    ax2.set_xticks(np.arange(sweep.frequencies.size) + 0.5, [f"{f:g}" for f in sweep.frequencies])
    ax2.set_yticks(np.arange(sweep.amplitudes.size) + 0.5, [f"{a:.2g}" for a in amps_deg])
    ax2.set_xlabel("cycle frequency (Hz)")
    ax2.set_ylabel("amplitude a (deg)")
    ax2.set_title("time to turn 90 deg by repeating the cycle (s); grey: saturated", fontsize=11)
    fig.colorbar(im, ax=ax2, label="time to turn 90 deg (s, log scale)")
    return str(save_figure(fig, path, provenance, dpi=dpi, option="figure"))


def plot_comparison(comparison, path, provenance=None, dpi=120):
    """Figure of :func:`compare_yaw_turns`: yaw, roll/pitch and thrust against time, and the loop.

    Parameters
    ----------
    comparison : dict
        The result of :func:`compare_yaw_turns`.
    path : str or os.PathLike
        Output image: any extension matplotlib writes (checked before
        drawing), written atomically.
    provenance : dict, optional
        Provenance record embedded in the file.
    dpi : float, optional
        Resolution of raster formats (default 120).

    Returns
    -------
    str
        The path written.
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    path = check_output_path(str(path), "figure", figure_formats())
    cyc, lqr = comparison["cycling"], comparison["lqr"]
    fig = Figure(figsize=(12.5, 8.4), layout="constrained")
    axes = fig.subplots(2, 2)
    ax = axes[0, 0]
    for run, style in ((cyc, "C0-"), (lqr, "C3-")):
        ax.plot(run.t * 1e3, np.degrees(run.yaw), style, label=run.label)
    ax.axhline(math.degrees(cyc.target_yaw), color="k", lw=0.8, ls=":", label="target")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("yaw (deg)")
    ax.legend(fontsize=9)
    ax.set_title("yaw turn: flat vehicle cycling roll/pitch vs angled thrusters + LQR", fontsize=11)
    ax = axes[0, 1]
    for run, c in ((cyc, "C0"), (lqr, "C3")):
        ax.plot(run.t * 1e3, np.degrees(run.states[:, _ROLL]), c + "-", lw=1)
        ax.plot(run.t * 1e3, np.degrees(run.states[:, _PITCH]), c + "--", lw=1)
    ax.legend(handles=[Line2D([], [], color="C0", label=cyc.label), Line2D([], [], color="C3", label=lqr.label),
                       Line2D([], [], color="0.3", ls="-", label="roll"),
                       Line2D([], [], color="0.3", ls="--", label="pitch")], fontsize=9)
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("roll, pitch (deg)")
    ax.set_title("attitude during the turn", fontsize=11)
    ax = axes[1, 0]
    for run, c in ((cyc, "C0"), (lqr, "C3")):
        hi = run.vehicle.thrust_limits[:, 1]
        for i in range(run.thrust.shape[1]):
            ax.plot(run.t * 1e3, run.thrust[:, i] * 1e3, color=c, lw=0.8, alpha=0.5 + 0.5 * (i == 0))
        ax.axhline(hi.max() * 1e3, color="k", lw=0.8, ls=":")
    ax.set_xlabel("time (ms)")
    ax.set_ylabel("thrust per thruster (mN)")
    ax.set_title("thrusts (blue: cycling, red: LQR; dotted: max)", fontsize=11)
    settled = [e for e in (cyc.settling_time(), lqr.settling_time()) if np.isfinite(e)]
    horizon = max([1.6 * e for e in settled] + [float(cyc.t[-1])])
    for a in (axes[0, 0], axes[0, 1], axes[1, 0]):
        a.set_xlim(0, horizon * 1e3)
        a.grid(True, alpha=0.3)
    ax = axes[1, 1]
    ax.plot(np.degrees(cyc.states[:, _PITCH]), np.degrees(cyc.states[:, _ROLL]), "C0-")
    ax.set_xlabel("pitch (deg)")
    ax.set_ylabel("roll (deg)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title("the (pitch, roll) loop flown each cycle", fontsize=11)
    return str(save_figure(fig, path, provenance, dpi=dpi, option="figure"))


def write_example_figures(folder, vehicle="paper-ehdav", angled_alpha=0.3, progress=None):
    """Write the sweep and comparison figures (and their numbers as JSON) into a folder.

    Parameters
    ----------
    folder : str or os.PathLike
        Output folder (created if missing; checked before any work).
    vehicle : str or Vehicle, optional
        Preset name, path or Vehicle; its flat version (alpha = 0 when it has
        that parameter) cycles, its angled version (``alpha = angled_alpha``)
        runs the LQR step.
    angled_alpha : float, optional
        Tilt of the comparison vehicle (rad), default 0.3.
    progress : bool or callable, optional
        True / False: show / hide the progress display on stderr
        (:func:`ionocraft.io.progress.progress_bar`; default: shown, the work
        takes about 25 s); a callable ``progress(text)`` also receives a
        message per phase.

    Returns
    -------
    dict
        Paths written (``<vehicle>_bracket_yaw_sweep.png``, ``..._vs_lqr.png``,
        ``<vehicle>_bracket_yaw.json``) and the comparison table.

    Raises
    ------
    OutputPathError
        (a ParameterError) Before any work, when the folder cannot be
        created or written.

    Examples
    --------
    ``python -c "from ionocraft.simulation.maneuvers import write_example_figures as w; w('out')"``
    """
    check_output_path(folder, "folder", directory=True)
    base = load_vehicle(vehicle) if isinstance(vehicle, (str, os.PathLike)) else vehicle
    has_alpha = "alpha" in base.parameters
    flat = base.with_parameters({"alpha": 0.0}) if has_alpha else base
    angled = base.with_parameters({"alpha": angled_alpha}) if has_alpha else base
    say = progress if callable(progress) else (lambda text: None)
    show = True if progress is None or callable(progress) else bool(progress)
    stem = os.path.join(os.fspath(folder), f"{flat.name}_bracket_yaw")
    paths = {"sweep": stem + "_sweep.png", "comparison": stem + "_vs_lqr.png", "numbers": stem + ".json"}
    for key in ("sweep", "comparison"):
        check_output_path(paths[key], "folder", formats=("png",))
    record = provenance("bracket-yaw figures", vehicle=flat, model="rigid_body",
                        settings={"angled_alpha": float(angled_alpha), "sweep": "8 amplitudes 0.01-0.4 rad x "
                                  "1, 2, 5, 10, 20, 40 Hz", "cycles": [1, 2, 3, 4, 6, 8], "margin": 0.9},
                        call="ionocraft.simulation.maneuvers.write_example_figures")
    n_sweep = 8 * 6
    with progress_bar(n_sweep + 2, "bracket-yaw figures", unit="run", show=show) as bar:
        say("sweep: simulating one cycle per amplitude and frequency")

        def step(done, total):
            bar.update(1)
            say(f"  sweep {done}/{total}")

        sweep = yaw_sweep(flat, progress=step)
        plot_sweep(sweep, paths["sweep"], provenance=record)
        say("comparison: planning the fastest unsaturated 90 deg turn and the LQR step")
        comparison = compare_yaw_turns(flat, angled)
        bar.update(1)
        plot_comparison(comparison, paths["comparison"], provenance=record)
        bar.update(1)
    numbers = {"provenance": record, "sweep": sweep.to_dict(), "plans": comparison["plans"],
               "table": comparison["table"]}
    atomic_write(paths["numbers"], lambda tmp: open(tmp, "w").write(json.dumps(jsonable(numbers), indent=2)))
    return {"paths": paths, "table": comparison["table"], "plans": comparison["plans"]}
