"""tune(): feasible limits give a model meeting them; infeasible ones raise
InfeasibleError carrying the time scale and the smallest feasible limits;
bad input raises."""

import numpy as np
import pytest

import revdmp
from conftest import synthetic_demo


def peak_speed(model, dt=1e-3):
    s = model.system()
    n = int(1.25 * model.duration / dt)
    v = np.zeros(model.dofs)
    for _ in range(n):
        s.step(dt)
        v = np.maximum(v, np.abs(s.velocity))
    return v


@pytest.fixture(scope="module")
def demo():
    return synthetic_demo(K=201)


def test_infeasible_raises_with_time_scale(demo):
    base = revdmp.learn(demo)
    vmax = 0.5 * peak_speed(base)
    with pytest.raises(revdmp.InfeasibleError) as e:
        revdmp.tune(demo, vmax, free="alpha_y")
    err = e.value
    assert isinstance(err, revdmp.Error)
    assert 0 < err.time_scale < 1
    assert err.smallest_feasible_vmax.shape == (2,)
    assert np.all(err.smallest_feasible_vmax > vmax)
    assert err.summary["status"] == "infeasible"


def test_slowed_model_meets_the_limit(demo):
    base = revdmp.learn(demo)
    vmax = 0.8 * peak_speed(base)
    model, summary = revdmp.tune(demo, vmax, free=("alpha_y", "lambda"))
    assert summary.status in ("feasible", "feasible-slowed")
    assert model.duration > base.duration
    # the dense CVODE check of TuneGains holds to verify_tolerance (1e-6); the
    # RK4 1 ms peak here is within RK4's error of it
    assert np.all(peak_speed(model) <= vmax * (1 + 1e-4))


@pytest.mark.parametrize("kwargs, match", [
    (dict(vmax=[1.0]), "vmax has 1 values"),
    (dict(vmax=[1.0, float("nan")]), "not finite"),
    (dict(vmax=[1.0, 1.0], solver="bfgs"), "solver: unknown value"),
    (dict(vmax=[1.0, 1.0], free="speed"), "speed"),
    (dict(vmax=[1.0, 1.0], wiggle=1), "unknown option 'wiggle'"),
    (dict(vmax=[1.0, 1.0], bounds={"m": (3, 1)}), "lower < upper"),
])
def test_bad_input_raises(demo, kwargs, match):
    with pytest.raises(revdmp.InputError, match=match):
        revdmp.tune(demo, **kwargs)
