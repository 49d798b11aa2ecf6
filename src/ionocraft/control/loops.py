"""The hover closed loop as a linear system: poles, margins per thruster loop, peak sensitivity.

For state feedback ``du = -K dx`` on the hover linearization ``dx' = A dx
+ B du`` the loop is broken at the plant input.  Per thruster j, with every
other thruster's loop closed (loop at a time),

    L_j(s) = K_j (s I - A + B_{-j} K_{-j})^{-1} B_j,

and the classical margins of ``1 + k L_j``: the gain margins (the factors
k < 1 and k > 1 on that thruster's command at which the loop becomes
unstable), the phase margin (at every crossover ``|L_j(jw)| = 1``), the
delay margin (phase margin over crossover frequency: the pure delay the
loop tolerates, to compare with the simulator's step, over which the
control is held), and the peak sensitivity ``max |1 / (1 + L_j(jw))|``.
The peak of the multivariable input sensitivity ``(I + K (jw I - A)^{-1}
B)^{-1}`` (its largest singular value) covers all thrusters at once.

An LQR with ``R = r I`` has the return-difference inequality
``sigma_min(I + L(jw)) >= 1``: input sensitivity peak <= 1, phase margin >=
60 deg and gain margins [1/2, inf) in every loop (Safonov and Athans 1977):
``tests/test_loops.py`` checks our numbers against that, and against
python-control's ``stability_margins``.

Frequencies come from a logarithmic grid spanning the closed-loop poles
(four decades either side), each crossing refined by bisection on the exact
frequency response.  NumPy only; :meth:`LoopAnalysis.system` gives the
closed loop as a python-control ``StateSpace`` (imported there).

>>> from ionocraft.model.vehicle import load_vehicle
>>> loops = loop_analysis(load_vehicle("paper-ehdav"))
>>> [round(m.phase_margin_deg) >= 60 for m in loops.margins]
[True, True, True, True]
>>> bool(loops.input_peak_sensitivity <= 1 + 1e-9)
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..io.outputs import save_figure
from ..io.reprs import short_repr
from ..model.states import STATE_NAMES, STATE_UNITS, input_names
from .lqr import INTEGRATED_STATES, HoverLQR, hover_lqr, integral_hover_lqr
from .registry import specs

__all__ = ["LoopAnalysis", "LoopMargins", "loop_analysis", "loop_margins"]

#: Decades of the frequency grid below the slowest and above the fastest closed-loop pole.
GRID_DECADES = 4.0
#: Grid points per decade.
POINTS_PER_DECADE = 200


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one thruster's loop, broken at its input with the others closed.

    Attributes
    ----------
    input : str
        ``thrust_j``.
    gain_margin_up : float
        Factor k > 1 on this thruster's command at which the loop becomes
        unstable (inf: none).
    gain_margin_down : float
        Factor k < 1 at which it becomes unstable (0: none).
    phase_margin_deg : float
        Smallest phase margin over the crossovers (deg; inf: ``|L| != 1``
        everywhere).
    crossover_rad_s : float
        Frequency of that crossover (rad/s; NaN: none).
    delay_margin_s : float
        Smallest phase margin / crossover frequency over the crossovers (s):
        the input delay the loop tolerates (inf: no crossover).
    peak_sensitivity : float
        ``max_w |1 / (1 + L_j(jw))|`` (-).
    peak_frequency_rad_s : float
        Where it peaks (rad/s).
    """

    input: str
    gain_margin_up: float
    gain_margin_down: float
    phase_margin_deg: float
    crossover_rad_s: float
    delay_margin_s: float
    peak_sensitivity: float
    peak_frequency_rad_s: float

    def to_dict(self):
        """JSON-ready (infinite values as None are left to the JSON writer)."""
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class LoopAnalysis:
    """The hover closed loop of a state-feedback design (:func:`loop_analysis`).

    Attributes
    ----------
    controller : str
    vehicle : str
    A, B, K : numpy.ndarray
        Hover linearization (12 x 12, 12 x M) and gain (M x 12) of the loop
        (16 states with integral action).
    closed_loop_poles : numpy.ndarray of complex
        Eigenvalues of ``A - B K`` (1/s), sorted by real part.
    margins : list of LoopMargins
        One per thruster.
    input_peak_sensitivity : float
        Peak over frequency of the largest singular value of the input
        sensitivity ``(I + L)^{-1}``.
    input_peak_frequency_rad_s : float
    state_names : tuple of str
    Q, R : numpy.ndarray or None
        The LQR weights of the design (state weight in the order of
        `state_names`, per unit squared; thrust weight per N^2).
    """

    controller: str
    vehicle: str
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    closed_loop_poles: np.ndarray
    margins: list
    input_peak_sensitivity: float
    input_peak_frequency_rad_s: float
    state_names: tuple = STATE_NAMES
    Q: np.ndarray | None = None
    R: np.ndarray | None = None

    def __repr__(self):
        """One line: controller, vehicle, stability, smallest phase margin, input sensitivity peak."""
        pm = min((m.phase_margin_deg for m in self.margins), default=math.inf)
        return short_repr(self, repr(self.controller), repr(self.vehicle), self.stability,
                          f"{len(self.margins)} loops, phase margin >= {pm:.3g} deg" if self.stable else "",
                          f"peak |S| {self.input_peak_sensitivity:.4g}" if self.stable else "")

    @property
    def stable(self):
        """True if every closed-loop pole has a negative real part (beyond rounding)."""
        return self.stability == "stable"

    @property
    def stability(self):
        """``'stable'``, ``'marginal'`` (poles on the imaginary axis, e.g. states left without feedback by
        a controllable-subsystem design) or ``'unstable'``."""
        poles = self.closed_loop_poles
        tol = 1e-9 * max(1.0, float(np.max(np.abs(poles))))
        worst = float(np.max(poles.real))
        return "stable" if worst < -tol else ("marginal" if worst <= tol else "unstable")

    def system(self):
        """The closed loop as a python-control ``StateSpace``.

        Input: a thrust disturbance at each thruster (N), ``dx' = (A - B K)
        dx + B d``; outputs: the states (named; with integral action the
        integrals too) and the M thrust deviations ``-K dx`` (named
        ``thrust_j``).

        Returns
        -------
        control.StateSpace
        """
        import control

        a = self.A - self.B @ self.K
        c = np.vstack([np.eye(self.A.shape[0]), -self.K])
        d = np.zeros((c.shape[0], self.B.shape[1]))
        names = input_names(self.B.shape[1])
        return control.ss(a, self.B, c, d, states=list(self.state_names),
                          inputs=[f"{n}_disturbance" for n in names], outputs=list(self.state_names) + names)

    @property
    def input_names(self):
        """``thrust_1 ... thrust_M``: the rows of K."""
        return input_names(self.B.shape[1])

    @property
    def state_units(self):
        """Unit of each state of the loop (the integrals': the state's unit times s)."""
        units = dict(zip(STATE_NAMES, STATE_UNITS))
        units.update({f"integral_{n}": f"{units[n]} s" for n in INTEGRATED_STATES})
        return [units.get(n, "-") for n in self.state_names]

    @property
    def gain_units(self):
        """Unit of each column of K: N per unit of that state (``N/m``, ``N/(rad/s)``, ``N/(m s)`` ...)."""
        return [f"N/{_group(u)}" for u in self.state_units]

    def gain_dict(self):
        """The gain, its weights and the closed-loop poles, JSON-ready (added to :meth:`to_dict`).

        Keys ``K`` (M x n, thrust deviation per state error: ``du = -K dx``),
        ``K_rows`` (thrusters), ``K_columns`` (states), ``K_units`` (per
        column: N per state unit), ``Q`` (n x n), ``R`` (M x M), ``Q_units``
        (per state: 1 / unit^2 on the diagonal) and ``R_units`` (``1/N^2``).
        """
        return {
            "K": np.asarray(self.K, dtype=float).tolist(), "K_rows": self.input_names,
            "K_columns": list(self.state_names), "K_units": self.gain_units,
            "Q": None if self.Q is None else np.asarray(self.Q, dtype=float).tolist(),
            "R": None if self.R is None else np.asarray(self.R, dtype=float).tolist(),
            "Q_units": [f"1/{_group(u)}^2" for u in self.state_units],
            "R_units": "1/N^2",
        }

    def mat_variables(self):
        """Variables for a MATLAB ``.mat`` file: ``K``, ``K_rows``, ``K_columns``, ``K_units`` (cells),
        ``Q``, ``R``, ``closed_loop_poles`` (complex column), ``controller``, ``input_peak_sensitivity``."""
        def cells(items):
            out = np.empty((len(items), 1), dtype=object)
            for i, item in enumerate(items):
                out[i, 0] = str(item)
            return out

        out = {"K": np.asarray(self.K, dtype=float), "K_rows": cells(self.input_names),
               "K_columns": cells(self.state_names), "K_units": cells(self.gain_units),
               "closed_loop_poles": np.asarray(self.closed_loop_poles, dtype=complex).reshape(-1, 1),
               "controller": self.controller, "input_peak_sensitivity": float(self.input_peak_sensitivity)}
        if self.Q is not None:
            out["Q"] = np.asarray(self.Q, dtype=float)
        if self.R is not None:
            out["R"] = np.asarray(self.R, dtype=float)
        return out

    def sensitivity_response(self, omega=None):
        """Singular values of the sensitivity S and complementary sensitivity T at the plant input.

        The loop is broken at the thrust: ``L = K (sI - A)^-1 B`` (M x M),
        ``S = (I + L)^-1`` and ``T = L (I + L)^-1 = I - S``, built as
        python-control systems on the closed loop (``S = I - K (sI - A + B
        K)^-1 B``, well conditioned where L is huge) and evaluated by
        ``control.singular_values_response``.

        Parameters
        ----------
        omega : array_like, optional
            Frequencies (rad/s); default 400 points from a hundredth of the
            slowest closed-loop pole to a hundred times the fastest.

        Returns
        -------
        dict
            ``omega`` (rad/s, (W,)), ``S`` and ``T`` (singular values, largest
            first, (M, W)), ``peak_S`` (Ms: the largest singular value of S
            on the grid) and ``peak_T`` (Mt), with their frequencies
            ``peak_S_rad_s`` and ``peak_T_rad_s``.
        """
        import control

        a_cl = self.A - self.B @ self.K
        m = self.B.shape[1]
        if omega is None:
            mags = np.abs(self.closed_loop_poles)
            mags = mags[mags > 0]
            lo, hi = (mags.min(), mags.max()) if mags.size else (1.0, 1.0)
            omega = np.logspace(math.log10(lo) - 2, math.log10(hi) + 2, 400)
        omega = np.asarray(omega, dtype=float)
        s_sys = control.ss(a_cl, self.B, -self.K, np.eye(m))
        t_sys = control.ss(a_cl, self.B, self.K, np.zeros((m, m)))
        s_sv = control.singular_values_response(s_sys, omega).magnitude[:, 0, :]
        t_sv = control.singular_values_response(t_sys, omega).magnitude[:, 0, :]
        ks, kt = int(np.argmax(s_sv[0])), int(np.argmax(t_sv[0]))

        def where(k):          # a peak at the grid's end: the supremum as the frequency grows (S -> I)
            return math.inf if k == len(omega) - 1 else float(omega[k])

        return {"omega": omega, "S": s_sv, "T": t_sv, "peak_S": float(s_sv[0, ks]), "peak_S_rad_s": where(ks),
                "peak_T": float(t_sv[0, kt]), "peak_T_rad_s": where(kt)}

    def sensitivity_figure(self, response=None):
        """The figure of :meth:`sensitivity_response`: singular values of S and T (dB) against frequency (rad/s).

        Parameters
        ----------
        response : dict, optional
            A :meth:`sensitivity_response` already computed.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from matplotlib.figure import Figure

        r = self.sensitivity_response() if response is None else response
        w = r["omega"]

        def db(x):
            return 20.0 * np.log10(np.maximum(x, 1e-300))

        fig = Figure(figsize=(8.5, 5.2), layout="constrained")
        ax = fig.subplots()
        m = r["S"].shape[0]
        for i, (s, t) in enumerate(zip(r["S"], r["T"])):
            first, last = i == 0, i == m - 1
            if not (first or last):
                continue
            which = "largest" if first else "smallest"
            ax.semilogx(w, db(s), color="C0", ls="-" if first else "--", label=f"S, {which} singular value")
            ax.semilogx(w, db(t), color="C1", ls="-" if first else "--", label=f"T, {which} singular value")
        ax.axhline(0.0, color="0.5", lw=0.8)

        def at(freq):
            return "as the frequency grows" if math.isinf(freq) else f"at {freq:.3g} rad/s"

        for key, mark, color, name in (("S", "o", "C0", "peak |S| = Ms"), ("T", "s", "C1", "peak |T| = Mt")):
            peak, freq = r[f"peak_{key}"], r[f"peak_{key}_rad_s"]
            extra = f"; stability margin 1/Ms = {1 / peak:.3g}" if key == "S" else ""
            ax.plot([w[-1] if math.isinf(freq) else freq], [db(peak)], mark, color=color,
                    label=f"{name} = {peak:.4g} ({round(float(db(peak)), 2) + 0.0:+.2f} dB) {at(freq)}{extra}")
        low = max(float(np.min(db(np.concatenate([r["S"][-1], r["T"][-1]])))), -120.0)
        ax.set_ylim(low - 5, max(10.0, db(max(r["peak_S"], r["peak_T"])) + 5))
        ax.set_xlabel("frequency (rad/s)")
        ax.set_ylabel("singular value (dB)")
        ax.set_title(f"{self.vehicle}, {self.controller}: sensitivity S and complementary sensitivity T\n"
                     "at the plant input (loop broken at the thrust), hover linearization", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        return fig

    def plot_sensitivity(self, path, provenance=None, dpi=110):
        """Save :meth:`sensitivity_figure` (any format matplotlib writes; atomic, with provenance).

        Parameters
        ----------
        path : str or os.PathLike
        provenance : dict, optional
            Record embedded in the file.
        dpi : float, optional

        Returns
        -------
        str
            The path written.
        """
        return save_figure(self.sensitivity_figure(), path, provenance, dpi=dpi, option="--bode")

    def to_dict(self):
        """JSON-ready summary (the ``closed_loop`` of ``analyze --controller --json``), with :meth:`gain_dict`."""
        poles = self.closed_loop_poles
        return {
            "controller": self.controller, "vehicle": self.vehicle, "stable": self.stable,
            "stability": self.stability,
            "closed_loop_poles": [{"real": float(p.real), "imag": float(p.imag)} for p in poles],
            "slowest_pole_rad_s": float(np.min(np.abs(poles))), "fastest_pole_rad_s": float(np.max(np.abs(poles))),
            "loops": [m.to_dict() for m in self.margins],
            "input_peak_sensitivity": self.input_peak_sensitivity,
            "input_peak_frequency_rad_s": self.input_peak_frequency_rad_s,
            "input_stability_margin": (1.0 / self.input_peak_sensitivity
                                       if self.stable and self.input_peak_sensitivity > 0 else None),
            **self.gain_dict(),
        }

    def text(self):
        """Human-readable lines."""
        poles = self.closed_loop_poles
        damping = [(-p.real / abs(p)) if abs(p) > 0 else 1.0 for p in poles]
        verdict = {"stable": "stable", "marginal": "marginally stable (poles on the imaginary axis)",
                   "unstable": "UNSTABLE"}[self.stability]
        lines = [f"closed loop at hover ({self.controller}): {verdict}; poles |s| {np.min(np.abs(poles)):.3g} to "
                 f"{np.max(np.abs(poles)):.3g} rad/s, smallest damping ratio {min(damping):.3g}"]
        if not self.stable:
            lines.append("  margins and sensitivity: not defined, the closed loop is not asymptotically stable")
            return "\n".join(lines)
        lines.append("  loop broken at   gain margin (down, up)   phase margin   crossover    delay margin   peak |S|")
        for m in self.margins:
            down = f"{m.gain_margin_down:.3g}" if m.gain_margin_down > 0 else "0"
            up = f"{m.gain_margin_up:.3g}" if math.isfinite(m.gain_margin_up) else "inf"
            pm = f"{m.phase_margin_deg:.1f} deg" if math.isfinite(m.phase_margin_deg) else "inf"
            wc = f"{m.crossover_rad_s:.3g} rad/s" if math.isfinite(m.crossover_rad_s) else "-"
            dm = f"{1e3 * m.delay_margin_s:.3g} ms" if math.isfinite(m.delay_margin_s) else "inf"
            lines.append(f"  {m.input:<16} {down + ', ' + up:<24} {pm:<14} {wc:<12} {dm:<14} "
                         f"{m.peak_sensitivity:.3g}")
        where = ("as the frequency grows" if math.isinf(self.input_peak_frequency_rad_s) else
                 f"at {self.input_peak_frequency_rad_s:.3g} rad/s")
        lines.append(f"  input sensitivity peak (all thrusters): {self.input_peak_sensitivity:.4g} {where}")
        return "\n".join(lines)


def _group(unit):
    """A unit in parentheses when it has a slash or a space (``m/s`` -> ``(m/s)``), to divide by it."""
    return f"({unit})" if "/" in unit or " " in unit else unit


def _grid(poles):
    """Log frequency grid (rad/s) over the closed-loop poles' magnitudes, GRID_DECADES either side."""
    mags = np.abs(poles)
    mags = mags[mags > 0]
    lo, hi = (mags.min(), mags.max()) if mags.size else (1.0, 1.0)
    a, b = math.log10(lo) - GRID_DECADES, math.log10(hi) + GRID_DECADES
    return np.logspace(a, b, int(math.ceil((b - a) * POINTS_PER_DECADE)) + 1)


