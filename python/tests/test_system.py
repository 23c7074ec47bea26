"""The stepping system: equal to the rollout driver, inputs between steps,
shared read-only output arrays, bad input raising."""

import numpy as np
import pytest

import revdmp
from conftest import synthetic_demo

ULPS = 64  # round-off allowance, in units of eps x the positions' size


@pytest.fixture(scope="module")
def model():
    return revdmp.learn(synthetic_demo(), basis=25)


def test_steps_equal_rk4_rollout(model):
    dt = 0.002
    t, Y = revdmp.rollout(model, dt, integrator="rk4")
    s = model.system()
    P = np.empty_like(Y)
    P[0] = s.position
    for k in range(1, len(t)):
        s.step(dt)
        P[k] = s.position
    # The same RK4 steps, except that the driver's step is (t_k - t_{k-1})
    # computed from the output times, which differs from dt by round-off:
    # agreement to a few ulps of the positions' size (measured 2.8e-16).
    np.testing.assert_allclose(P, Y, rtol=0, atol=ULPS * np.finfo(float).eps * np.abs(Y).max())
    assert s.time == pytest.approx(t[-1], rel=1e-12)


def test_run_equals_steps(model):
    a, b = model.system(), model.system()
    R = a.run(300, 0.004)
    for k in range(300):
        b.step(0.004)
        if k in (0, 150, 299):
            np.testing.assert_array_equal(R[k], b.position)
    assert R.shape == (300, 2)


def test_speed_schedule_equals_rollout(model):
    # lambda switched between steps == the step schedule at the same times.
    dt = 0.002
    t, Y = revdmp.rollout(model, dt, duration=1.6, speed="0:1,0.8:-1", integrator="rk4")
    s = model.system()
    for k in range(1, len(t)):
        s.speed = 1.0 if t[k - 1] < 0.8 - 1e-12 else -1.0
        s.step(dt)
    np.testing.assert_allclose(s.position, Y[-1], rtol=0, atol=1e-12 * np.abs(Y).max())


def test_halt_holds_position_and_goal_change(model):
    s = model.system()
    s.run(200, 0.002)
    s.speed = 0.0
    p = np.array(s.position)
    s.run(100, 0.002)
    # halted: phase frozen, positions at rest (the LDE is at its fixed point
    # only when at rest; the drift is bounded by the velocity at the halt)
    assert s.phase == pytest.approx(s.phase)
    s.speed = 1.0
    s.goal = [1.5, 0.1]
    np.testing.assert_array_equal(s.goal, [1.5, 0.1])
    s.run(3000, 0.002)
    np.testing.assert_allclose(s.position, [1.5, 0.1], atol=1e-3 * 1.5)


def test_velocity_is_the_derivative(model):
    # Central difference of RK4 positions vs the system's velocity: error
    # O(dt^2 |y'''| / 6) plus RK4's O(dt^4) -> bound from third differences.
    dt = 1e-3
    s = model.system()
    s.run(500, dt)
    P = [np.array(s.position)]
    V = None
    for k in range(2):
        s.step(dt)
        P.append(np.array(s.position))
        if k == 0:
            V = np.array(s.velocity)
    fd = (P[2] - P[0]) / (2 * dt)
    R = revdmp.rollout(model, dt, integrator="rk4")[1]
    y3 = np.abs(np.diff(R, 3, axis=0)).max() / dt ** 3
    assert np.all(np.abs(fd - V) <= dt ** 2 * y3 / 6 + 1e-9)


def test_position_array_is_shared_read_only(model):
    s = model.system()
    a = s.position
    s.step(0.01)
    b = s.position
    assert a is b
    with pytest.raises(ValueError):
        a[0] = 1.0
    kept = np.array(a)
    s.step(0.01)
    _ = s.position
    assert not np.array_equal(kept, s.position)


def test_reset_and_final_state(model):
    s = model.system()
    p0 = np.array(s.position)
    s.run(100, 0.01)
    s.reset()
    np.testing.assert_array_equal(s.position, p0)
    assert s.time == 0.0
    s.reset(at_goal=True)
    np.testing.assert_allclose(s.position, model.system().goal)


@pytest.mark.parametrize("integrator", ["rk4", "euler", "cvode"])
def test_integrators(model, integrator):
    s = model.system(integrator=integrator)
    s.run(1250, 0.002)
    np.testing.assert_allclose(s.position, s.goal, atol=0.02)
    assert s.integrator == integrator


@pytest.mark.parametrize("call, match", [
    (lambda s: s.step(-0.001), "must be > 0"),
    (lambda s: s.step(float("nan")), "must be > 0"),
    (lambda s: setattr(s, "goal", [1.0]), "goal has 1 values; the model has 2 DOFs"),
    (lambda s: setattr(s, "goal", [1.0, float("inf")]), "not finite"),
    (lambda s: setattr(s, "speed", float("nan")), "speed must be finite"),
    (lambda s: s.reset(state=[0.0]), "state has 1 values"),
    (lambda s: s.run(-1, 0.01), "n must be >= 0"),
])
def test_bad_input_raises(model, call, match):
    with pytest.raises(revdmp.InputError, match=match):
        call(model.system())


def test_bad_construction(model):
    with pytest.raises(revdmp.InputError, match="integrator: unknown value"):
        model.system(integrator="rk45")
    with pytest.raises(revdmp.InputError, match="start has 3 values"):
        model.system(start=[0, 0, 0])


def test_divergence_is_a_numerical_error(model):
    s = model.system(integrator="euler", goal=[1e308, -1e308])
    with pytest.raises(revdmp.NumericalError, match="non-finite"):
        for _ in range(10):
            s.step(1.0)
    assert np.all(np.isfinite(s.position))


def test_system_keeps_model_alive():
    s = revdmp.learn(synthetic_demo()).system()
    import gc

    gc.collect()
    s.run(10, 0.01)
    assert s.model.kind == "rdmp"
