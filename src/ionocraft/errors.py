"""Exception types raised by the ionocraft API.

Every error a user can cause (a bad vehicle file, an unknown parameter, a
vehicle that cannot hover, ...) raises a subclass of :class:`IonocraftError`.
The command line turns these into one line on stderr and exit code 2; Python
callers can catch them by type.  They also derive from :class:`ValueError`
so that generic ``except ValueError`` code keeps working.

:func:`check_seed` is the one check of a random seed (every ``--seed`` and
every ``seed=`` of the API).
"""

from __future__ import annotations

import operator

__all__ = [
    "IonocraftError",
    "VehicleError",
    "VehicleFileError",
    "ParameterError",
    "HoverInfeasibleError",
    "UncontrollableError",
    "OutputPathError",
    "WorkTooLargeError",
    "check_seed",
    "SEED_MAX",
]

#: The largest seed: seeds are whole numbers 0 .. 2**64 - 1 (the sensor noise hashes the seed's 64 bits;
#: a larger one would give the noise of another seed).
SEED_MAX = 2**64 - 1


def check_seed(seed, what="seed"):
    """`seed` as an int, or :class:`ParameterError`: a whole number from 0 to :data:`SEED_MAX`.

    Parameters
    ----------
    seed : int
        The seed given (an integer type; not a bool, not a float).
    what : str, optional
        Its name in the message (``"--seed"``).

    Returns
    -------
    int

    >>> check_seed(7)
    7
    >>> check_seed(-1)
    Traceback (most recent call last):
    ...
    ionocraft.errors.ParameterError: seed must be a whole number from 0 to 2**64 - 1 (18446744073709551615), got -1
    """
    try:
        value = None if isinstance(seed, bool) else operator.index(seed)
    except TypeError:
        value = None
    if value is None or not 0 <= value <= SEED_MAX:
        raise ParameterError(f"{what} must be a whole number from 0 to 2**64 - 1 ({SEED_MAX}), got {seed!r}")
    return value


class IonocraftError(ValueError):
    """Base class of every error caused by user input."""


class VehicleError(IonocraftError):
    """A vehicle description is physically invalid (mass <= 0, max < min, ...)."""


class VehicleFileError(VehicleError):
    """A vehicle file is missing, unreadable, not TOML, or breaks the schema."""


class ParameterError(IonocraftError):
    """An unknown parameter name, a value that is not a number, or a value out of range."""


class HoverInfeasibleError(IonocraftError):
    """No admissible thrust (within every thruster's limits) holds hover.

    Attributes
    ----------
    required_thrust : numpy.ndarray or None
        The thrusts (N) that would hold hover if the limits were ignored,
        or None when no thrust at all produces the hover wrench.
    violations : list of str
        Human-readable description of each violated limit.
    """

    def __init__(self, message, required_thrust=None, violations=()):
        super().__init__(message)
        self.required_thrust = required_thrust
        self.violations = list(violations)


class UncontrollableError(IonocraftError):
    """A design step needs a controllable linearization and did not get one.

    Attributes
    ----------
    uncontrollable_states : list of str
        Names of the states that carry the uncontrollable subspace.
    """

    def __init__(self, message, uncontrollable_states=()):
        super().__init__(message)
        self.uncontrollable_states = list(uncontrollable_states)


class OutputPathError(ParameterError):
    """An output path that cannot be written: wrong extension, a file where a folder should be, no permission."""


class WorkTooLargeError(ParameterError):
    """A run estimated to need more memory than the machine has, or longer than allowed without consent.

    Attributes
    ----------
    seconds : float or None
        Estimated run time (s).
    nbytes : float or None
        Estimated memory (bytes).
    """

    def __init__(self, message, seconds=None, nbytes=None):
        super().__init__(message)
        self.seconds = seconds
        self.nbytes = nbytes
