"""Example 3: tune the reversible DMP under a velocity limit and plot the
speeds against it.

    .venv/bin/python examples/python/tune_velocity_limit.py [FIGURE_DIR]

Needs REVDMP_DATA_DIR. The limit is 85 % of the default model's peak speed
per DOF. With the gains alone it cannot be met at the demonstrated timing:
revdmp.InfeasibleError says so, with the time scale that would meet it and
the smallest limits met at the demonstrated timing. With the time scale
lambda free as well, the tuned model is slowed just enough.
Writes tune_velocity_limit.png.
"""

import os

import numpy as np

import revdmp
import revdmp.plot
from _common import data_file, figure_dir


def speeds(model, dt=0.001):
    """|velocity| along a forward run: the stepping system's velocity."""
    s = model.system(integrator="rk4")
    n = int(round(1.25 * model.duration / dt))
    t, V = np.empty(n), np.empty((n, model.dofs))
    for k in range(n):
        s.step(dt)
        t[k] = s.time
        V[k] = s.velocity
    return t, V


demo = revdmp.load_demonstration(data_file("lasa/Angle.mat"))
base = revdmp.learn(demo)
t0, V0 = speeds(base)
vmax = 0.85 * np.abs(V0).max(axis=0)

try:
    revdmp.tune(demo, vmax, free=("alpha_z", "m", "alpha_y"))
except revdmp.InfeasibleError as e:
    print(f"gains only: infeasible; time scale {e.time_scale:.4g}, smallest feasible limit {e.smallest_feasible_vmax}")

tuned, summary = revdmp.tune(demo, vmax, solver="ipopt", free=("alpha_z", "m", "alpha_y", "lambda"))
t1, V1 = speeds(tuned)
print(summary.report)
print(f"limit {vmax}; peak speed before {np.abs(V0).max(axis=0)}, after {np.abs(V1).max(axis=0)}; "
      f"duration {base.duration:.4g} -> {tuned.duration:.4g} s")

path = os.path.join(figure_dir(), "tune_velocity_limit.png")
revdmp.plot.speeds_vs_limit(t1, V1, vmax, V_other=V0, t_other=t0, names=demo.dof_names,
                            title="Angle: speeds under an 85 % velocity limit", path=path)
print("wrote", path)
