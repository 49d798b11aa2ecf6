"""The compiled wrench laws (geometric, cascaded) fly as their NumPy references, inside the one kernel."""

import dataclasses

import numpy as np
import pytest

from ionocraft.control import registry
from ionocraft.control.feedback import StepFeedback
from ionocraft.control.wrench import GAIN_ROWS, WRENCH_ROWS, WrenchSchedule, make_helpers
from ionocraft.model.vehicle import load_vehicle
from ionocraft.simulation import simulate
from ionocraft.simulation.quaternion import FlipManeuver


@pytest.fixture(scope="module")
def ehdav():
    return load_vehicle("paper-ehdav")


def _reference(monkeypatch, name):
    """Fly controller `name` by its NumPy form (law 'feedback': once per step, outside the kernel)."""
    specs = tuple(dataclasses.replace(s, law="feedback") if s.name == name else s for s in registry.specs())
    monkeypatch.setattr(registry, "_SPECS", specs)


def _wrapped(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


CASES = {
    # controller, model, scenario, vehicles, duration, sensor noise std
    "geometric-quaternion-flip": ("geometric", "quaternion", "flip", 1, 0.5, None),
    "cascaded-quaternion-flip": ("cascaded", "quaternion", "flip", 1, 0.5, None),
    "cascaded-rigid_body": ("cascaded", "rigid_body", "hover-recovery", 1, 0.2, None),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_compiled_law_flies_as_its_numpy_reference(case, ehdav, monkeypatch):
    ctrl, model, scenario, n, duration, noise = CASES[case]
    kw = dict(scenario=scenario, controller=ctrl, model=model, duration=duration, n_vehicles=n,
              sensor_noise_std=noise, thrust_gain=[1.0, 0.97, 1.0, 1.02])
    compiled = simulate(ehdav, **kw)
    with monkeypatch.context() as m:
        _reference(m, ctrl)
        reference = simulate(ehdav, **kw)
    a, b = np.asarray(compiled.states), np.asarray(reference.states)
    d = a - b
    d[..., [6, 8, 10]] = _wrapped(d[..., [6, 8, 10]])
    assert np.max(np.abs(d[..., [0, 1, 2, 3, 4, 5]])) < 1e-11          # m, m/s
    # the Euler angles of a flip pass pitch 90 deg, where they are ill-conditioned: the attitude as a rotation
    if model == "quaternion":
        assert np.max(np.abs(np.asarray(compiled.attitude) - np.asarray(reference.attitude))) < 1e-10
    else:
        assert np.max(np.abs(d)) < 1e-10
    assert np.max(np.abs(np.asarray(compiled.thrust_applied) - np.asarray(reference.thrust_applied))) < 1e-12
    assert compiled.provenance["settings"][ctrl] == reference.provenance["settings"][ctrl]


def test_a_compiled_law_runs_in_kernel_calls_not_step_by_step(ehdav, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the compiled law was evaluated outside the kernel")

    monkeypatch.setattr(StepFeedback, "state_table", refuse)
    r = simulate(ehdav, scenario="hover-recovery", controller="cascaded", model="quaternion", duration=0.1)
    assert np.all(np.isfinite(np.asarray(r.states)))


def test_geometric_flies_with_the_control_at_every_stage(ehdav):
    """geometric has no memory: --hold none (the law at every RK4 stage) is a cell that runs."""
    step = simulate(ehdav, scenario="flip", controller="geometric", model="quaternion", duration=1.0)
    every = simulate(ehdav, scenario="flip", controller="geometric", model="quaternion", duration=1.0, hold="none")
    assert every.provenance["settings"]["hold"] == "none"
    for r in (step, every):
        assert np.max(np.abs(np.asarray(r.states)[0, -1, [0, 2, 4]])) < 1e-4         # back in place (m)
    # the flip's turn is flown either way, and the two differ by the sampling only
    assert np.max(np.abs(np.asarray(every.states)[0, :, [0, 2, 4]] - np.asarray(step.states)[0, :, [0, 2, 4]])) < 5e-3


def test_the_gain_rows_and_the_maneuver_rows():
    assert WRENCH_ROWS == GAIN_ROWS["wrench_inverse"][0]
    flip = FlipManeuver(start=0.01, duration=0.02)
    sched = WrenchSchedule(4, 1e-3, flip)
    table = sched.table([0.0, 0.02 + 1e-12, 0.05])
    assert table.shape == (3, 4 + 17, 1)
    assert table[0, 4, 0] == 0.0 and table[2, 4, 0] == 0.0 and table[1, 4, 0] == 1.0
    Rd, w, dw, f = flip.attitude(0.02, np.ones(1), np.ones(1))
    np.testing.assert_array_equal(table[1, 5:14, 0], Rd[0].ravel())
    assert table[1, 20, 0] == f[0]
    # the quaternion of a rotation (Shepperd) against SciPy's, on every branch of the method
    from scipy.spatial.transform import Rotation

    h = make_helpers(lambda fn: fn)
    for q in Rotation.from_euler("xyz", [[0.1, 0.2, 0.3], [3.0, 0.1, 0.0], [0.0, 3.0, 0.1], [0.1, 0.0, 3.0]]):
        w_, x, y, z = h["quaternion_of"](*q.as_matrix().ravel())
        expect = q.as_quat()                          # x, y, z, w
        sign = np.sign(expect[3] * w_) or 1.0
        np.testing.assert_allclose([x, y, z, w_], sign * expect, atol=1e-15)


def _identity(fn):
    return fn


@pytest.mark.parametrize("name", ["geometric", "cascaded"])
def test_the_kernel_law_interpreted_is_the_numpy_law(name, ehdav):
    """The law as the kernel compiles it, run by CPython, against its NumPy form: position and attitude mode."""
    from ionocraft.control.feedback import FeedbackContext
    from ionocraft.control.law import controller
    from ionocraft.model.dynamics import euler_state, quaternion_state

    spec = registry.get(name)
    make_kernel_law, kernel_gains = spec.kernel_law()
    law = make_kernel_law(_identity, _identity)
    rng = np.random.default_rng(3)
    n, m, dt = 3, 4, 1e-3
    reference = np.zeros((n, 12))
    reference[:, [0, 2, 4, 10]] = rng.normal(0.0, 0.2, (n, 4))
    flip = FlipManeuver(start=0.01, duration=0.05)
    context = FeedbackContext(vehicles=[ehdav] * n, reference=reference, dt=dt, m=m, maneuver=flip)
    rows, _ = kernel_gains(context)
    c = controller(np.zeros((n, m, 12)), np.zeros((n, m)), np.zeros((n, m)), np.ones((n, m)), reference=reference,
                   allocation_metric=np.tile(np.eye(m), (n, 1, 1)), wrench_gains=rows,
                   wrench_law=registry.wrench_laws().index(name) + 1, dt=dt)
    numpy_law = spec.feedback_factory()(context)
    schedule = WrenchSchedule(m, dt, flip)
    for step in (0, 1, 20, 21):                       # position mode, then attitude mode (inside the flip)
        paper = rng.normal(0.0, 0.3, (n, 12))
        xq = quaternion_state(paper)
        table = schedule.table([step * dt + 1e-9 * dt])
        law(c, table, 0, step, np.arange(n), np.ascontiguousarray(xq.T), n)
        expect = numpy_law.thrust(step * dt, step, xq, euler_state(xq))
        np.testing.assert_allclose(c.feed_forward.T, expect, rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("quaternion_model", [False, True], ids=["euler", "quaternion"])
def test_the_measured_state_is_step_feedbacks(quaternion_model, ehdav):
    """The compiled laws see the run's sensor noise as the NumPy controllers do (the same normals)."""
    from ionocraft.control.feedback import FeedbackContext
    from ionocraft.control.law import LAW, controller
    from ionocraft.control.wrench import make_measure
    from ionocraft.model.dynamics import quaternion_state

    n = 3
    noise = np.full((n, 12), 1e-2)
    c = controller(np.zeros((n, 4, 12)), np.zeros((n, 4)), np.zeros((n, 4)), np.ones((n, 4)), noise_std=noise, seed=5)
    measure = make_measure(_identity, _identity, LAW.sensor_noise, quaternion_model, True)
    paper = np.random.default_rng(1).normal(0.0, 0.3, (n, 12))
    x = quaternion_state(paper) if quaternion_model else paper
    xm = np.empty((13, n))
    with np.errstate(over="ignore"):
        measure(c, np.ascontiguousarray(x.T), 7, np.arange(n), n, xm)
    feedback = StepFeedback(FeedbackContext(vehicles=[ehdav] * n, reference=np.zeros((n, 12)), dt=1e-3, m=4,
                                            noise_std=noise, seed=5))
    expect, _ = feedback.measure(x.T, 7)
    np.testing.assert_allclose(xm.T, expect, rtol=1e-12, atol=1e-14)


def test_geometric_flies_the_adaptive_solver(ehdav):
    """geometric has no state of its own: the adaptive solver evaluates its compiled law at the solver's states, and
    agrees with RK4 at a fine step with the law at every stage."""
    adaptive = simulate(ehdav, scenario="hover-recovery", controller="geometric", model="rigid_body", duration=0.1,
                        method="adaptive")
    fine = simulate(ehdav, scenario="hover-recovery", controller="geometric", model="rigid_body", duration=0.1,
                    hold="none", dt=2e-5)
    assert adaptive.provenance["settings"]["hold"] == "continuous"
    np.testing.assert_allclose(np.asarray(adaptive.states)[0, -1], np.asarray(fine.states)[0, -1], atol=1e-10)
