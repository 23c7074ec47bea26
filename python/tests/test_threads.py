"""Several Python threads rolling out one model at once (GIL released in
the library): every thread's result equals the serial one bit for bit."""

import threading

import numpy as np

import revdmp
from conftest import synthetic_demo


def test_parallel_rollouts_of_one_model():
    m = revdmp.learn(synthetic_demo(), basis=30)
    cases = [dict(speed="0:1,1:-1", duration=2.5), dict(goal=[1.3, 0.2]), dict(integrator="rk4", speed=0.7),
             dict(speed=[(0, 1.0), (0.5, 0.0), (1.0, -1.0)], speed_interpolation="linear")]
    serial = [revdmp.rollout(m, 0.001, **c) for c in cases]
    results = {}
    errors = []

    def work(i):
        try:
            for r in range(3):
                results[(i, r)] = revdmp.rollout(m, 0.001, **cases[i % len(cases)])
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors
    for (i, r), (t, Y) in results.items():
        np.testing.assert_array_equal(Y, serial[i % len(cases)][1])
        np.testing.assert_array_equal(t, serial[i % len(cases)][0])


def test_parallel_systems_and_learning():
    demo = synthetic_demo()
    ref = revdmp.learn(demo).system().run(500, 0.002)
    out = [None] * 4

    def work(i):
        out[i] = revdmp.learn(demo).system().run(500, 0.002)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    [th.start() for th in threads]
    [th.join() for th in threads]
    for o in out:
        np.testing.assert_array_equal(o, ref)


def main_thread_runs_during(call):
    """Runs call() on a worker thread while this thread spins; returns how
    many spins fell in the middle half of the call. A call that holds the GIL
    lets no Python run elsewhere except at its ends (its argument handling,
    at most one switch interval of 5 ms each): 0 spins in the middle half of
    a call longer than 30 ms (the calls below take 0.1 to 0.2 s of CPU). One that releases it lets this thread
    spin throughout."""
    import time

    span, errors = {}, []

    def work():
        span["t0"] = time.perf_counter()
        try:
            call()
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)
        span["t1"] = time.perf_counter()

    stamps = []
    th = threading.Thread(target=work)
    th.start()
    while th.is_alive():
        stamps.append(time.perf_counter())
    th.join()
    assert not errors, errors
    t0, t1 = span["t0"], span["t1"]
    assert t1 - t0 > 0.03, f"the call took {t1 - t0:.3f} s: too short to tell"
    lo, hi = t0 + 0.25 * (t1 - t0), t1 - 0.25 * (t1 - t0)
    return sum(1 for s in stamps if lo < s < hi)


def test_the_gil_is_released(repo, tmp_path):
    import os

    demo = synthetic_demo()
    m = revdmp.learn(demo, basis=30)
    exp = ('[experiment]\nkind = "accuracy"\nmodels = ["dmp", "dmp_pair", "rdmp_single", "rdmp_two", "sd"]\n'
           'trajectories = 0\n'
           f'[data]\npaths = ["{os.path.join(repo, "data")}"]\n')
    (tmp_path / "exp.toml").write_text(exp)
    (tmp_path / "grid.toml").write_text(exp + '[sweep]\n"rdmp.basis_count" = [10, 20, 30, 40]\n')
    calls = {
        "rollout": lambda: revdmp.rollout(m, 0.01, duration=2.0, integrator="rk4", step=5e-6),
        "System.run": lambda: m.system().run(400_000, 5e-6),
        "learn (Ceres fit)": lambda: revdmp.learn(demo, basis=30, fit="ceres-trajectory", fit_iterations=30, threads=1),
        "tune": lambda: revdmp.tune(demo, [10.0, 10.0], free="alpha_y"),
        "experiment": lambda: revdmp.run_experiment(str(tmp_path / "exp.toml"), out=str(tmp_path / "e"), jobs=1),
        "sweep": lambda: revdmp.run_sweep(str(tmp_path / "grid.toml"), out=str(tmp_path / "s"), jobs=1),
    }
    for name, call in calls.items():
        assert main_thread_runs_during(call) > 0, f"{name} held the GIL"


def test_the_gil_detector_sees_a_held_gil():
    # the control: sorting floats is one C call that never drops the GIL
    values = list(np.random.default_rng(3).random(200_000))
    assert main_thread_runs_during(lambda: sorted(values)) == 0
