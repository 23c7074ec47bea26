"""Plotting helpers (matplotlib; figures drawn with the Agg canvas, so no
display or pyplot state is needed). Each function returns a
matplotlib.figure.Figure; pass ``path`` to also write it (PNG, PDF, SVG by
extension). Two-DOF data are drawn as paths in the plane, other DOF counts
as one panel per DOF against time.
"""

from __future__ import annotations

import os
from typing import Optional, Sequence

import numpy as np

__all__ = ["demonstration_vs_rollout", "forward_backward", "speed_profile", "speeds_vs_limit", "save"]


def _figure(rows: int = 1, cols: int = 1, size=(6.0, 4.5)):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def save(fig, path: str) -> str:
    """Writes the figure (the directory is created if missing); returns path."""
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def _names(dofs: int, names: Optional[Sequence[str]]):
    return list(names) if names is not None else [f"DOF {j}" for j in range(dofs)]


def demonstration_vs_rollout(demo, t: np.ndarray, Y: np.ndarray, *, title: str = "", label: str = "rollout",
                             path: Optional[str] = None):
    """The demonstration (t, Y of a revdmp.Demonstration) against a rollout
    (t (K,), Y (K, D)): a path in the plane for D = 2, else DOF vs time."""
    Y = np.asarray(Y)
    D = Y.shape[1]
    if D == 2:
        fig, ax = _figure()
        a = ax[0, 0]
        a.plot(demo.Y[:, 0], demo.Y[:, 1], "k-", lw=2.5, alpha=0.35, label="demonstration")
        a.plot(Y[:, 0], Y[:, 1], "C0-", lw=1.2, label=label)
        a.plot(Y[0, 0], Y[0, 1], "go", ms=5, label="start")
        a.plot(Y[-1, 0], Y[-1, 1], "rs", ms=5, label="end")
        a.set_xlabel(demo.dof_names[0])
        a.set_ylabel(demo.dof_names[1])
        a.set_aspect("equal", adjustable="datalim")
        a.legend(loc="best", fontsize=8)
    else:
        fig, ax = _figure(D, 1, size=(6.0, 1.8 * D + 1))
        for j in range(D):
            a = ax[j, 0]
            a.plot(demo.t - demo.t[0], demo.Y[:, j], "k-", lw=2.5, alpha=0.35, label="demonstration")
            a.plot(t, Y[:, j], "C0-", lw=1.2, label=label)
            a.set_ylabel(demo.dof_names[j])
        ax[-1, 0].set_xlabel("t [s]")
        ax[0, 0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    if path:
        save(fig, path)
    return fig


def forward_backward(forward: np.ndarray, backward: np.ndarray, *, demo=None, reversal_point=None,
                     names: Optional[Sequence[str]] = None, title: str = "", path: Optional[str] = None):
    """Forward and backward paths ((K, 2) positions each; for D != 2 the first
    two DOFs), optionally over the demonstration and with the reversal point."""
    F, B = np.asarray(forward), np.asarray(backward)
    fig, ax = _figure()
    a = ax[0, 0]
    if demo is not None:
        a.plot(demo.Y[:, 0], demo.Y[:, 1], "k-", lw=3, alpha=0.25, label="demonstration")
        names = names or demo.dof_names
    a.plot(F[:, 0], F[:, 1], "C0-", lw=1.4, label="forward")
    a.plot(B[:, 0], B[:, 1], "C3--", lw=1.4, label="backward")
    if reversal_point is not None:
        a.plot(reversal_point[0], reversal_point[1], "k*", ms=10, label="reversal")
    nm = _names(2, names)
    a.set_xlabel(nm[0])
    a.set_ylabel(nm[1])
    a.set_aspect("equal", adjustable="datalim")
    a.legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    if path:
        save(fig, path)
    return fig


def speed_profile(t: np.ndarray, speed: np.ndarray, *, phase: Optional[np.ndarray] = None, title: str = "",
                  path: Optional[str] = None):
    """The speed lambda(t) (and the phase, if given, on a second axis)."""
    fig, ax = _figure(2 if phase is not None else 1, 1, size=(6.0, 4.5 if phase is not None else 3.0))
    a = ax[0, 0]
    a.plot(t, speed, "C2-")
    a.axhline(0.0, color="k", lw=0.5)
    a.set_ylabel("speed lambda")
    if phase is not None:
        ax[1, 0].plot(t, phase, "C1-")
        ax[1, 0].set_ylabel("phase")
    ax[-1, 0].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    if path:
        save(fig, path)
    return fig


def speeds_vs_limit(t: np.ndarray, V: np.ndarray, vmax, *, labels: Sequence[str] = (), names=None,
                    title: str = "", path: Optional[str] = None, V_other: Optional[np.ndarray] = None,
                    t_other: Optional[np.ndarray] = None):
    """|velocity| per DOF over time against its limit: V (K, D) [units/s], vmax
    (D,); optionally a second run (V_other at t_other, e.g. before tuning)."""
    V = np.asarray(V)
    vmax = np.asarray(vmax, dtype=float)
    D = V.shape[1]
    fig, ax = _figure(D, 1, size=(6.0, 1.9 * D + 1))
    lab = list(labels) + ["tuned", "base"][len(labels):]
    nm = _names(D, names)
    for j in range(D):
        a = ax[j, 0]
        if V_other is not None:
            a.plot(t_other, np.abs(V_other[:, j]), "C7-", lw=1.0, label=lab[1])
        a.plot(t, np.abs(V[:, j]), "C0-", lw=1.3, label=lab[0])
        a.axhline(vmax[j], color="C3", ls="--", lw=1.0, label="limit")
        a.set_ylabel(f"|v| {nm[j]}")
    ax[-1, 0].set_xlabel("t [s]")
    ax[0, 0].legend(loc="best", fontsize=8)
    if title:
        fig.suptitle(title)
    if path:
        save(fig, path)
    return fig