def _siso_response(a, b, c, w):
    """c (jw I - a)^{-1} b at the frequencies w (rad/s), complex (len(w),)."""
    n = a.shape[0]
    s = 1j * np.asarray(w, dtype=float)[:, None, None]
    x = np.linalg.solve(s * np.eye(n) - a, np.broadcast_to(b.astype(complex), (len(w), n))[..., None])[..., 0]
    return x @ c


def _bisect(f, lo, hi, iterations=80):
    """A sign change of the scalar f on [lo, hi] (log-frequency bisection)."""
    flo = f(lo)
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        fm = f(mid)
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
        if hi / lo - 1 < 1e-14:
            break
    return math.sqrt(lo * hi)


def _peak(f, w):
    """max of f over the grid w, refined by golden-section search between the neighbours of the best point.

    A maximum at the grid's last point (a sensitivity that tends to its
    supremum as the frequency grows) is reported at frequency inf.
    """
    values = f(w)
    k = int(np.argmax(values))
    if k == len(w) - 1:
        return float(values[k]), math.inf
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, len(w) - 1)]
    best_w, best = w[k], values[k]
    a, b = math.log(lo), math.log(hi)
    g = (math.sqrt(5) - 1) / 2
    for _ in range(60):
        c, d = b - g * (b - a), a + g * (b - a)
        fc, fd = f(np.array([math.exp(c)]))[0], f(np.array([math.exp(d)]))[0]
        if fc > fd:
            b = d
        else:
            a = c
        if b - a < 1e-12:
            break
    w_ref = math.exp(0.5 * (a + b))
    v_ref = f(np.array([w_ref]))[0]
    return (v_ref, w_ref) if v_ref > best else (best, best_w)


