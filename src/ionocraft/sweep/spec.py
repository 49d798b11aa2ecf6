"""What a sweep varies: grid axes, sampled parameters, and the design table they span.

Grid axes (``--grid NAME=START:STOP:COUNT`` or ``--grid NAME=V1,V2,...``)
span a Cartesian product; sampled parameters (``--sample NAME=uniform(lo,
hi)`` or ``NAME=normal(mean, std)``, ``--samples N``) are drawn N times with
one seeded generator.  Grid and samples combine as grid x samples: every
grid point is paired with the same N draws (common random numbers, so that
differences between grid points are not sampling noise).

Design ``i`` is grid point ``i // N`` (C order: the last ``--grid`` varies
fastest) with draw ``i % N``; the id is stable for a given spec and seed,
which is what lets an interrupted sweep resume.

Values and distribution arguments are numbers or the vehicle-file
arithmetic (``pi/12``, ``10*deg``, ``1e-6``), parsed safely by
:mod:`ionocraft.model.expressions` (never :func:`eval`).

>>> spec = SweepSpec.from_strings(grids=["alpha=0:0.3:4", "arm=0.01,0.02"])
>>> spec.n_designs, spec.parameter_names
(8, ['alpha', 'arm'])
>>> spec.design_values([0, 1, 7]).tolist()
[[0.0, 0.01], [0.0, 0.02], [0.3, 0.02]]
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError, check_seed
from ..io.progress import check_work
from ..model.expressions import evaluate

__all__ = ["GridAxis", "SampleAxis", "SweepSpec", "SpecError", "parse_grid", "parse_sample", "DISTRIBUTIONS",
           "MAX_DESIGNS", "DEFAULT_METRICS"]

#: The metrics a sweep computes when none are named (``ionocraft sweep`` without ``--metrics``).
DEFAULT_METRICS = ("hover_feasible", "controllability_rank", "hover_power_factor")

#: Distributions a sampled parameter may follow, with their argument names.
DISTRIBUTIONS = {"uniform": ("lo", "hi"), "normal": ("mean", "std"), "truncnormal": ("mean", "std", "lo", "hi"),
                 "lognormal": ("median", "sigma")}

#: How the draws of the sampled parameters are made: independent random draws, a Latin hypercube, a
#: scrambled Sobol sequence (scipy.stats.qmc), mapped through each distribution's inverse CDF, or
#: Saltelli's design for Sobol' indices (:func:`saltelli_draws`: N (d + 2) draws for a base N).
SAMPLINGS = ("random", "lhs", "sobol", "saltelli")

#: Largest number of designs a spec may describe.
MAX_DESIGNS = 10**10

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_CALL = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*\((.*)\)\s*$", re.S)


#: Memory (bytes) one grid value takes while a spec is built and held (a Python float in a tuple).
_BYTES_PER_GRID_VALUE = 48


class SpecError(ParameterError):
    """A grid or sample specification is malformed."""


@dataclass(frozen=True)
class GridAxis:
    """One grid axis: a parameter and its values, in order.

    Attributes
    ----------
    name : str
    values : tuple of float
    """

    name: str
    values: tuple

    def describe(self):
        """Short text such as ``alpha: 5 values from 0 to 0.3``."""
        v = self.values
        if len(v) == 1:
            return f"{self.name} = {v[0]:.6g}"
        return f"{self.name}: {len(v)} values from {v[0]:.6g} to {v[-1]:.6g}"


@dataclass(frozen=True)
class SampleAxis:
    """One sampled parameter.

    Attributes
    ----------
    name : str
    distribution : {'uniform', 'normal', 'truncnormal', 'lognormal'}
    arguments : tuple of float
        ``(lo, hi)`` for uniform, ``(mean, std)`` for normal, ``(mean, std,
        lo, hi)`` for a normal truncated to [lo, hi] (a mass that stays
        positive), ``(median, sigma)`` for a log-normal (sigma of the
        logarithm: a positive parameter with a relative spread).
    """

    name: str
    distribution: str
    arguments: tuple

    def describe(self):
        """Short text such as ``mass ~ normal(6.7e-05, 3e-06)``."""
        args = ", ".join(f"{a:.6g}" for a in self.arguments)
        return f"{self.name} ~ {self.distribution}({args})"

    def draw(self, rng, size):
        """Draw `size` values with the generator `rng`.

        Parameters
        ----------
        rng : numpy.random.Generator
        size : int
        """
        a, b = self.arguments[:2]
        if self.distribution == "uniform":
            return rng.uniform(a, b, size)
        if self.distribution == "normal":
            return rng.normal(a, b, size)
        if self.distribution == "lognormal":
            return rng.lognormal(math.log(a), b, size)
        return self.ppf(rng.uniform(0.0, 1.0, size))

    def frozen(self):
        """The distribution as a frozen ``scipy.stats`` distribution (with ``ppf``, for samplers)."""
        from scipy import stats

        args = self.arguments
        if self.distribution == "uniform":
            return stats.uniform(loc=args[0], scale=args[1] - args[0])
        if self.distribution == "normal":
            return stats.norm(loc=args[0], scale=args[1])
        if self.distribution == "lognormal":
            return stats.lognorm(s=args[1], scale=args[0])
        mean, std, lo, hi = args
        return stats.truncnorm((lo - mean) / std, (hi - mean) / std, loc=mean, scale=std)

    def ppf(self, u):
        """Values at probabilities u (the inverse CDF), array_like in (0, 1).

        Parameters
        ----------
        u : array_like
        """
        u = np.asarray(u, dtype=float)
        if self.distribution == "uniform":
            lo, hi = self.arguments
            return lo + u * (hi - lo)
        return self.frozen().ppf(u)


def _each_once(option, items):
    """Refuse a parameter that two `option` strings give (the last would otherwise win, or both count)."""
    given = {}
    for text in items:
        if not isinstance(text, str) or "=" not in text:
            continue                  # malformed: its own message when parsed
        name, rest = (part.strip() for part in text.split("=", 1))
        if name in given:
            raise SpecError(f"{option} {name} given twice ({given[name]}, {rest}): give each parameter once")
        given[name] = rest


def _split_name(text, option, form):
    if not isinstance(text, str) or "=" not in text:
        raise SpecError(f"{option} expects {form}, got {text!r}")
    name, rest = text.split("=", 1)
    name, rest = name.strip(), rest.strip()
    if not _NAME.match(name):
        raise SpecError(f"{option} {text!r}: {name!r} is not a parameter name")
    if not rest:
        raise SpecError(f"{option} {text!r}: nothing after '='; expected {form}")
    return name, rest


def _number(text, what):
    try:
        return evaluate(text.strip(), {})
    except ParameterError:
        raise SpecError(f"{what}: {text.strip()!r} is not a number; give a number or an arithmetic "
                        "expression such as 0.3, 1e-6, pi/12 or 10*deg") from None


def _split_arguments(text):
    """Split at commas that are not inside parentheses."""
    parts, depth, current = [], 0, []
    for ch in text:
        if ch == "(":
            depth += 1
        elif ch == ")":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(current))
            current = []
        else:
            current.append(ch)
    parts.append("".join(current))
    return parts


def parse_grid(text):
    """Parse ``NAME=START:STOP:COUNT`` (evenly spaced, both ends included) or ``NAME=V1,V2,...``.

    START may be larger than STOP (a descending grid).  COUNT is a whole
    number >= 1; COUNT = 1 needs START = STOP, and COUNT > 1 needs START != STOP
    (otherwise every design would be the same).

    Parameters
    ----------
    text : str

    Returns
    -------
    GridAxis

    Raises
    ------
    ParameterError
        With one line saying what is wrong and what is allowed.

    Examples
    --------
    >>> parse_grid("alpha=0:pi/4:3").values
    (0.0, 0.39269908169872414, 0.7853981633974483)
    >>> parse_grid("arm=0.01, 0.02").values
    (0.01, 0.02)
    """
    form = "NAME=START:STOP:COUNT or NAME=V1,V2,..."
    name, rest = _split_name(text, "--grid", form)
    where = f"--grid {text!r}"
    if ":" in rest:
        parts = rest.split(":")
        if len(parts) != 3:
            raise SpecError(f"{where}: expected NAME=START:STOP:COUNT (three fields), got {len(parts)}")
        start = _number(parts[0], f"{where} START")
        stop = _number(parts[1], f"{where} STOP")
        raw = parts[2].strip()
        if not re.fullmatch(r"[0-9]+", raw):
            raise SpecError(f"{where}: COUNT must be a whole number >= 1, got {raw!r}")
        count = int(raw)
        if count < 1:
            raise SpecError(f"{where}: COUNT must be >= 1, got {count}")
        if count > MAX_DESIGNS:
            raise SpecError(f"{where}: COUNT {count} is too large (at most {MAX_DESIGNS})")
        if count == 1 and start != stop:
            raise SpecError(f"{where}: COUNT = 1 needs START = STOP (one value); "
                            f"write {name}=VALUE for a single value")
        if count > 1 and start == stop:
            raise SpecError(f"{where}: START = STOP with COUNT = {count} gives {count} identical designs")
        check_work(f"a grid axis of {count:,} values", nbytes=_BYTES_PER_GRID_VALUE * count,
                   hint="use fewer values, or --sample for a random cover of a range")
        values = np.linspace(start, stop, count)
        return GridAxis(name=name, values=tuple(float(v) for v in values))
    items = [p for p in _split_arguments(rest)]
    if any(not p.strip() for p in items):
        raise SpecError(f"{where}: empty value in the list; expected {form}")
    values = tuple(_number(p, f"{where} value") for p in items)
    if len(set(values)) != len(values):
        raise SpecError(f"{where}: a value is repeated; each grid value must be distinct")
    return GridAxis(name=name, values=values)


def parse_sample(text, option="--sample"):
    """Parse ``NAME=uniform(lo, hi)`` or ``NAME=normal(mean, std)``.

    Parameters
    ----------
    text : str
    option : str, optional
        The command-line option named in errors (default ``--sample``).

    Returns
    -------
    SampleAxis

    Raises
    ------
    ParameterError
        For an unknown distribution, a wrong number of arguments, a value
        that is not a number, ``lo >= hi`` or ``std <= 0``.

    Examples
    --------
    >>> parse_sample("mass=normal(67e-6, 2e-6)")
    SampleAxis(name='mass', distribution='normal', arguments=(6.7e-05, 2e-06))
    """
    form = ("NAME=uniform(lo, hi), NAME=normal(mean, std), NAME=truncnormal(mean, std, lo, hi) or "
            "NAME=lognormal(median, sigma)")
    name, rest = _split_name(text, option, form)
    where = f"{option} {text!r}"
    match = _CALL.match(rest)
    if not match:
        raise SpecError(f"{where}: expected {form}")
    dist, inner = match.group(1), match.group(2)
    if dist not in DISTRIBUTIONS:
        raise SpecError(f"{where}: unknown distribution {dist!r}; use uniform(lo, hi), normal(mean, std), "
                        "truncnormal(mean, std, lo, hi) or lognormal(median, sigma)")
    arg_names = DISTRIBUTIONS[dist]
    parts = _split_arguments(inner) if inner.strip() else []
    if len(parts) != len(arg_names):
        raise SpecError(f"{where}: {dist} takes {len(arg_names)} arguments ({', '.join(arg_names)}), "
                        f"got {len(parts)}")
    args = tuple(_number(p, f"{where} {an}") for p, an in zip(parts, arg_names))
    if dist == "uniform" and not args[0] < args[1]:
        raise SpecError(f"{where}: uniform(lo, hi) needs lo < hi, got lo = {args[0]:.6g}, hi = {args[1]:.6g}")
    if dist in ("normal", "truncnormal") and not args[1] > 0:
        raise SpecError(f"{where}: {dist} needs std > 0, got {args[1]:.6g}")
    if dist == "truncnormal" and not args[2] < args[3]:
        raise SpecError(f"{where}: truncnormal(mean, std, lo, hi) needs lo < hi, got lo = {args[2]:.6g}, "
                        f"hi = {args[3]:.6g}")
    if dist == "lognormal" and not (args[0] > 0 and args[1] > 0):
        raise SpecError(f"{where}: lognormal(median, sigma) needs median > 0 and sigma > 0, got "
                        f"{args[0]:.6g}, {args[1]:.6g}")
    return SampleAxis(name=name, distribution=dist, arguments=args)


def saltelli_draws(samples, n, seed=0):
    """Saltelli's design for Sobol' indices: A, B and the A_B(i), rows stacked, shape (N (d + 2), d).

    A and B are the first and last d columns of one scrambled Sobol' sequence of 2 d dimensions
    (``scipy.stats.qmc.Sobol``, `seed`), mapped through each distribution's inverse CDF; A_B(i) is A
    with column i from B.  Rows ``0 .. N-1`` are A, ``N .. 2N-1`` B, then each A_B(i) in turn.

    Parameters
    ----------
    samples : sequence of SampleAxis
    n : int
        Base size N, a power of 2.
    seed : int, optional

    Returns
    -------
    numpy.ndarray
    """
    from scipy.stats import qmc

    d = len(samples)
    u = qmc.Sobol(d=2 * d, scramble=True, seed=int(seed)).random(int(n))
    a = np.stack([s.ppf(u[:, i]) for i, s in enumerate(samples)], axis=1)
    b = np.stack([s.ppf(u[:, d + i]) for i, s in enumerate(samples)], axis=1)
    ab = np.repeat(a[None], d, axis=0)
    for i in range(d):
        ab[i, :, i] = b[:, i]
    return np.concatenate([a, b, ab.reshape(d * int(n), d)])


@dataclass(frozen=True, eq=False)
class SweepSpec:
    """The designs of a sweep: grid axes x sample draws.

    Attributes
    ----------
    grids : tuple of GridAxis
    samples : tuple of SampleAxis
    n_samples : int
        Number of draws N (1 when nothing is sampled).
    seed : int
        Seed of the generator the draws come from.
    draws : numpy.ndarray, shape (n_samples, len(samples))
        The drawn values, one column per sampled parameter.
    sampling : {'random', 'lhs', 'sobol'}
        How the draws were made (:data:`SAMPLINGS`).
    """

    grids: tuple
    samples: tuple
    n_samples: int
    seed: int
    draws: np.ndarray
    sampling: str = "random"

    @classmethod
    def from_strings(cls, grids=(), samples=(), n_samples=None, seed=0, sampling="random"):
        """Build a spec from command-line style strings.

        Parameters
        ----------
        grids : sequence of str
            ``NAME=START:STOP:COUNT`` or ``NAME=V1,V2,...`` each.
        samples : sequence of str
            ``NAME=uniform(lo, hi)`` or ``NAME=normal(mean, std)`` each.
        n_samples : int, optional
            Number of draws; required when `samples` is not empty.
        seed : int, optional
            Seed of the random generator (default 0).
        sampling : {'random', 'lhs', 'sobol'}, optional
            Independent draws (default), a Latin hypercube or a scrambled
            Sobol sequence.

        Returns
        -------
        SweepSpec
        """
        _each_once("--grid", grids)
        _each_once("--sample", samples)
        return cls.build([parse_grid(g) for g in grids], [parse_sample(s) for s in samples],
                         n_samples=n_samples, seed=seed, sampling=sampling)

    @classmethod
    def build(cls, grids=(), samples=(), n_samples=None, seed=0, sampling="random"):
        """Build a spec from parsed axes.

        Parameters
        ----------
        grids : sequence of GridAxis
        samples : sequence of SampleAxis
        n_samples : int, optional
            Number of draws; required when `samples` is not empty.
        seed : int, optional
            Seed of the random generator (default 0).
        sampling : {'random', 'lhs', 'sobol'}, optional
            How the draws are made (default independent random draws).

        Returns
        -------
        SweepSpec
        """
        if sampling not in SAMPLINGS:
            raise SpecError(f"--sampling must be one of {', '.join(SAMPLINGS)}, got {sampling!r}")
        grids, samples = tuple(grids), tuple(samples)
        names = [g.name for g in grids] + [s.name for s in samples]
        for name in names:
            if names.count(name) > 1:
                both = name in {g.name for g in grids} and name in {s.name for s in samples}
                what = "both gridded and sampled" if both else "given twice"
                raise SpecError(f"parameter {name!r} is {what}; each parameter may appear once")
        try:
            seed = check_seed(seed, "--seed")
        except ParameterError as exc:
            raise SpecError(str(exc)) from None
        if samples:
            if n_samples is None:
                raise SpecError("--sample needs --samples N (the number of draws)")
            if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
                raise SpecError(f"--samples must be a whole number >= 1, got {n_samples!r}")
        elif n_samples is not None:
            raise SpecError("--samples needs at least one --sample NAME=DIST(...)")
        n = int(n_samples) if samples else 1
        total = n
        for g in grids:
            total *= len(g.values)
        if total > MAX_DESIGNS:
            raise SpecError(f"the sweep has {total} designs; at most {MAX_DESIGNS} are allowed")
        if sampling != "random" and not samples:
            raise SpecError("--sampling goes with --sample NAME=DIST(...) and --samples N")
        if sampling == "random":
            rng = np.random.default_rng(int(seed))
            draws = (np.stack([s.draw(rng, n) for s in samples], axis=1) if samples
                     else np.zeros((1, 0)))
        elif sampling == "saltelli":
            if n < 16 or n & (n - 1):
                raise SpecError(f"--sampling saltelli needs --samples N a power of 2 >= 16 (N (d + 2) designs), "
                                f"got {n}")
            draws = saltelli_draws(samples, n, int(seed))
            n = draws.shape[0]
        else:
            from scipy.stats import qmc

            if sampling == "sobol" and n & (n - 1):
                raise SpecError(f"--sampling sobol needs --samples a power of 2 (its balance properties), got {n}")
            engine = (qmc.LatinHypercube(d=len(samples), seed=int(seed)) if sampling == "lhs"
                      else qmc.Sobol(d=len(samples), scramble=True, seed=int(seed)))
            u = engine.random(n)
            draws = np.stack([s.ppf(u[:, j]) for j, s in enumerate(samples)], axis=1)
        return cls(grids=grids, samples=samples, n_samples=n, seed=int(seed), draws=draws, sampling=sampling)

    @functools.cached_property
    def _grid_arrays(self):
        """The grid axes' values as arrays, made once (a chunk's designs are looked up in them)."""
        return tuple(np.asarray(g.values, dtype=float) for g in self.grids)

    @property
    def parameter_names(self):
        """Swept parameter names: grid axes first, then sampled ones."""
        return [g.name for g in self.grids] + [s.name for s in self.samples]

    @property
    def grid_shape(self):
        """Number of values of each grid axis."""
        return tuple(len(g.values) for g in self.grids)

    @property
    def n_grid_points(self):
        """Number of grid points (1 without grid axes)."""
        return int(np.prod(self.grid_shape, dtype=np.int64)) if self.grids else 1

    @property
    def n_designs(self):
        """Number of designs: grid points x draws."""
        return self.n_grid_points * self.n_samples

    def design_values(self, ids):
        """Parameter values of designs by id.

        Parameters
        ----------
        ids : array_like of int
            Design ids in ``[0, n_designs)``.

        Returns
        -------
        numpy.ndarray, shape (len(ids), len(parameter_names))
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.n_designs):
            raise SpecError(f"design ids must be in [0, {self.n_designs})")
        out = np.empty((ids.size, len(self.grids) + len(self.samples)))
        grid_index, draw_index = np.divmod(ids, self.n_samples)
        if self.grids:
            coords = np.unravel_index(grid_index, self.grid_shape)
            for j, (values, c) in enumerate(zip(self._grid_arrays, coords)):
                out[:, j] = values[c]
        if self.samples:
            out[:, len(self.grids):] = self.draws[draw_index]
        return out

    def describe(self):
        """Readable one-line summary of the spec."""
        parts = [g.describe() for g in self.grids] + [s.describe() for s in self.samples]
        how = {"random": "", "lhs": ", Latin hypercube", "sobol": ", Sobol", "saltelli": ", Saltelli"}[self.sampling]
        tail = f" x {self.n_samples} draws (seed {self.seed}{how})" if self.samples else ""
        return (f"{self.n_designs} designs: " + "; ".join(parts) + tail) if parts \
            else "1 design (no --grid or --sample)"

    def identity(self):
        """A compact JSON-ready description that identifies the designs (for provenance records).

        Like :meth:`to_dict`, but a grid axis of more than 64 values is
        given by its count, first and last value and the SHA-256 of its
        values (so a record stays small for a grid of millions of values).

        >>> SweepSpec.from_strings(grids=["alpha=0:1:100"]).identity()["grids"][0]["count"]
        100
        """
        grids = []
        for g in self.grids:
            values = np.asarray(g.values, dtype=float)
            if values.size <= 64:
                grids.append({"name": g.name, "values": values.tolist()})
            else:
                grids.append({"name": g.name, "count": int(values.size), "first": float(values[0]),
                              "last": float(values[-1]), "sha256": hashlib.sha256(values.tobytes()).hexdigest()})
        return {"grids": grids,
                "samples": [{"name": s.name, "distribution": s.distribution, "arguments": list(s.arguments)}
                            for s in self.samples],
                "n_samples": self.n_samples, "seed": self.seed, "n_designs": self.n_designs,
                **({} if self.sampling == "random" else {"sampling": self.sampling})}

    def to_dict(self):
        """JSON-ready description of the spec."""
        return {"grids": [{"name": g.name, "values": list(g.values)} for g in self.grids],
                "samples": [{"name": s.name, "distribution": s.distribution, "arguments": list(s.arguments)}
                            for s in self.samples],
                "n_samples": self.n_samples, "seed": self.seed, "n_designs": self.n_designs,
                **({} if self.sampling == "random" else {"sampling": self.sampling})}
