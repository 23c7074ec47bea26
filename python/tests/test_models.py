"""learn() for every model and fit method of the CLI, option handling, and
model files both ways between the CLI and Python."""

import json
import os
import re

import numpy as np
import pytest

import revdmp
from conftest import cli_error, read_csv, run_cli, synthetic_demo, synthetic_pose_demo

CERES_QUICK = dict(fit_iterations=3)


def comparable(j):
    """A model file's JSON without the wall-clock times of its fit."""
    j.get("fit", {}).pop("time_seconds", None)
    for s in j.get("fit", {}).get("stages", []):
        s.pop("time_seconds", None)
    return j


@pytest.mark.parametrize("model, fit", [("rdmp", "ls"), ("rdmp", "lwr"), ("rdmp", "ceres-target"),
                                        ("rdmp", "ceres-trajectory"), ("dmp", "ls"), ("dmp", "lwr"),
                                        ("dmp", "ceres-target")])
def test_learn_equals_cli(cli, tmp_path, model, fit):
    demo = synthetic_demo()
    csv = tmp_path / "demo.csv"
    revdmp.write_trajectory_csv(str(csv), demo.dof_names, demo.t, demo.Y)
    opts = dict(CERES_QUICK) if fit.startswith("ceres") else {}
    flags = ["--fit-iterations", "3"] if fit.startswith("ceres") else []
    m = revdmp.learn(revdmp.load_demonstration(str(csv)), model=model, basis=20, fit=fit, **opts)
    run_cli(cli, "learn", csv, "-o", tmp_path / "cli.json", "--model", model, "--basis", 20, "--fit", fit, *flags)
    assert comparable(json.loads(m.to_json())) == comparable(json.load(open(tmp_path / "cli.json")))
    assert m.kind == model and m.dof_names == ["x", "y"] and m.duration == pytest.approx(2.0, abs=0)


def test_every_advertised_fit_method_learns():
    # models() is what a script iterates: each model learns with each fit
    # method its descriptor lists, and refuses the ones it does not list
    every = {"lwr", "ls", "ceres-target", "ceres-trajectory"}
    for d in revdmp.models():
        demo = synthetic_pose_demo(K=101) if d["name"] in ("pose", "quaternion-dmp") else synthetic_demo(K=101)
        for fit in d["fit_methods"]:
            opts = dict(fit_iterations=1) if fit.startswith("ceres") else {}
            m = revdmp.learn(demo, model=d["name"], basis=8, fit=fit, **opts)
            assert m.kind == d["name"], (d["name"], fit)
        for fit in every - set(d["fit_methods"]):
            with pytest.raises(revdmp.InputError, match=fit):
                revdmp.learn(demo, model=d["name"], basis=8, fit=fit)


def test_dmp_refuses_ceres_trajectory():
    with pytest.raises(revdmp.InputError, match="ceres-trajectory"):
        revdmp.learn(synthetic_demo(), model="dmp", fit="ceres-trajectory")


def test_options_as_cli_flags(cli, tmp_path):
    demo = synthetic_demo()
    csv = tmp_path / "demo.csv"
    revdmp.write_trajectory_csv(str(csv), demo.dof_names, demo.t, demo.Y)
    m = revdmp.learn(revdmp.load_demonstration(str(csv)), basis=30, alpha_y_times_duration=6.0, gating_m=2,
                     epsilon=0.02, forcing_terms="single", speed_scales_forcing=False, min_scale=0.2)
    run_cli(cli, "learn", csv, "-o", tmp_path / "cli.json", "--basis", 30, "--alpha-y-times-duration", 6,
            "--gating-m", 2, "--epsilon", 0.02, "--forcing-terms", "single", "--no-speed-scaling", "--min-scale", 0.2)
    assert comparable(json.loads(m.to_json())) == comparable(json.load(open(tmp_path / "cli.json")))
    assert m.options["gating_m"] == 2.0 and m.options["forcing_terms"] == "single"
    assert m.options["speed_scales_forcing"] is False and m.options["basis_count"] == 30


def test_every_registered_model_learns_and_round_trips(cli, tmp_path):
    names = [d["name"] for d in revdmp.models()]
    assert {"rdmp", "dmp", "sd"} <= set(names)
    for d in revdmp.models():
        # The models with an orientation learn from a demonstration that has one.
        demo = synthetic_pose_demo() if d["name"] in ("pose", "quaternion-dmp") else synthetic_demo()
        csv = tmp_path / "demo.csv"
        revdmp.write_trajectory_csv(str(csv), demo.dof_names, demo.t, demo.Y)
        m = revdmp.learn(revdmp.load_demonstration(str(csv)), model=d["name"])
        assert m.kind == d["name"] and set(m.options) == {o["name"] for o in d["options"]}
        m.save(str(tmp_path / "py.json"))
        run_cli(cli, "rollout", tmp_path / "py.json", "-o", tmp_path / "cli.csv", "--dt", 0.01)
        t, Y = revdmp.rollout(m, 0.01)
        revdmp.write_trajectory_csv(str(tmp_path / "py.csv"), m.dof_names, t, Y)
        assert open(tmp_path / "py.csv").read() == open(tmp_path / "cli.csv").read(), d["name"]