def loop_margins(A, B, K, j, w=None):
    """Margins of the loop broken at input `j`, the other inputs' loops closed.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    K : array_like, shape (m, n)
        State feedback ``u = -K x``.
    j : int
        The input whose loop is broken (0-based).
    w : array_like, optional
        Frequency grid (rad/s); default from the closed-loop poles.

    Returns
    -------
    LoopMargins
    """
    a, b, k = (np.asarray(x, dtype=float) for x in (A, B, K))
    m = b.shape[1]
    if not 0 <= j < m:
        raise ParameterError(f"input index {j} out of range (0..{m - 1})")
    others = [i for i in range(m) if i != j]
    a_j = a - b[:, others] @ k[others]
    b_j, k_j = b[:, j], k[j]
    if w is None:
        w = _grid(np.linalg.eigvals(a - b @ k))

    def loop(freqs):
        return _siso_response(a_j, b_j, k_j, np.atleast_1d(freqs))

    values = loop(w)

    # gain margins: where the Nyquist curve crosses the negative real axis (and at w = 0 if finite)
    candidates = []
    im = values.imag
    for i in np.flatnonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0):
        wx = _bisect(lambda x: loop([x])[0].imag, w[i], w[i + 1])
        value = loop([wx])[0]
        if value.real < 0:
            candidates.append(-1.0 / value.real)
    try:
        l0 = float(-(k_j @ np.linalg.solve(a_j, b_j)))        # L_j(0) = K_j (-A_j)^{-1} B_j
        if l0 < 0 and np.linalg.cond(a_j) < 1e12:
            candidates.append(-1.0 / l0)
    except np.linalg.LinAlgError:
        pass

    def stable_at(gain):
        scale = np.ones(m)
        scale[j] = gain
        return bool(np.all(np.linalg.eigvals(a - (b * scale) @ k).real < 0))

    up = [c for c in candidates if c > 1 and not stable_at(c * (1 + 1e-6))]
    down = [c for c in candidates if c < 1 and not stable_at(c * (1 - 1e-6))]
    gm_up = min(up) if up else math.inf
    gm_down = max(down) if down else 0.0

    # phase margins at the crossovers |L| = 1
    mag = np.abs(values) - 1.0
    pm, wc, delay = math.inf, math.nan, math.inf
    for i in np.flatnonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0):
        wx = _bisect(lambda x: abs(loop([x])[0]) - 1.0, w[i], w[i + 1])
        phase = math.degrees(np.angle(loop([wx])[0]))            # (-180, 180]
        margin = 180.0 + phase if phase <= 0 else phase - 180.0
        margin = (margin + 180.0) % 360.0 - 180.0
        if abs(margin) < abs(pm):
            pm, wc = margin, wx
        delay = min(delay, math.radians(margin) / wx if margin > 0 else 0.0)
    # 1 / (1 + L_j) = 1 - K_j (sI - A + B K)^{-1} B_j: the closed loop, well conditioned at low frequency
    a_cl = a - b @ k
    peak, peak_w = _peak(lambda f: np.abs(1.0 - _siso_response(a_cl, b_j, k_j, f)), w)
    names = input_names(m)
    return LoopMargins(input=names[j], gain_margin_up=float(gm_up), gain_margin_down=float(gm_down),
                       phase_margin_deg=float(pm), crossover_rad_s=float(wc), delay_margin_s=float(delay),
                       peak_sensitivity=float(peak), peak_frequency_rad_s=float(peak_w))


