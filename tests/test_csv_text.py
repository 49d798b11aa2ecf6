"""The compiled CSV formatter writes numpy.savetxt's bytes (issue 31 item 4: CSV written vectorized)."""

from __future__ import annotations

import dataclasses
import io

import numpy as np

import ionocraft.simulation.outputs as outputs
from ionocraft.io.csv_text import format_block
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate

EDGES = [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 1e-5, 1e-4, 9.9999999995e-5, 9.999999999e-5, 0.5, 1.5, 2.5,
         1e10, 9999999999.5, 9999999999.4, 12345678905.0, 12345678915.0, 1.0000000005, 1e22, 1e23, 1e-22, 1e-23,
         5e-324, 1.7976931348623157e308, 123456789.0, 1234567890.0, 12345678901.0, 0.1, 0.2, 0.3, 1 / 3, 2 / 3,
         1e-280, 1e300, 99999.999995, -2.204e-16, 8.866e-16, 1e-300, -1e-310]


def _savetxt(data, index=None):
    fh = io.BytesIO()
    if index is None:
        np.savetxt(fh, data, delimiter=",", fmt="%.10g")
    else:
        np.savetxt(fh, np.column_stack([index, data]), delimiter=",", fmt=["%d"] + ["%.10g"] * data.shape[1])
    return fh.getvalue()


def test_format_block_is_savetxt_to_the_byte():
    rng = np.random.default_rng(7)
    n = 8_000
    values = np.concatenate([
        np.array(EDGES),
        rng.standard_normal(n),                                          # states of order 1
        rng.standard_normal(n) * 10.0 ** rng.integers(-320, 308, n),     # every exponent
        np.round(rng.standard_normal(n) * 1e6) / 1e6,                    # short decimals
        np.round(rng.standard_normal(n) * 1e4) / 2.0 ** rng.integers(0, 20, n),   # exact binary fractions
        rng.integers(-10**12, 10**12, n) * 5.0 + 5.0 * 10.0 ** rng.integers(-30, 5, n),  # ties of the 11th digit
    ])
    data = values[: values.size // 6 * 6].reshape(-1, 6)
    index = np.arange(data.shape[0]) - 5
    assert format_block(data) == _savetxt(data)
    assert format_block(data, index=index, threads=2, rows_per_piece=1000) == _savetxt(data, index)
    out = io.BytesIO()
    assert format_block(data, index=index, out=out) == len(out.getvalue())
    assert out.getvalue() == _savetxt(data, index)
    assert format_block(np.zeros((0, 3))) == b""


def test_to_csv_compiled_equals_savetxt(tmp_path, monkeypatch):
    """A run's CSV (one vehicle, and the long format of three) is the same file from either writer."""
    one = simulate(load_vehicle("paper-ehdav"), scenario="hover-recovery", duration=0.05, progress=False)
    # three vehicles from one run (no batched kernel to compile here): scaled copies of its records
    scale = np.array([1.0, -1.5, 1e-7])[:, None, None]
    three = dataclasses.replace(one, states=one.states * scale, thrust_commanded=one.thrust_commanded * scale,
                                thrust_applied=one.thrust_applied * scale)
    for name, result in (("one", one), ("three", three)):
        files = []
        for limit in (0, 10**18):
            monkeypatch.setattr(outputs, "COMPILED_CSV_VALUES", limit)
            path = tmp_path / f"{name}-{limit}.csv"
            result.to_csv(path)
            files.append(path.read_bytes())
        assert files[0] == files[1]
    assert files[0].count(b"\n") == 2 + 3 * one.time.size and b"\nvehicle,time_s," in files[0]
