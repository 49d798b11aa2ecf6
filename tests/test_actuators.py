"""Thruster dynamics (ionocraft.model.actuators): the lag and the rate limit against closed forms, in flight."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from ionocraft.errors import ParameterError, VehicleFileError
from ionocraft.model.actuators import ActuatorModel, actuator_model
from ionocraft.model.trim import hover_trim
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import Uncertainty, simulate

PRESET = Path(__file__).resolve().parents[1] / "src" / "ionocraft" / "presets" / "paper-ehdav.toml"


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle("paper-ehdav")


def _file(tmp_path, table, name="lagged.toml"):
    path = tmp_path / name
    path.write_text(PRESET.read_text() + "\n[actuator]\n" + table + "\n")
    return path


def test_a_step_of_command_follows_the_exact_lag(vehicle):
    """Command 10 % above hover from t = 10 ms: each step applies the mean of the exponential, and the climb
    speed is the integral of the lagged thrust (the paper model, level: z'' = (sum of thrusts cos a - m g) / m)."""
    u = hover_trim(vehicle).thrust
    tau, dt = 0.005, 1e-3
    run = simulate(vehicle, thrust=np.vstack([u, 1.1 * u]), thrust_times=[0.0, 0.01], duration=0.05,
                   actuator=ActuatorModel(time_constant=tau))
    applied = run.thrust_applied[0, :-1, 0]
    k = np.arange(40)
    c, u0 = 1.1 * u[0], u[0]
    mean = c + (u0 - c) * np.exp(-k * dt / tau) * tau / dt * -np.expm1(-dt / tau)
    assert np.allclose(applied[:10], u0, rtol=0, atol=1e-18)
    assert np.allclose(applied[10:], mean, rtol=1e-12)
    t_end = 0.04
    impulse = c * t_end + (u0 - c) * tau * -np.expm1(-t_end / tau)            # integral of the lagged thrust
    cos_a = math.cos(0.3)
    z_dot = (4 * cos_a * impulse - vehicle.mass * vehicle.gravity * t_end) / vehicle.mass
    assert run.state("z_dot")[0, -1] == pytest.approx(z_dot, rel=1e-9)


def test_the_rate_limit_ramps(vehicle):
    u = hover_trim(vehicle).thrust
    rate = 2e-3                                                            # N/s: 2 uN per 1 ms step
    run = simulate(vehicle, thrust=np.vstack([u, 1.2 * u]), thrust_times=[0.0, 0.01], duration=0.05,
                   actuator=ActuatorModel(rate_limit=rate))
    applied = run.thrust_applied[0, :-1, 0]
    steps = np.diff(applied[10:26])
    assert np.allclose(steps, rate * 1e-3, rtol=1e-9)                     # a ramp of 2 uN per step
    assert applied[10] == pytest.approx(u[0] + 0.5 * rate * 1e-3, rel=1e-12)     # its first step's mean
    assert applied[-1] == pytest.approx(1.2 * u[0], rel=1e-12)            # then the command (34 uN after 17 steps)
    assert run.provenance["settings"]["actuator"] == [{"time_constant_s": 0.0, "rate_limit_N_per_s": rate,
                                                        "source": "assumption"}]


def test_a_lag_beyond_the_delay_margin_loses_the_hover_lqr(vehicle):
    """The loop analysis gives a 9.1 ms delay margin: a 5 ms lag settles, 20 ms diverges (docs/control.md)."""
    fast = simulate(vehicle, scenario="hover-recovery", actuator=ActuatorModel(time_constant=0.005))
    slow = simulate(vehicle, scenario="hover-recovery", actuator=ActuatorModel(time_constant=0.02))
    assert fast.summary(0)["target_reached"]
    assert slow.stop_reason[0].startswith("diverged: pitch or roll beyond 90 deg")
    none = simulate(vehicle, scenario="hover-recovery", actuator=ActuatorModel(time_constant=0.0))
    plain = simulate(vehicle, scenario="hover-recovery")
    assert np.array_equal(none.states, plain.states)                       # no dynamics: the same bits


@pytest.mark.slow
def test_controller_memory_survives_chunks_and_batches(vehicle):
    """Actuator states and integrals (lqr-integral) persist across progress chunks and blocks of vehicles:
    batched, chunked, and one vehicle alone give the same bits (one batched variant for both memories)."""
    act = ActuatorModel(time_constant=0.004, rate_limit=0.02)
    kw = dict(scenario="yaw-step", duration=0.6, actuator=act, seed=3, controller="lqr-integral",
              uncertainty=Uncertainty(thrust_gain_std=0.05, mass_std=0.05))
    whole = simulate(vehicle, n_vehicles=3, progress=False, **kw)
    chunked = simulate(vehicle, n_vehicles=3, progress=True, **kw)
    assert np.array_equal(whole.states, chunked.states)
    alone = simulate(vehicle, scenario="yaw-step", duration=0.6, actuator=act, controller="lqr-integral",
                     thrust_gain=whole.plant["thrust_gain"][2], mass_scale=whole.plant["mass"][2] / vehicle.mass)
    assert np.array_equal(alone.states[0], whole.states[2])


def test_vehicle_file_table_and_its_errors(tmp_path, cli):
    path = _file(tmp_path, 'time_constant = 0.004   # s\nrate_limit = 0.05   # N/s\nsource = "assumption"')
    v = load_vehicle(str(path))
    assert actuator_model(v) == ActuatorModel(time_constant=0.004, rate_limit=0.05, source="assumption")
    assert actuator_model(load_vehicle("paper-ehdav")) is None
    run = simulate(v, scenario="hover-recovery", duration=0.2)
    assert run.provenance["settings"]["actuator"][0]["time_constant_s"] == 0.004
    for table, message in [('time_constant = -1\nsource = "assumption"', "must be a finite number of seconds >= 0"),
                           ('time_constant = 0.01', "needs a source"),
                           ('time_constant = "fast"\nsource = "x"', "must be a number (s)"),
                           ('lag = 0.01\nsource = "x"', "unknown key 'lag'")]:
        bad = _file(tmp_path, table, "bad.toml")
        with pytest.raises(VehicleFileError, match=message.replace("(", r"\(").replace(")", r"\)")):
            simulate(load_vehicle(str(bad)), scenario="hover-recovery", duration=0.1)
        res = cli("simulate", bad, "--scenario", "hover-recovery", "--duration", "0.1", "--csv", tmp_path / "o.csv")
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and message in res.stderr
        assert not (tmp_path / "o.csv").exists()
    res = cli("simulate", path, "--scenario", "hover-recovery", "--duration", "0.2", "--actuator-time-constant",
              "0.02", "--json")
    assert res.returncode == 0, res.stderr
    act = json.loads(res.stdout)["provenance"]["settings"]["actuator"][0]
    assert act["time_constant_s"] == 0.02 and act["rate_limit_N_per_s"] == 0.05       # the file's rate kept
    with pytest.raises(ParameterError, match="use method 'rk4'"):
        simulate(v, scenario="hover-recovery", method="adaptive")
    with pytest.raises(ParameterError, match="hold must be 'step'"):
        simulate(v, scenario="hover-recovery", hold="none")
    with pytest.raises(ParameterError, match="rate_limit must be a number of N/s > 0"):
        ActuatorModel(rate_limit=0.0)


def test_wind_acts_through_the_drag(tmp_path, cli):
    """Open loop at hover thrust, level: x_dot = w (1 - exp(-d t / m)); the LQR keeps an offset, integral
    action none; the vehicle file's [wind] table, the CLI option and their errors."""
    from ionocraft.model.environment import wind_velocity

    drag = load_vehicle(str(PRESET.parents[3] / "examples" / "paper-ehdav-drag.toml"))
    u = hover_trim(drag).thrust
    run = simulate(drag, thrust=np.tile(u, (500, 1)), wind=[0.1, 0.0, 0.0])
    d, m = drag.damping[0], drag.mass
    assert np.max(np.abs(run.state("x_dot")[0] - 0.1 * -np.expm1(-d * run.time / m))) < 1e-12
    lqr = simulate(drag, "hover-recovery", wind=[0.1, 0, 0], duration=10.0)
    pi = simulate(drag, "hover-recovery", wind=[0.1, 0, 0], duration=10.0, controller="lqr-integral")
    assert lqr.summary(0)["final_state"]["x"] == pytest.approx(8.6e-4, rel=0.01)
    assert abs(pi.summary(0)["final_state"]["x"]) < 1e-5
    calm = simulate(load_vehicle("paper-ehdav"), "hover-recovery", wind=[5.0, 0, 0], duration=0.5)
    plain = simulate(load_vehicle("paper-ehdav"), "hover-recovery", duration=0.5)
    assert np.array_equal(calm.states, plain.states)                     # no damping: no wind felt
    path = tmp_path / "windy.toml"
    path.write_text((PRESET.parents[3] / "examples" / "paper-ehdav-drag.toml").read_text()
                    + '\n[wind]\nvelocity = [0.1, 0, 0]   # m/s\nsource = "assumption"\n')
    windy = load_vehicle(str(path))
    assert wind_velocity(windy).tolist() == [0.1, 0.0, 0.0]
    from_file = simulate(windy, "hover-recovery", duration=10.0)
    assert from_file.summary(0)["final_state"]["x"] == pytest.approx(lqr.summary(0)["final_state"]["x"], rel=1e-12)
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--wind", "0.1,0", "--duration", "0.1")
    assert res.returncode == 2 and "three finite numbers" in res.stderr
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--wind", "a,b,c", "--duration", "0.1")
    assert res.returncode == 2 and "three numbers" in res.stderr
    path.write_text(PRESET.read_text() + '\n[wind]\nvelocity = [0.1, 0]\nsource = "x"\n')
    res = cli("simulate", path, "--scenario", "hover-recovery", "--duration", "0.1")
    assert res.returncode == 2 and "velocity must be three finite numbers" in res.stderr


