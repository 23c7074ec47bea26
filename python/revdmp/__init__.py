"""revdmp: reversible Dynamic Movement Primitives from Python.

The compiled module ``revdmp._revdmp`` binds the C++ library (learning,
rollouts, the stepping system, tuning, experiments); this package re-exports
it and adds results loading (``revdmp.results``: numpy / pandas), the
statistics of the project's tables (``revdmp.stats``) and plotting
(``revdmp.plot``).
Units: time [s], positions in the demonstration's units, speed lambda
dimensionless (1 = demonstrated timing, < 0 backwards, 0 halted).
See docs/python.md.
"""

from __future__ import annotations

from typing import Optional, Sequence, Tuple, Union

import numpy as np

from . import _revdmp
from ._revdmp import (  # noqa: F401  (re-exported)
    Demonstration,
    Error,
    InputError,
    Model,
    NumericalError,
    System,
    Trajectory,
    count_demonstrations,
    load_demonstration,
    load_model,
    model_from_json,
    retain_freed_memory,
    write_trajectory_csv,
)
from .results import Results, load_results  # noqa: F401
from . import plot, results, stats  # noqa: F401,E402  (revdmp.plot / .results / .stats after `import revdmp`)

__all__ = [
    "Demonstration", "Model", "System", "Trajectory", "Results",
    "Error", "InputError", "NumericalError", "InfeasibleError",
    "load_demonstration", "count_demonstrations", "learn", "learn_options", "models", "fit_options", "load_model", "model_from_json",
    "rollout", "rollout_trajectory", "evaluate", "tune", "TuneSummary",
    "run_experiment", "run_sweep", "merge_sweeps", "load_results", "retain_freed_memory", "write_trajectory_csv",
]


class InfeasibleError(Error):
    """The limits of :func:`tune` cannot be met at the demonstrated timing.

    Attributes
    ----------
    time_scale : float
        The speed lambda* (< 1) found feasible (0 if not computed): the motion
        slowed by 1/lambda* meets the limits.
    smallest_feasible_vmax : numpy.ndarray (D,)
        The smallest velocity limits [units/s] found feasible at the
        demonstrated timing (empty if not computed).
    summary : dict
        The full tuning summary (as ``revdmp tune --summary`` writes it).
    """

    def __init__(self, message: str, time_scale: float, smallest_feasible_vmax: np.ndarray, summary: dict):
        super().__init__(message)
        self.time_scale = time_scale
        self.smallest_feasible_vmax = smallest_feasible_vmax
        self.summary = summary


SpeedLike = Union[float, str, Sequence[Tuple[float, float]]]


def learn(demo, model: str = "rdmp", basis: Optional[int] = None, fit: str = "ls", **options) -> Model:
    """Learns a model from a demonstration, as ``revdmp learn`` does (through
    the model registry: the same descriptors, checks and messages).

    Parameters
    ----------
    demo : Demonstration or list of Demonstration
        One demonstration, or several of one skill for a model that learns
        from several (rdmp: one model for all of them).
    model : a registered model: "rdmp" (reversible DMP), "dmp" (classic DMP),
        "sd" (Sidiropoulos & Doulgeri); :func:`models` lists them
    basis : number of basis functions (the option basis_count; None: the
        model's default, 15 per second of demonstration, 10..100)
    fit : "ls", "lwr", "ceres-target" or "ceres-trajectory" (the model's
        fit_methods)
    **options
        The model's options by their descriptor names (the CLI's flags
        without the dashes, e.g. ``alpha_y_times_duration=6``,
        ``speed_scales_forcing=False``, ``gating_m=2``; units and bounds in
        :func:`models`), and for the Ceres methods the fit options
        ``fit_iterations``, ``fit_free``, ... (:func:`fit_options`). An
        unknown option, an option of another model, a value outside its
        bounds or a Ceres option with ls / lwr raises InputError.

    The GIL is released while learning.
    """
    return _revdmp._learn(demo, model=model, basis=basis, fit=fit, **options)


