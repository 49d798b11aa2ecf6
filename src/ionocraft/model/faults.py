"""Thruster faults in flight: a thruster off, stuck, weakened, or arcing, from a given time.

A fault acts on the plant, after the controller: the thrust a thruster
applies becomes ``gain x applied + offset`` (the controller does not know,
unless it detects a lost one: :mod:`ionocraft.simulation.reconfigure`).  Kinds:

* ``off``: no thrust from ``at`` on (gain 0);
* ``stuck``: the thrust stays at ``value`` N from ``at`` on (gain 0, offset value);
* ``gain``: the thrust drops to the fraction ``value`` of what it should be (gain value);
* ``arcing``: from ``at`` on, dropouts (gain 0) of ``duration`` s at random times, ``rate`` events per
  second on average (a Poisson process), drawn per vehicle from ``(seed, vehicle)`` so that a vehicle
  sees the same events alone or in a Monte Carlo.

Each fault may end at ``until`` (s; default: the end of the run).  In the
simulator the faults switch at step boundaries (a time is taken at the first
step at or after it).

>>> f = parse_fault("thruster=2,kind=off,at=0.5")
>>> f.thruster, f.kind, f.at
(2, 'off', 0.5)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["FAULT_KINDS", "Fault", "fault_changes", "parse_fault", "read_fault_file"]

#: Fault kinds and what their ``value`` means.
FAULT_KINDS = {"off": "no value", "stuck": "value: the thrust it stays at (N)",
               "gain": "value: the fraction of the thrust it still gives (0 to 1)",
               "arcing": "rate: events per second, duration: seconds of each dropout"}
_KEYS = ("thruster", "kind", "at", "until", "value", "rate", "duration")


@dataclass(frozen=True)
class Fault:
    """One thruster fault (see the module docstring).

    Attributes
    ----------
    thruster : int
        Thruster number, from 1.
    kind : str
        One of :data:`FAULT_KINDS`.
    at : float
        Start (s).
    until : float
        End (s; inf: the end of the run).
    value : float
        ``stuck``: thrust (N); ``gain``: fraction; otherwise unused.
    rate : float
        ``arcing``: events per second.
    duration : float
        ``arcing``: seconds of each dropout.
    """

    thruster: int
    kind: str
    at: float = 0.0
    until: float = math.inf
    value: float = 0.0
    rate: float = 0.0
    duration: float = 0.0

    def __post_init__(self):
        if self.kind not in FAULT_KINDS:
            raise ParameterError(f"fault kind {self.kind!r} is unknown; kinds: {', '.join(FAULT_KINDS)}")
        if isinstance(self.thruster, bool) or int(self.thruster) != self.thruster or self.thruster < 1:
            raise ParameterError(f"fault thruster must be a thruster number (1, 2, ...), got {self.thruster!r}")
        for name in ("at", "until", "value", "rate", "duration"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or math.isnan(v):
                raise ParameterError(f"fault {name} must be a number, got {v!r}")
        if not (math.isfinite(self.at) and self.at >= 0):
            raise ParameterError(f"fault at must be a time >= 0 (s), got {self.at}")
        if not self.until > self.at:
            raise ParameterError(f"fault until ({self.until} s) must be after its start at {self.at} s")
        if self.kind == "stuck" and not (math.isfinite(self.value) and self.value >= 0):
            raise ParameterError(f"a stuck thruster's value is its thrust, a number >= 0 (N), got {self.value}")
        if self.kind == "gain" and not 0 <= self.value <= 1:
            raise ParameterError(f"a gain fault's value is the fraction of thrust left, 0 to 1, got {self.value}")
        if self.kind == "arcing" and not (math.isfinite(self.rate) and self.rate > 0
                                          and math.isfinite(self.duration) and self.duration > 0):
            raise ParameterError(f"an arcing fault needs rate > 0 (events/s) and duration > 0 (s), got rate "
                                 f"{self.rate}, duration {self.duration}")

    def to_dict(self):
        """JSON-ready dict (``until`` None for the end of the run)."""
        d = asdict(self)
        d["until"] = None if math.isinf(self.until) else self.until
        return d


def parse_fault(text):
    """A :class:`Fault` of ``key=value`` pairs separated by commas (``thruster=2,kind=off,at=0.5``).

    Parameters
    ----------
    text : str

    Returns
    -------
    Fault

    Raises
    ------
    ParameterError
        An unknown key, a key given twice, a value that is not a number, a missing thruster or kind.
    """
    fields = {}
    for part in str(text).split(","):
        if not part.strip():
            continue
        key, sep, value = part.partition("=")
        key = key.strip()
        if not sep:
            raise ParameterError(f"fault {text!r}: {part.strip()!r} is not KEY=VALUE; keys: {', '.join(_KEYS)}")
        if key not in _KEYS:
            raise ParameterError(f"fault {text!r}: unknown key {key!r}; keys: {', '.join(_KEYS)}")
        if key in fields:
            raise ParameterError(f"fault {text!r}: {key} given twice")
        fields[key] = value.strip()
    return _fault_of(fields, f"fault {text!r}")


def _fault_of(fields, where):
    for key in ("thruster", "kind"):
        if key not in fields:
            raise ParameterError(f"{where}: needs {key}= (keys: {', '.join(_KEYS)})")
    out = {"kind": str(fields["kind"])}
    for key, raw in fields.items():
        if key == "kind":
            continue
        try:
            out[key] = int(raw) if key == "thruster" else float(raw)
        except (TypeError, ValueError):
            raise ParameterError(f"{where}: {key} must be a number, got {raw!r}") from None
    return Fault(**out)


def read_fault_file(path, with_delay=False):
    """The faults of a TOML file of ``[[fault]]`` tables (keys as :func:`parse_fault`'s).

    A top-level ``detection_delay = S`` (s) says when the controller learns of a lost thruster
    (``simulate(detection_delay=...)``, ``--detect-delay``, which overrides it).

    Parameters
    ----------
    path : str or path-like
    with_delay : bool, optional
        Also return the file's detection delay (None without one).

    Returns
    -------
    list of Fault, or (list of Fault, float or None) with `with_delay`

    Raises
    ------
    ParameterError
        A missing or malformed file, no ``[[fault]]`` table, or a bad fault.
    """
    try:
        with open(path, "rb") as fh:
            spec = tomllib.load(fh)
    except FileNotFoundError:
        raise ParameterError(f"fault file {str(path)!r} does not exist") from None
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"fault file {str(path)!r} is not a valid TOML file: {exc}") from None
    tables = spec.get("fault")
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ParameterError(f"fault file {str(path)!r} needs [[fault]] tables (keys: {', '.join(_KEYS)})")
    unknown = sorted(set(spec) - {"fault", "source", "notes", "detection_delay"})
    if unknown:
        raise ParameterError(f"fault file {str(path)!r}: unknown key {unknown[0]!r}; allowed: fault, "
                             "detection_delay, source, notes")
    delay = spec.get("detection_delay")
    if delay is not None and (isinstance(delay, bool) or not isinstance(delay, (int, float))
                              or not (math.isfinite(delay) and delay >= 0)):
        raise ParameterError(f"fault file {str(path)!r}: detection_delay must be a time >= 0 (s), got {delay!r}")
    out = []
    for i, table in enumerate(tables, 1):
        bad = sorted(set(table) - set(_KEYS))
        if bad:
            raise ParameterError(f"fault file {str(path)!r}: fault {i}: unknown key {bad[0]!r}; keys: "
                                 f"{', '.join(_KEYS)}")
        out.append(_fault_of(table, f"fault file {str(path)!r}: fault {i}"))
    return (out, None if delay is None else float(delay)) if with_delay else out


def _arcing_events(fault, vehicle, seed, t_end):
    """Dropout intervals [(start, end), ...] of an arcing fault for one vehicle (seeded by seed and vehicle)."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(vehicle), int(fault.thruster), 29])
    t = fault.at
    stop = min(fault.until, t_end)
    out = []
    while True:
        t += rng.exponential(1.0 / fault.rate)
        if t >= stop:
            return out
        out.append((t, min(t + fault.duration, stop)))


def fault_changes(faults, n, m, total, dt, seed=0):
    """The faults as changes of per-thruster gains and offsets at steps: [(step, vehicles, thrusters, gains, offsets)].

    Each change lists the cells (vehicle, thruster) whose thrust ``gain x applied + offset`` changes at that
    step and their new values (arrays of one length); the cells not listed keep theirs (healthy: 1, 0).
    Overlapping faults of one thruster compose in the order they start.

    Parameters
    ----------
    faults : sequence of Fault
    n, m : int
        Vehicles and thrusters.
    total : int
        Steps of the run.
    dt : float
        Step (s).
    seed : int, optional
        Seed of the arcing events (with the vehicle's index).

    Returns
    -------
    changes : list of tuple
        ``(step, vehicles (k,), thrusters (k,), gains (k,), offsets (k,))``, steps increasing, from 0 to ``total``.
    events : dict
        ``(vehicle, thruster number) -> [(start_s, end_s), ...]``: the arcing dropouts drawn.

    Raises
    ------
    ParameterError
        A thruster the vehicle does not have, or a fault that starts after the run.
    """
    t_end = total * dt

    def step(t):
        return min(total + 1, int(math.ceil(t / dt - 1e-9))) if math.isfinite(t) else total + 1

    intervals = []                  # (start step, end step, order, vehicles, thruster index, gain, offset)
    events = {}
    for order, f in enumerate(faults):
        if f.thruster > m:
            raise ParameterError(f"fault on thruster {f.thruster}: the vehicle has thrusters 1 to {m}")
        if f.at >= t_end:
            raise ParameterError(f"fault on thruster {f.thruster} at {f.at} s starts after the run "
                                 f"(duration {t_end:g} s)")
        j = f.thruster - 1
        if f.kind == "arcing":
            for v in range(n):
                ev = _arcing_events(f, v, seed, t_end)
                events[(v, f.thruster)] = ev
                intervals += [(step(a), step(b), order, (v,), j, 0.0, 0.0) for a, b in ev if step(b) > step(a)]
        else:
            gain, offset = {"off": (0.0, 0.0), "stuck": (0.0, f.value), "gain": (f.value, 0.0)}[f.kind]
            intervals.append((step(f.at), step(f.until), order, range(n), j, gain, offset))
    at = {}
    for k, (a, b, *_rest) in enumerate(intervals):
        at.setdefault(a, []).append(k)
        at.setdefault(b, []).append(k)
    active = {}                     # cell (vehicle, thruster) -> active interval indices
    changes = []
    for s in sorted(a for a in at if a <= total):
        touched = set()
        for k in at[s]:
            a, b, _order, vehicles, j, _g, _o = intervals[k]
            for v in vehicles:
                cell = active.setdefault((v, j), set())
                cell.add(k) if a == s else cell.discard(k)
                touched.add((v, j))
        cells = sorted(touched)
        gains, offsets = [], []
        for cell in cells:
            g, o = 1.0, 0.0
            for k in sorted(active[cell], key=lambda k: (intervals[k][0], intervals[k][2])):
                g, o = g * intervals[k][5], o * intervals[k][5] + intervals[k][6]
            gains.append(g)
            offsets.append(o)
        changes.append((s, np.array([c[0] for c in cells], dtype=np.int64), np.array([c[1] for c in cells],
                        dtype=np.int64), np.array(gains), np.array(offsets)))
    return changes, events
