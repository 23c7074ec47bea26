"""Example 1: learn a LASA shape, reverse it half-way, plot both paths.

    .venv/bin/python examples/python/lasa_reverse.py [FIGURE_DIR]

Needs REVDMP_DATA_DIR (the LASA files in lasa/). Writes lasa_reverse.png.
"""

import os

import numpy as np

import revdmp
import revdmp.plot
from _common import data_file, figure_dir

demo = revdmp.load_demonstration(data_file("lasa/GShape.mat"), index=0)
model = revdmp.learn(demo, model="rdmp", basis=50)
T = model.duration

# Forward for T/2, then lambda = -1 (the CLI's --lambda-schedule 0:1,T/2:-1).
half = 0.5 * T
t, Y = revdmp.rollout(model, dt=0.002, duration=T, speed=[(0.0, 1.0), (half, -1.0)])
k = np.searchsorted(t, half)
forward, backward = Y[: k + 1], Y[k:]

# Retracing: the backward path returns to the start along the forward one.
print(f"{demo}: {model}")
print(f"reversed at t = {half:.3f} s at {Y[k]}; end {Y[-1]} vs start {demo.Y[0]}")
print(f"distance of the end from the start: {np.linalg.norm(Y[-1] - demo.Y[0]):.3g} "
      f"(range {np.ptp(demo.Y, axis=0).max():.3g})")

path = os.path.join(figure_dir(), "lasa_reverse.png")
revdmp.plot.forward_backward(forward, backward, demo=demo, reversal_point=Y[k],
                             title="GShape: forward, reversed half-way", path=path)
print("wrote", path)
