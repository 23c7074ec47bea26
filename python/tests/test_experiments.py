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


def test_analysis_tables_from_the_package(repo, tmp_path, data_dir):
    """analysis/make_tables.py loads results and takes its statistics through
    the package; its accuracy table equals the same statistics computed here
    with pandas and numpy from the loaded DataFrame."""
    import subprocess
    import sys

    import pandas as pd

    cfg = tmp_path / "acc.toml"
    cfg.write_text('[experiment]\nkind = "accuracy"\nmodels = ["rdmp_two", "sd"]\ntrajectories = 0\n'
                   f'[data]\npaths = ["{os.path.join(data_dir, "lasa")}"]\nfiles = ["Angle"]\n')
    res = revdmp.run_experiment(str(cfg), out=str(tmp_path / "res" / "accuracy"), jobs=2)
    out = tmp_path / "tables"
    r = subprocess.run([sys.executable, os.path.join(repo, "analysis", "make_tables.py"), str(tmp_path / "res"),
                        str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    sys.path.insert(0, os.path.join(repo, "analysis"))
    try:
        from common import fmt, label
    finally:
        sys.path.pop(0)
    worst = res.metrics["accuracy"].groupby(["demo", "model", "direction"])[["rmse_pct", "max_pct", "end_pct"]].max()
    lines = (out / "tab_accuracy.md").read_text().splitlines()
    header = [c.strip() for c in lines[2].strip("|").split("|")]
    assert header[2:4] == ["LASA (7) median", "p90"], header
    table = {tuple(c.strip() for c in ln.strip("|").split("|")[:2]): [c.strip() for c in ln.strip("|").split("|")]
             for ln in lines[4:]}
    assert len(table) == 4
    for (model, direction), g in worst.groupby(level=["model", "direction"]):
        cells = table[(label(model), direction)]
        rmse = g["rmse_pct"].to_numpy()
        assert len(rmse) == 7
        assert cells[2] == fmt(float(pd.Series(rmse).median()))
        assert cells[3] == fmt(float(np.quantile(rmse, 0.9, method="inverted_cdf")))
        assert cells[4] == fmt(float(g["max_pct"].median())) and cells[5] == fmt(float(g["end_pct"].median()))


def test_analysis_profile_table(repo, tmp_path, data_dir):
    """analysis/make_tables.py's profile table (tab_profile) and macros: the
    median [min, max] time saved per limit set equals the same statistics
    computed here with pandas from the loaded metrics."""
    import subprocess
    import sys

    cfg = tmp_path / "profile.toml"
    cfg.write_text('[experiment]\nkind = "profile"\nmodels = ["rdmp_two"]\n'
                   f'[data]\npaths = ["{os.path.join(data_dir, "lasa")}"]\nfiles = ["Angle"]\n'
                   '[profile]\nlevels = [0.7]\nintervals = 200\ncvode_check = false\n')
    res = revdmp.run_experiment(str(cfg), out=str(tmp_path / "res" / "profile"), jobs=2)
    out = tmp_path / "tables"
    r = subprocess.run([sys.executable, os.path.join(repo, "analysis", "make_tables.py"), str(tmp_path / "res"),
                        str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    df = res.metrics["profile"]
    rows = {tuple(c.strip() for c in ln.strip("|").split("|")[:3]): [c.strip() for c in ln.strip("|").split("|")]
            for ln in (out / "tab_profile.md").read_text().splitlines()[4:]}
    assert set(rows) == {("LASA", "velocity", "70 %"), ("LASA", "velocity+acceleration", "70 %")}
    for limits in ("velocity", "velocity+acceleration"):
        cells = rows[("LASA", limits, "70 %")]
        assert cells[3] == "7"
        for col, direction, capped in ((4, "forward", False), (5, "backward", False), (6, "forward", True)):
            sel = df[(df["limits"] == limits) & (df["direction"] == direction) &
                     (np.isinf(df["max_speed"]) != capped)]["saved_pct"]
            assert len(sel) == 7
            assert cells[col] == "%.1f [%.1f, %.1f]" % (sel.median(), sel.min(), sel.max()), (limits, col)
    assert "\\newcommand{\\fProfDemosLasa}{7}" in (out / "findings.tex").read_text()
