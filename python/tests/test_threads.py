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
