"""Experiments and sweeps from Python: the same files as the CLI's, loaded
into pandas / numpy."""

import os

import numpy as np

import revdmp
from conftest import run_cli


def write_config(path, repo, sweep=False):
    text = ('[experiment]\nkind = "accuracy"\nmodels = ["rdmp_two", "sd"]\ntrajectories = 1\n'
            f'[data]\npaths = ["{os.path.join(repo, "data", "pick_place.csv")}"]\n')
    if sweep:
        text += '[sweep]\n"rdmp.basis_count" = [10, 20]\n"rdmp.gating_m" = [2.0, 3.0]\n'
    path.write_text(text)
    return str(path)


def test_experiment_equals_cli(cli, repo, tmp_path):
    cfg = write_config(tmp_path / "acc.toml", repo)
    res = revdmp.run_experiment(cfg, out=str(tmp_path / "py"), jobs=2)
    run_cli(cli, "experiment", cfg, "--out", tmp_path / "cli", "--jobs", 2)
    for f in ("metrics/summary.csv", "metrics/accuracy.csv", "config.toml", "notes.txt"):
        assert open(tmp_path / "py" / f).read() == open(tmp_path / "cli" / f).read(), f
    assert set(res.metrics) == {"accuracy"}
    s = res.summary
    assert "model" in s.columns and set(s["model"]) >= {"rdmp_two", "sd"}
    arr = res.arrays("accuracy")
    numeric = [k for k, v in arr.items() if v.dtype == float]
    assert numeric and all(np.isfinite(arr[k]).any() for k in numeric)
    assert res.trajectories and res.config["experiment"]["kind"] == "accuracy"
    assert res.provenance["seed"] is not None or "seed" in res.provenance


def test_sweep_equals_cli(cli, repo, tmp_path):
    cfg = write_config(tmp_path / "grid.toml", repo, sweep=True)
    res = revdmp.run_sweep(cfg, out=str(tmp_path / "py"), jobs=2)
    run_cli(cli, "sweep", cfg, "--out", tmp_path / "cli", "--jobs", 2)
    assert open(tmp_path / "py" / "sweep.csv").read() == open(tmp_path / "cli" / "sweep.csv").read()
    assert len(res.points) == 4 and len(res.sweep) > 0
    assert {"rdmp.basis_count", "rdmp.gating_m"} <= set(res.sweep.columns)


def test_bad_config_raises(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[experiment]\nkind = "nope"\n')
    import pytest

    with pytest.raises(revdmp.InputError):
        revdmp.run_experiment(str(bad), out=str(tmp_path / "o"))
    assert not (tmp_path / "o").exists()
    with pytest.raises(revdmp.InputError, match="jobs"):
        revdmp.run_experiment(str(bad), jobs=0)
    with pytest.raises(FileNotFoundError):
        revdmp.load_results(str(tmp_path / "none"))
