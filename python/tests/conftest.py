"""Fixtures of the Python suite: the repository, the CLI built next to the
package (build/bin/revdmp, or $REVDMP_CLI), the real data ($REVDMP_DATA_DIR).
Tests that need the data skip without it; scripts/test.sh fails a run with
any skipped test."""

import os
import subprocess

import numpy as np
import pytest

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


@pytest.fixture(scope="session")
def repo():
    return REPO


@pytest.fixture(scope="session")
def cli():
    path = os.environ.get("REVDMP_CLI", os.path.join(REPO, "build", "bin", "revdmp"))
    if not os.access(path, os.X_OK):
        pytest.fail(f"the CLI {path} is not built (cmake --build build --target revdmp, or set REVDMP_CLI)")
    return path


@pytest.fixture(scope="session")
def data_dir():
    d = os.environ.get("REVDMP_DATA_DIR")
    if not d or not os.path.isdir(os.path.join(d, "lasa")):
        pytest.skip("REVDMP_DATA_DIR is not set to the data directory (lasa/, robot3d/)")
    return d


@pytest.fixture(scope="session")
def angle_path(data_dir):
    return os.path.join(data_dir, "lasa", "Angle.mat")


def run_cli(cli, *args, check=True):
    """Runs the CLI; returns the CompletedProcess (text)."""
    r = subprocess.run([cli, *map(str, args)], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(f"revdmp {' '.join(map(str, args))} exited {r.returncode}: {r.stderr}")
    return r


def cli_error(cli, *args):
    """The CLI's error message (what follows 'revdmp: error: ') of a failing command."""
    r = run_cli(cli, *args, check=False)
    assert r.returncode != 0, f"revdmp {' '.join(map(str, args))} succeeded"
    err = r.stderr[r.stderr.index("revdmp: "):].rstrip("\n")
    return err.split(": ", 2)[2]


def read_csv(path):
    with open(path) as f:
        header = f.readline().strip().split(",")
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, a[:, 0], a[:, 1:]


def synthetic_demo(K=401, T=2.0):
    """A planar minimum-jerk reach with a bump (smooth, no glitches)."""
    import revdmp

    t = np.linspace(0.0, T, K)
    s = 10 * (t / T) ** 3 - 15 * (t / T) ** 4 + 6 * (t / T) ** 5
    Y = np.column_stack([s, 0.3 * np.sin(np.pi * s)])
    return revdmp.Demonstration(t, Y, names=["x", "y"])


def synthetic_pose_demo(K=401, T=2.0):
    """The same reach with a rotation of 1 rad about a tilted axis (a
    rotation vector rx, ry, rz), for the models with an orientation."""
    import revdmp

    d = synthetic_demo(K, T)
    s = d.Y[:, 0]
    axis = np.array([0.3, 0.5, 0.81]) / np.linalg.norm([0.3, 0.5, 0.81])
    R = np.outer(0.2 + 1.0 * s, axis)
    return revdmp.Demonstration(d.t, np.column_stack([d.Y, R]), names=["x", "y", "rx", "ry", "rz"])
