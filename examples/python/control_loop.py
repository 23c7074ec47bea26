"""Example 2: a control loop with the stepping system: run, slow down, halt,
reverse, resume forward with a new goal set mid-run.

    .venv/bin/python examples/python/control_loop.py [FIGURE_DIR]

Learns from a demonstration made here from arrays (no data files needed).
Writes control_loop.png (path and speed profile).
"""

import os

import numpy as np

import revdmp
import revdmp.plot
from _common import figure_dir

# A demonstration from arrays: a planar reaching motion with a bump, 2 s at 500 Hz.
t = np.linspace(0.0, 2.0, 1001)
s = 10 * (t / 2) ** 3 - 15 * (t / 2) ** 4 + 6 * (t / 2) ** 5  # minimum-jerk 0 -> 1
Y = np.column_stack([s, 0.3 * np.sin(np.pi * s)])
demo = revdmp.Demonstration(t, Y, names=["x", "y"])
model = revdmp.learn(demo)

dt = 0.002  # a 500 Hz loop
sys_ = model.system(integrator="rk4")
new_goal = np.array([1.2, 0.25])


def speed_at(time: float) -> float:
    """The operator's command: forward, slow down, halt, back, forward again."""
    if time < 0.6:
        return 1.0
    if time < 1.0:
        return 1.0 - (time - 0.6) / 0.4  # slow down to a halt
    if time < 1.4:
        return 0.0  # halted
    if time < 2.0:
        return -1.0  # reverse
    return 1.0  # resume


times, positions, speeds, phases = [], [], [], []
goal_switched = False
while sys_.time < 5.5:
    sys_.speed = speed_at(sys_.time)
    if not goal_switched and sys_.time >= 2.6:
        sys_.goal = new_goal  # a new target while moving
        goal_switched = True
    sys_.step(dt)
    times.append(sys_.time)
    positions.append(np.array(sys_.position))  # copy: the array is refreshed in place
    speeds.append(sys_.speed)
    phases.append(sys_.phase)

P = np.array(positions)
halt = (np.array(times) > 1.0) & (np.array(times) < 1.4)
print(f"{model}")
print(f"drift while halted: {np.abs(np.diff(P[halt], axis=0)).max():.3g}")
print(f"end {P[-1]} vs new goal {new_goal}: error {np.linalg.norm(P[-1] - new_goal):.3g}")

d = figure_dir()
fig = revdmp.plot.demonstration_vs_rollout(demo, np.array(times), P, label="control loop",
                                           title="slow, halt, reverse, resume with a new goal")
a = fig.axes[0]
a.plot(*new_goal, "m^", ms=8, label="new goal")
a.legend(loc="best", fontsize=8)
revdmp.plot.save(fig, os.path.join(d, "control_loop.png"))
revdmp.plot.speed_profile(np.array(times), np.array(speeds), phase=np.array(phases),
                          title="speed command and phase", path=os.path.join(d, "control_loop_speed.png"))
print("wrote", os.path.join(d, "control_loop.png"), "and control_loop_speed.png")
