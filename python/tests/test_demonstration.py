"""Demonstrations from arrays and files; every bad-input class raises InputError."""

import os

import numpy as np
import pytest

import revdmp
from conftest import cli_error, synthetic_demo


def test_arrays_round_trip():
    t = np.linspace(0, 1, 50)
    Y = np.column_stack([np.sin(t), np.cos(t), t])
    d = revdmp.Demonstration(t, Y)
    assert d.samples == 50 and d.dofs == 3 and d.dof_names == ["x", "y", "z"]
    np.testing.assert_array_equal(d.t, t)
    np.testing.assert_array_equal(d.Y, Y)
    assert d.duration == pytest.approx(1.0, abs=0)
    assert d.Yd is None


def test_conversions_non_contiguous_and_integer():
    t = np.arange(0, 200, dtype=np.int64)  # int time stamps: converted
    big = np.asfortranarray(np.random.default_rng(1).normal(size=(400, 4)).cumsum(axis=0))
    Y = big[::2, 1:3]  # strided, non-contiguous view
    assert not Y.flags["C_CONTIGUOUS"]
    d = revdmp.Demonstration(t, Y, names=["a", "b"])
    np.testing.assert_array_equal(d.Y, np.ascontiguousarray(Y))
    np.testing.assert_array_equal(d.t, t.astype(float))
    d32 = revdmp.Demonstration(t.astype(np.float32), Y.astype(np.float32))
    np.testing.assert_array_equal(d32.Y, Y.astype(np.float32).astype(float))


@pytest.mark.parametrize("make, what", [
    (lambda t, Y: (t, Y[:, 0]), "Y: expected shape (K, D)"),
    (lambda t, Y: (t[:, None], Y), "t: expected shape (K,)"),
    (lambda t, Y: (t[:-1], Y), "rows"),
    (lambda t, Y: (t, np.where(np.arange(len(t))[:, None] == 7, np.nan, Y)), "finite"),
    (lambda t, Y: (t[::-1], Y), "increasing"),
    (lambda t, Y: (t, Y.astype(complex)), "dtype complex"),
    (lambda t, Y: (t, Y.astype(object)), "dtype object"),
    (lambda t, Y: (t, Y > 0), "dtype bool"),
    (lambda t, Y: (t, "abc"), "dtype"),
    (lambda t, Y: (None, Y), "None"),
    (lambda t, Y: (t[:2], Y[:2]), "sample"),
])
def test_bad_arrays_raise(make, what):
    t = np.linspace(0, 1, 20)
    Y = np.column_stack([t, t ** 2])
    args = make(t, Y)
    with pytest.raises(revdmp.InputError, match=None) as e:
        revdmp.Demonstration(*args)
    assert what.lower() in str(e.value).lower(), str(e.value)
    assert isinstance(e.value, revdmp.Error) and isinstance(e.value, ValueError)


def test_bad_names():
    t = np.linspace(0, 1, 20)
    Y = np.column_stack([t, t])
    with pytest.raises(revdmp.InputError, match="names has 1 entries"):
        revdmp.Demonstration(t, Y, names=["a"])
    with pytest.raises(revdmp.InputError, match="not one string"):
        revdmp.Demonstration(t, Y, names="ab")


def test_load_mat_as_cli(angle_path):
    d = revdmp.load_demonstration(angle_path, index=2)
    assert d.source.endswith("Angle.mat#2") and d.dofs == 2
    assert revdmp.count_demonstrations(angle_path) == 7


def test_load_errors_carry_the_cli_message(cli, angle_path, tmp_path):
    msg = cli_error(cli, "learn", angle_path, "--index", "99", "-o", tmp_path / "m.json")
    with pytest.raises(revdmp.InputError) as e:
        revdmp.load_demonstration(angle_path, index=99)
    assert str(e.value) == msg
    with pytest.raises(revdmp.InputError, match="glitches: unknown value"):
        revdmp.load_demonstration(angle_path, glitches="fix")
    with pytest.raises(revdmp.InputError, match="rate"):
        revdmp.load_demonstration(angle_path, rate=-1)
    with pytest.raises(revdmp.InputError):
        revdmp.load_demonstration(str(tmp_path / "missing.csv"))


def test_csv_glitch_policy_matches_cli(cli, tmp_path):
    d = synthetic_demo(K=101)
    Y = d.Y.copy()
    Y[40, 1] += 5.0  # a spike
    path = tmp_path / "spike.csv"
    revdmp.write_trajectory_csv(str(path), ["x", "y"], d.t, Y)
    msg = cli_error(cli, "learn", path, "-o", tmp_path / "m.json")
    with pytest.raises(revdmp.InputError) as e:
        revdmp.load_demonstration(str(path))
    assert str(e.value) == msg
    repaired = revdmp.load_demonstration(str(path), glitches="repair")
    assert len(repaired.notes) == 1 and "sample 41 (1-based)" in repaired.notes[0]
    assert abs(repaired.Y[40, 1] - d.Y[40, 1]) < 1e-3