@pytest.mark.parametrize("kwargs, match", [
    (dict(foo=1), "model 'rdmp': unknown option 'foo' (valid: basis_count, "),
    (dict(beta_y=3.0), "model 'rdmp': unknown option 'beta_y'"),
    (dict(model="dmp", gating_m=2.0), "model 'dmp': unknown option 'gating_m'"),
    (dict(epsilon=1.5), "epsilon = 1.5"),
    (dict(basis=5, basis_count=5), "exclude each other"),
    (dict(fit_iterations=3), "applies to the Ceres methods only"),
    (dict(model="spline"), "spline"),
    (dict(fit="magic"), "fit: unknown value 'magic'"),
    (dict(gating_m="three"), "gating_m"),
    (dict(forcing_terms="three"), "forcing_terms = three: unknown value (valid: two|single)"),
    (dict(speed_scales_forcing=1.5), "speed_scales_forcing"),
    (dict(basis=-3), "basis = -3"),
    (dict(model="sd", fit="ceres-trajectory"), "ceres-trajectory"),
    (dict(basis=2.5), "basis: an int"),
    (dict(fit="ceres-target", threads=0), "num_threads"),
    (dict(gating_m=[1, 2]), "is not a bool, int, float or str"),
])
def test_bad_options_raise(kwargs, match):
    with pytest.raises(revdmp.InputError, match=re.escape(match)):
        revdmp.learn(synthetic_demo(), **kwargs)


def test_numpy_scalars_are_accepted():
    a = revdmp.learn(synthetic_demo(), basis=np.int64(20), gating_m=np.float64(2.5), speed_scales_forcing=np.bool_(True))
    b = revdmp.learn(synthetic_demo(), basis=20, gating_m=2.5, speed_scales_forcing=True)
    assert comparable(json.loads(a.to_json())) == comparable(json.loads(b.to_json()))


def test_bad_demo_argument():
    with pytest.raises(revdmp.InputError, match="expected a revdmp.Demonstration"):
        revdmp.learn(np.zeros((10, 2)))
    with pytest.raises(revdmp.InputError, match="empty list"):
        revdmp.learn([])


def test_several_demonstrations(angle_path):
    demos = [revdmp.load_demonstration(angle_path, index=i) for i in range(3)]
    m = revdmp.learn(demos)
    assert m.info["fit"]["demonstrations"] == 3
    with pytest.raises(revdmp.InputError, match="learns from one demonstration"):
        revdmp.learn(demos, model="dmp")


def test_model_files_both_ways(cli, tmp_path, angle_path):
    # CLI -> Python
    run_cli(cli, "learn", angle_path, "-o", tmp_path / "cli.json")
    m = revdmp.load_model(str(tmp_path / "cli.json"))
    assert json.loads(m.to_json()) == json.load(open(tmp_path / "cli.json"))
    # Python -> CLI: a rollout of the saved model by the CLI equals the Python rollout's CSV
    p = revdmp.learn(revdmp.load_demonstration(angle_path), model="dmp")
    p.save(str(tmp_path / "py.json"))
    run_cli(cli, "rollout", tmp_path / "py.json", "-o", tmp_path / "cli.csv", "--dt", 0.01)
    t, Y = revdmp.rollout(revdmp.load_model(str(tmp_path / "py.json")), 0.01)
    revdmp.write_trajectory_csv(str(tmp_path / "py.csv"), p.dof_names, t, Y)
    assert open(tmp_path / "py.csv").read() == open(tmp_path / "cli.csv").read()


def test_model_file_errors_carry_the_cli_message(cli, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "revdmp-model", "version": 99}')
    msg = cli_error(cli, "rollout", bad, "-o", tmp_path / "x.csv")
    with pytest.raises(revdmp.InputError) as e:
        revdmp.load_model(str(bad))
    assert str(e.value) == msg
    assert not (tmp_path / "x.csv").exists()
    with pytest.raises(revdmp.InputError):
        revdmp.load_model(str(tmp_path / "missing.json"))
    with pytest.raises(revdmp.InputError):
        synthetic_demo()  # fine
        revdmp.learn(synthetic_demo()).save(str(tmp_path / "no" / "such" / "dir.json"))


def test_fit_notes_when_it_reduced_its_integrators_error(data_dir):
    # docs/formulation.md §8.9: this fit's error is 0.012 % on its own RK4
    # rollout, 0.5 % under CVODE; the note says so, and a finer fit has none.
    demo = revdmp.load_demonstration(os.path.join(data_dir, "robot3d", "3D_viapoint_2.mat"), index=5, glitches="repair")
    note = "reduced its integrator's error"
    coarse = revdmp.learn(demo, basis=50, fit="ceres-trajectory")
    assert any(note in n for n in coarse.info["notes"]), coarse.info["notes"]
    fine = revdmp.learn(demo, basis=50, fit="ceres-trajectory", fit_max_step=0.0025)
    assert not any(note in n for n in fine.info["notes"]), fine.info["notes"]