def _input_sensitivity_peak(a, b, k, w):
    """max_w sigma_max((I + K (jw I - A)^{-1} B)^{-1}) and where.

    Evaluated as ``I - K (jw I - A + B K)^{-1} B`` (the same matrix): near w = 0
    the open loop ``K (jw I - A)^{-1} B`` of a chain of integrators is huge and
    its return difference loses the small singular values to rounding.
    """
    n, m = a.shape[0], b.shape[1]
    a_cl = a - b @ k

    def sigma(freqs):
        s = 1j * np.asarray(freqs, dtype=float)[:, None, None]
        x = np.linalg.solve(s * np.eye(n) - a_cl, np.broadcast_to(b.astype(complex), (len(freqs), n, m)))
        return np.linalg.svd(np.eye(m) - k @ x, compute_uv=False)[:, 0]

    return _peak(sigma, w)


def loop_analysis(vehicle, controller="lqr", model="paper", Q=None, R=None, design=None):
    """Closed-loop poles, per-thruster margins and peak sensitivity of a vehicle's hover controller.

    Parameters
    ----------
    vehicle : Vehicle
    controller : {'lqr', 'lqr-allocation', 'lqr-integral'}, optional
        The design analyzed: the hover LQR of :func:`~ionocraft.control.lqr.hover_lqr`
        (``'lqr-allocation'`` flies the same loop while no limit is reached),
        or with integral action (:func:`~ionocraft.control.lqr.integral_hover_lqr`:
        16 states, the integrals of the x, y, z and yaw errors last).
    model : {'paper', 'rigid_body'}, optional
    Q, R : optional
        LQR weights (see :func:`~ionocraft.control.lqr.hover_lqr`).
    design : HoverLQR, optional
        A design already made (its A, B and K are used).

    Returns
    -------
    LoopAnalysis

    Raises
    ------
    UncontrollableError
        The hover linearization is not controllable (no LQR).
    """
    if controller not in LOOP_CONTROLLERS:
        raise ParameterError(f"unknown controller {controller!r} for the loop analysis; known: "
                             f"{', '.join(LOOP_CONTROLLERS)}")
    if design is not None:
        ctrl = design
    elif controller == "lqr-integral":
        ctrl = integral_hover_lqr(vehicle, Q=Q, R=R, model=model)
    else:
        ctrl = hover_lqr(vehicle, Q=Q, R=R, model=model)
    if not isinstance(ctrl, HoverLQR):
        raise ParameterError("design must be a HoverLQR")
    if (controller == "lqr-integral") != (ctrl.K_integral is not None):
        raise ParameterError(f"controller {controller!r} and the design given disagree on integral action")
    a, b, k = ctrl.augmented()
    poles = np.linalg.eigvals(a - b @ k)
    poles = poles[np.lexsort((poles.imag, poles.real))]
    w = _grid(poles)
    margins = [loop_margins(a, b, k, j, w) for j in range(b.shape[1])]
    peak, peak_w = _input_sensitivity_peak(a, b, k, w)
    names = STATE_NAMES + tuple(f"integral_{n}" for n in INTEGRATED_STATES) if a.shape[0] > len(STATE_NAMES) \
        else STATE_NAMES
    return LoopAnalysis(controller=controller, vehicle=vehicle.name, A=a, B=b, K=k, closed_loop_poles=poles,
                        margins=margins, input_peak_sensitivity=float(peak), input_peak_frequency_rad_s=float(peak_w),
                        state_names=names, Q=np.asarray(ctrl.Q, dtype=float), R=np.asarray(ctrl.R, dtype=float))


#: Controllers whose hover loop :func:`loop_analysis` knows: the registry's compiled hover LQRs.
LOOP_CONTROLLERS = tuple(s.name for s in specs() if s.law == "lqr")
