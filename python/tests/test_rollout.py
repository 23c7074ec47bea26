"""rollout(): the same numbers as `revdmp rollout`, and bad input raising.

The CLI writes each number of its CSV in the shortest form that reads back
as the same double (std::to_chars), so the CSV carries the CLI's doubles
exactly: the comparison is byte for byte against the same trajectory
written by the same writer from Python, and numerically against the CSV's
values read back, to CONTRACT_TOL (the issue's bound; equal CSVs mean equal
doubles, which is what the two give: they run the same driver)."""

import numpy as np
import pytest

import revdmp
from conftest import read_csv, run_cli

CONTRACT_TOL = 1e-12  # relative to the trajectory's largest value


@pytest.fixture(scope="module")
def model_file(tmp_path_factory, cli, angle_path):
    p = tmp_path_factory.mktemp("m") / "angle.json"
    run_cli(cli, "learn", angle_path, "-o", p)
    return str(p)


CASES = [
    (dict(), []),
    (dict(speed=0.5), ["--lambda-schedule", "0:0.5"]),
    (dict(speed="0:1,1.2:-1", duration=3.0), ["--lambda-schedule", "0:1,1.2:-1", "--duration", "3"]),
    (dict(speed=[(0, 1.0), (1.0, 0.0), (1.5, -1.0)]), ["--lambda-schedule", "0:1,1:0,1.5:-1"]),
    (dict(speed=[(0, 1.0), (1.0, 0.0), (2.0, -1.0)], speed_interpolation="linear"),
     ["--lambda-schedule", "linear:0:1,1:0,2:-1"]),
    (dict(goal=[-30.0, 5.0], start=[-40.0, 1.0]), ["--goal", "-30,5", "--start", "-40,1"]),
    (dict(integrator="rk4"), ["--integrator", "rk4"]),
    (dict(integrator="rk4", step=0.0005), ["--integrator", "rk4", "--step", "0.0005"]),
    (dict(integrator="euler"), ["--integrator", "euler"]),
    (dict(method="adams", rtol=1e-6, atol=1e-8), ["--method", "adams", "--rtol", "1e-6", "--atol", "1e-8"]),
]


@pytest.mark.parametrize("kwargs, flags", CASES)
def test_equal_to_cli(cli, tmp_path, model_file, kwargs, flags):
    dt = 0.004
    run_cli(cli, "rollout", model_file, "-o", tmp_path / "cli.csv", "--dt", dt, *flags)
    m = revdmp.load_model(model_file)
    t, Y = revdmp.rollout(m, dt, **kwargs)
    revdmp.write_trajectory_csv(str(tmp_path / "py.csv"), m.dof_names, t, Y)
    assert open(tmp_path / "py.csv").read() == open(tmp_path / "cli.csv").read()
    _, tc, Yc = read_csv(tmp_path / "cli.csv")
    assert np.abs(t - tc).max() <= CONTRACT_TOL * np.abs(tc).max()
    assert np.abs(Y - Yc).max() <= CONTRACT_TOL * np.abs(Yc).max()


def test_trajectory_details(model_file):
    m = revdmp.load_model(model_file)
    tr = revdmp.rollout_trajectory(m, 0.01, speed="0:1,1:-1", duration=2.0)
    t, Y = revdmp.rollout(m, 0.01, speed="0:1,1:-1", duration=2.0)
    np.testing.assert_array_equal(tr.Y, Y)
    assert tr.speed[0] == 1.0 and tr.speed[-1] == -1.0
    assert tr.phase.shape == t.shape and tr.state.shape[0] == t.size
    assert tr.steps > 0 and tr.integrator == "cvode-bdf"


def test_output_times(model_file):
    m = revdmp.load_model(model_file)
    t, Y = revdmp.rollout(m, 0.01, output_times=[0.0, 0.5, 1.0])
    np.testing.assert_array_equal(t, [0.0, 0.5, 1.0])


@pytest.mark.parametrize("kwargs, match", [
    (dict(dt=-0.01), "dt = .* must be > 0"),
    (dict(dt=0.0), "must be > 0"),
    (dict(dt=float("nan")), "must be > 0"),
    (dict(duration=-1.0), "duration"),
    (dict(goal=[1.0, 2.0, 3.0]), "goal has 3 values; the model has 2 DOFs"),
    (dict(goal=[1.0, float("nan")]), "goal: value 1 is not finite"),
    (dict(goal=[[1.0, 2.0]]), "goal: expected a 1-D array"),
    (dict(start="ab"), "start"),
    (dict(speed="0:1,x"), "speed schedule"),
    (dict(speed=[(1.0, 1.0)]), "start at t = 0"),
    (dict(speed=float("inf")), "not finite"),
    (dict(speed=[1, 2, 3]), "sequence of \\(time, lambda\\) pairs"),
    (dict(integrator="leapfrog"), "integrator: unknown value 'leapfrog'"),
    (dict(rtol=2.0), "rtol"),
    (dict(step=0.001), "applies to rk4 and euler only"),
    (dict(integrator="rk4", rtol=1e-6), "applies to cvode only"),
    (dict(tolerance=1e-6), "unknown integrator option 'tolerance'"),
    (dict(method="rk45"), "method: unknown value"),
    (dict(output_times=[0.0, 0.5, 0.2]), "output times"),
])
def test_bad_input_raises(model_file, kwargs, match):
    m = revdmp.load_model(model_file)
    kw = dict(dt=0.01)
    kw.update(kwargs)
    with pytest.raises(revdmp.InputError, match=match):
        revdmp.rollout(m, **kw)


def test_none_model_raises():
    with pytest.raises((revdmp.InputError, TypeError)):
        revdmp.rollout(None, 0.01)


def test_numerical_error_carries_the_cli_message(cli, tmp_path, model_file):
    # A step budget of 1 per output: CVODE's TOO_MUCH_WORK, the CLI's exit 3.
    r = run_cli(cli, "rollout", model_file, "-o", tmp_path / "x.csv", "--max-steps", 1, check=False)
    assert r.returncode == 3 and not (tmp_path / "x.csv").exists()
    msg = r.stderr.split("revdmp: numerical error: ", 1)[1].rstrip("\n")
    with pytest.raises(revdmp.NumericalError) as e:
        revdmp.rollout(revdmp.load_model(model_file), 0.001, max_steps=1)
    assert str(e.value) == msg
