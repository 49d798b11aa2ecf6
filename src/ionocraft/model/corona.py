"""Corona onset from the emitter's geometry: Peek's law, an option beside a fitted onset voltage.

Peek's empirical law (F. W. Peek, *Dielectric Phenomena in High-Voltage
Engineering*, 3rd ed., McGraw-Hill 1929) gives the surface field at which a
thin wire of radius r starts a corona in air of relative density delta
(1 at 20 deg C and 101.3 kPa)::

    E_c = E0 delta (1 + K / sqrt(delta r)),   E0 = 3.1e6 V/m,   K = 0.0308 m^0.5

and the field at the surface of a wire of radius r facing a collector at a
gap d much larger than r is ``V / (r ln(d / r))`` (the coaxial
approximation EHD thruster studies use, e.g. Masuyama and Barrett, Proc. R.
Soc. A 469, 2013), so the onset voltage is::

    V0 = E_c r ln(d / r)

In a vehicle file it is the expression function ``peek_onset(radius, gap,
density_ratio)`` (:mod:`ionocraft.model.expressions`), for example
``onset_voltage = "peek_onset(emitter_radius, gap, 1.0)"`` in ``[electrical]``:
a 25 um emitter at the Berkeley preset's 0.5 mm gap gives 1.66 kV against
its fitted 1.64 kV.

>>> round(peek_onset_voltage(25e-6, 500e-6, 1.0))
1662
"""

from __future__ import annotations

import math

__all__ = ["PEEK_FIELD", "PEEK_K", "peek_onset_voltage", "make_peek"]

#: Peek's breakdown field of air at relative density 1 (V/m).
PEEK_FIELD = 3.1e6
#: Peek's radius term (m^0.5).
PEEK_K = 0.0308


def make_peek(sqrt, log):
    """Peek's onset voltage ``f(radius, gap, density_ratio)`` with the given ``sqrt`` and ``log`` (floats, NumPy,
    SymPy: one formula for every route of the expression evaluator).

    Parameters
    ----------
    sqrt, log : callable
    """

    def peek(radius, gap, density_ratio):
        field = PEEK_FIELD * density_ratio * (1 + PEEK_K / sqrt(density_ratio * radius))
        return field * radius * log(gap / radius)

    return peek


def peek_onset_voltage(radius, gap, density_ratio=1.0):
    """Corona onset voltage (V) of a wire emitter of radius `radius` (m) at gap `gap` (m), Peek's law.

    Parameters
    ----------
    radius : float
        Emitter radius (m), much smaller than the gap.
    gap : float
        Emitter-collector gap (m).
    density_ratio : float, optional
        Air density relative to 20 deg C, 101.3 kPa (default 1).

    Returns
    -------
    float
    """
    return make_peek(math.sqrt, math.log)(radius, gap, density_ratio)