def models() -> list:
    """The registered models' descriptors: name, label, description,
    reversible, multi_demo, fit_methods, and options (name, type, default,
    bounds, choices, help with units) -- what ``revdmp models --json`` prints."""
    return _revdmp._models()


def fit_options() -> list:
    """The Ceres fit options :func:`learn` accepts with fit="ceres-target" or
    "ceres-trajectory" (``revdmp learn``'s --fit-* flags and --threads)."""
    return _revdmp._fit_options()


def learn_options() -> dict:
    """{model name: [its option names]} plus "fit": the Ceres fit options."""
    out = {d["name"]: [o["name"] for o in d["options"]] for d in models()}
    out["fit"] = fit_options()
    return out


def rollout(model: Model, dt: float, duration: Optional[float] = None, goal=None, start=None,
            speed: SpeedLike = 1.0, integrator: str = "cvode", *, speed_interpolation: str = "step",
            output_times=None, **integrator_options) -> Tuple[np.ndarray, np.ndarray]:
    """Executes a model: the same numbers as ``revdmp rollout``.

    Parameters
    ----------
    model : Model
    dt : output spacing [s] (> 0), also the rk4/euler step unless ``step`` is given
    duration : length [s]; None: until the phase ends after the last speed switch
    goal, start : (D,) new goal / start (default: the demonstrated ones)
    speed : a number lambda, a schedule string as the CLI's ``--lambda-schedule``
        ("0:1,3:-1": forward for 3 s, then back; "linear:0:1,1:0,2:-1" piecewise
        linear), or a sequence of (time [s], lambda) knots from time 0
    integrator : "cvode" (adaptive, BDF), "rk4" or "euler"
    speed_interpolation : "step" or "linear", for a sequence of knots
    output_times : explicit output times [s] (increasing, >= 0) instead of dt/duration
    **integrator_options : cvode: method ("bdf"/"adams"), rtol, atol, max_step,
        max_steps; rk4/euler: step [s]

    Returns
    -------
    t : (K,) times [s];  Y : (K, D) positions.

    The GIL is released; threads may roll out one model at once.
    """
    return _revdmp._rollout(model, dt, duration, goal, start, speed, speed_interpolation, output_times,
                            integrator, **integrator_options)


def rollout_trajectory(model: Model, dt: float, duration: Optional[float] = None, goal=None, start=None,
                       speed: SpeedLike = 1.0, integrator: str = "cvode", *, speed_interpolation: str = "step",
                       output_times=None, **integrator_options) -> Trajectory:
    """As :func:`rollout`, returning a :class:`Trajectory` with phase, speed,
    full states and integrator counters besides t and Y."""
    return _revdmp._rollout_trajectory(model, dt, duration, goal, start, speed, speed_interpolation, output_times,
                                       integrator, **integrator_options)


def evaluate(model: Model, demo: Demonstration, speed: float = 1.0, integrator: str = "cvode",
             **integrator_options) -> dict:
    """Reproduction errors of a model against a demonstration, as
    ``revdmp evaluate`` (the rollout at the demonstration's time stamps from
    its start to its goal, at constant speed > 0).

    Returns {"dofs": [{name, range, rmse, max, end, rmse_pct, max_pct,
    end_pct}] (units of each DOF and % of its range), "orientation": None, or
    for a pose model {name, rmse_deg, max_deg, end_deg}: the angle of
    q_demo^-1 q per sample [deg]}. Orientation columns of the demonstration
    are made continuous first (rotation-vector flips at pi, quaternion signs).
    """
    return _revdmp._evaluate(model, demo, speed, integrator, **integrator_options)


def _system(self: Model, goal=None, start=None, integrator: str = "rk4", t0: float = 0.0, **integrator_options) -> System:
    """A stepping system of this model for control loops.

    goal, start : (D,) (default: the demonstrated ones)
    integrator : "rk4" (default), "euler" or "cvode" (restarted when speed or goal change)
    Returns a :class:`System` at the initial state (at rest at start).
    """
    return System(self, goal=goal, start=start, integrator=integrator, t0=t0, **integrator_options)