def test_a_gust_acts_through_the_drag_as_the_convolution_of_its_shape(tmp_path, cli):
    """Open loop at hover thrust: m v' = -d (v - w(t)) with the 1-cosine gust w, so v is the convolution of w
    with (d/m) exp(-d t/m): SciPy's quad of it is the independent route for every integrator."""
    from scipy.integrate import quad

    from ionocraft.model.environment import Gust, gust_factor, wind_gust

    drag = load_vehicle(str(PRESET.parents[3] / "examples" / "paper-ehdav-drag.toml"))
    u = hover_trim(drag).thrust
    rate = drag.damping[0] / drag.mass
    gust = Gust(velocity=(0.2, 0.0, 0.0), start=0.1, duration=0.2)

    def exact(t):
        return quad(lambda s: rate * math.exp(-rate * (t - s)) * 0.2 * gust_factor(s, 0.1, 0.2), 0.0, t,
                    points=[0.1, 0.3], limit=200, epsabs=1e-15, epsrel=1e-13)[0]

    # (the adaptive method's gust: tests/test_simulation.py, where its compiled functions are already loaded)
    runs = {"rk4": simulate(drag, thrust=np.tile(u, (500, 1)), gust=gust),
            "quaternion": simulate(drag, thrust=np.tile(u, (500, 1)), gust=gust, model="quaternion")}
    want = np.array([exact(t) for t in runs["rk4"].time])
    assert want.max() > 5e-3
    for name, run in runs.items():
        assert np.max(np.abs(run.state("x_dot")[0] - want)) < 2e-12, name
    assert runs["rk4"].provenance["settings"]["gust"][0]["duration_s"] == 0.2
    # its figure shades the gust's interval on every axis and says so
    from ionocraft.simulation.figures import plot_time_series

    fig = plot_time_series(runs["rk4"], tmp_path / "gust.png", time_window=None)
    assert all(len(ax.patches) == 1 for ax in fig.axes[:4])
    span = fig.axes[0].patches[0]
    assert (span.get_x(), span.get_x() + span.get_width()) == (pytest.approx(0.1), pytest.approx(0.3))
    assert "shaded: 1-cosine gust (0.2 m/s peak)" in fig._suptitle.get_text()
    calm_fig = plot_time_series(simulate(drag, thrust=np.tile(u, (50, 1))), time_window=None)
    assert all(len(ax.patches) == 0 for ax in calm_fig.axes)
    np.testing.assert_array_equal(gust.at(0.2), [0.2, 0.0, 0.0])
    # no gust: the very same run as before gusts existed (the kernel's gust-free path)
    calm = simulate(drag, "hover-recovery", duration=0.2, gust=Gust())
    assert np.array_equal(calm.states, simulate(drag, "hover-recovery", duration=0.2).states)
    # the vehicle file's [wind] table and the CLI
    path = tmp_path / "gusty.toml"
    path.write_text((PRESET.parents[3] / "examples" / "paper-ehdav-drag.toml").read_text()
                    + '\n[wind]\ngust_velocity = [0.2, 0, 0]   # m/s\ngust_start = 0.1   # s\n'
                      'gust_duration = 0.2   # s\nsource = "assumption"\n')
    gusty = load_vehicle(str(path))
    assert wind_gust(gusty) == gust
    from_file = simulate(gusty, thrust=np.tile(u, (500, 1)))
    assert np.array_equal(from_file.states, runs["rk4"].states)
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--gust", "0.1,0,0", "--duration", "0.1")
    assert res.returncode == 2 and "--gust needs --gust-duration" in res.stderr
    res = cli("simulate", "paper-ehdav", "--scenario", "hover-recovery", "--gust-start", "0.1", "--duration", "0.1")
    assert res.returncode == 2 and "go with --gust" in res.stderr
    res = cli("simulate", path, "--scenario", "hover-recovery", "--gust", "0.1,0,0", "--gust-duration", "0.05",
              "--gust-start", "0.02", "--duration", "0.1", "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["provenance"]["settings"]["gust"][0]["start_s"] == 0.02
    path.write_text(PRESET.read_text() + '\n[wind]\ngust_velocity = [0.1, 0, 0]\ngust_duration = -1\nsource = "x"\n')
    res = cli("simulate", path, "--scenario", "hover-recovery", "--duration", "0.1")
    assert res.returncode == 2 and "gust duration must be >= 0 s" in res.stderr
    with pytest.raises(ParameterError, match="three finite numbers"):
        Gust(velocity=(0.1, 0.0), duration=0.1)


@pytest.mark.parametrize("slew", [1e4, 2e5])
def test_a_voltage_slew_limit_ramps_the_supply_and_the_thrust_is_its_exact_mean(slew, cli):
    """A 20 % thrust step through the voltage supply of berkeley-2018: the voltage ramps at the slew rate, then
    holds; each step applies the mean of k C V (V - V0) over it, SciPy's quad of the ramp to 1e-12."""
    from scipy.integrate import quad

    from ionocraft.model.thruster import corona_thrust, corona_voltage, electrics_arrays

    v = load_vehicle("berkeley-2018")
    u = hover_trim(v).thrust
    e = electrics_arrays(v)
    run = simulate(v, thrust=np.vstack([u, 1.2 * u]), thrust_times=[0.0, 0.01], duration=0.03, actuation="voltage",
                   actuator=ActuatorModel(voltage_slew_rate=slew))
    k, townsend, onset = e.thrust_per_current[0], e.townsend_C[0], e.onset_voltage[0]
    va, vb = corona_voltage(u[0], townsend, onset, k), corona_voltage(1.2 * u[0], townsend, onset, k)

    def volt(t):
        return va if t < 0.01 else min(va + slew * (t - 0.01), vb)

    dt = 1e-3
    want = [quad(lambda t: corona_thrust(volt(t), townsend, onset, k), i * dt, (i + 1) * dt, points=[0.01 + (vb - va)
                 / slew] if i * dt < 0.01 + (vb - va) / slew < (i + 1) * dt else None, epsabs=1e-18,
                 epsrel=1e-14)[0] / dt for i in range(30)]
    np.testing.assert_allclose(run.thrust_applied[0, :-1, 0], want, rtol=1e-12)
    assert run.thrust_applied[0, 10, 0] < 1.2 * u[0] * (1 - 1e-3)          # the ramp did slow the step
    assert run.provenance["settings"]["actuator"][0]["voltage_slew_rate_V_per_s"] == slew
    with pytest.raises(ParameterError, match="fly with --actuation voltage"):
        simulate(v, thrust=np.vstack([u, 1.2 * u]), thrust_times=[0.0, 0.01], duration=0.03,
                 actuator=ActuatorModel(voltage_slew_rate=slew))
    with pytest.raises(ParameterError, match="voltage_slew_rate must be a number of V/s > 0"):
        ActuatorModel(voltage_slew_rate=-1.0)
    res = cli("simulate", "berkeley-2018", "--scenario", "hover-recovery", "--voltage-slew-rate", str(slew),
              "--controllable-subsystem", "--duration", "0.05")
    assert res.returncode == 2 and "fly with --actuation voltage" in res.stderr
    res = cli("simulate", "berkeley-2018", "--scenario", "hover-recovery", "--voltage-slew-rate", str(slew),
              "--controllable-subsystem", "--actuation", "voltage", "--duration", "0.05", "--json")
    assert res.returncode == 0 and json.loads(res.stdout)["stop_reason"] == "completed"