Model.system = _system


class TuneSummary(dict):
    """The summary of :func:`tune` (a dict as ``revdmp tune --summary`` writes
    it), with ``.status``, ``.message`` and ``.report`` (the CLI's text)."""

    status: str
    message: str
    report: str


def tune(demo: Demonstration, vmax, amax=None, solver: str = "ipopt",
         free: Union[str, Sequence[str]] = ("alpha_z", "m", "alpha_y"), *, goals=None, bounds: Optional[dict] = None,
         reverse: bool = True, allow_slowdown: bool = False, ipopt_options: Optional[dict] = None,
         **options) -> Tuple[Model, TuneSummary]:
    """Tunes the reversible DMP's gains under velocity (and acceleration) limits
    (``revdmp tune``).

    Parameters
    ----------
    demo : Demonstration
    vmax : (D,) velocity limits [units/s]
    amax : (D,) acceleration limits [units/s^2] or None
    solver : "ipopt", "nlopt-slsqp", "nlopt-mma" or "nlopt-cobyla"
    free : the free gains, any of "alpha_z", "m", "alpha_y", "epsilon", "lambda"
    goals : (G, D) new goals whose runs must respect the limits too
    bounds : {gain: (lower, upper)} in the gains' units
    reverse : constrain the reversal (forward for T, then lambda = -1)
    allow_slowdown : if infeasible at the demonstrated timing, return the slowed model
    ipopt_options : {name: value} passed to Ipopt
    **options : tail, margin, max_step, reverse_weight, smoothness_weight,
        duration_weight, screen, peak_window, verify_dt, max_refinements, max_iter,
        print_level, derivative_test, max_evals; base model: basis, ridge,
        alpha_z, alpha_y, epsilon, gating_m, gating_support, forcing_terms

    Returns (model, summary). Raises InfeasibleError (with the time scale and
    the smallest feasible limits) when the limits cannot be met at the
    demonstrated timing and allow_slowdown is False, NumericalError when the
    optimiser fails. The GIL is released while tuning.
    """
    if isinstance(free, str):
        free_list = free
    else:
        free_list = ",".join(free)
    r = _revdmp._tune(demo, vmax, amax, solver, free_list, goals, bounds, reverse, allow_slowdown, ipopt_options,
                      **options)
    summary = TuneSummary(r["summary"])
    summary.status = r["status"]
    summary.message = r["message"]
    summary.report = r["report"]
    if r["model"] is not None:
        return r["model"], summary
    if r["status"] == "infeasible":
        raise InfeasibleError(r["message"], r["suggested_time_scale"], r["smallest_feasible_vmax"], summary)
    raise NumericalError("tune: " + r["status"] + ": " + r["message"])


def run_experiment(config: str, out: Optional[str] = None, jobs: Optional[int] = None, data=None) -> Results:
    """Runs an experiment config (``revdmp experiment``) and loads its results.

    config : path of a TOML config without [sweep]
    out : results directory (default results/<experiment.name>, relative to the working directory)
    jobs : threads (default: all cores)
    data : files or directories replacing the config's data.paths
    Returns the loaded :class:`Results`. The GIL is released while it runs.
    """
    d = _revdmp._run_experiment(config, out or "", jobs, data)
    return load_results(d)


def run_sweep(config: str, out: Optional[str] = None, jobs: Optional[int] = None, resume: bool = False,
              shard: str = "0/1", data=None) -> Results:
    """Runs (or resumes) a config's [sweep] grid (``revdmp sweep``); returns the
    loaded :class:`Results` (``.sweep`` holds sweep.csv once every point is done)."""
    d = _revdmp._run_sweep(config, out or "", jobs, resume, shard, data)
    return load_results(d)


def merge_sweeps(dirs: Sequence[str], out: str) -> Results:
    """Merges sweep shard directories of one config (``revdmp sweep merge``)."""
    return load_results(_revdmp._merge_sweeps(list(dirs), out))
