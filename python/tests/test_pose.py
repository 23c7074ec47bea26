"""The pose models from Python: learn(demo, model="pose"), rollout to a new
goal pose, model files both ways, evaluate() with the orientation error in
degrees (the CLI's numbers), on the synthetic pose files of data/ and on a
real UR log."""

import os
import re

import numpy as np
import pytest

import revdmp
from conftest import REPO, run_cli

# The bounds (tests/test_orientation.cpp).
ORIENT_RMSE_DEG = 0.5
ORIENT_MAX_DEG = 2.0
CROSSING_PI = os.path.join(REPO, "data", "pose_crossing_pi.csv")
RETURN = os.path.join(REPO, "data", "pose_return.csv")


def quat(r):
    """Unit quaternions (w, x, y, z) of rotation vectors r (..., 3)."""
    r = np.atleast_2d(r)
    th = np.linalg.norm(r, axis=1)
    s = np.where(th > 1e-12, np.sin(th / 2) / np.where(th > 0, th, 1), 0.5)
    return np.column_stack([np.cos(th / 2), r * s[:, None]])


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def angle_deg(qa, qb):
    """Angle of qa^-1 qb [deg] (sign-invariant)."""
    d = np.abs(np.sum(np.atleast_2d(qa) * np.atleast_2d(qb), axis=1))
    return np.degrees(2 * np.arccos(np.clip(d, 0.0, 1.0)))


def rotvec(q):
    q = q / np.linalg.norm(q)
    if q[0] < 0:
        q = -q
    th = 2 * np.arctan2(np.linalg.norm(q[1:]), q[0])
    n = np.linalg.norm(q[1:])
    return q[1:] * (th / n if n > 0 else 2.0)


@pytest.mark.parametrize("path, names", [(CROSSING_PI, ["rx", "ry", "rz"]), (RETURN, ["qw", "qx", "qy", "qz"])])
def test_learn_rollout_evaluate_pose(path, names):
    demo = revdmp.load_demonstration(path)
    for kind in ("pose", "quaternion-dmp"):
        m = revdmp.learn(demo, model=kind)
        assert m.kind == kind and m.dof_names[-len(names):] == names
        e = revdmp.evaluate(m, demo)
        o = e["orientation"]
        assert o["name"] == f"{names[0]}..{names[-1]}"
        assert len(e["dofs"]) == demo.Y.shape[1]
        assert 0 <= o["end_deg"] <= o["max_deg"] and o["rmse_deg"] <= o["max_deg"]
        # The angles themselves, from the rollout at the demonstration's stamps.
        t, Y = revdmp.rollout(m, 0.01, output_times=demo.t - demo.t[0])
        q_demo = demo.Y[:, 3:] if len(names) == 4 else quat(demo.Y[:, 3:])
        q_out = Y[:, 3:] if len(names) == 4 else quat(Y[:, 3:])
        a = angle_deg(q_demo / np.linalg.norm(q_demo, axis=1)[:, None], q_out)
        # arccos near 1 loses half the digits: 1e-5 deg on angles of ~0.1 deg.
        assert o["max_deg"] == pytest.approx(a.max(), abs=1e-5)
        assert o["rmse_deg"] == pytest.approx(np.sqrt(np.mean(a ** 2)), abs=1e-5)
        if kind == "pose":  # the bounds (the baseline misses them on pose_return, g = y0)
            assert o["rmse_deg"] <= ORIENT_RMSE_DEG and o["max_deg"] <= ORIENT_MAX_DEG
    # A position model has no orientation.
    pp = revdmp.load_demonstration(os.path.join(REPO, "data", "pick_place.csv"))
    assert revdmp.evaluate(revdmp.learn(pp), pp)["orientation"] is None


def test_rollout_to_a_new_goal_pose_is_continuous_and_reaches_it():
    demo = revdmp.load_demonstration(CROSSING_PI)
    m = revdmp.learn(demo, model="pose")
    goal = demo.Y[-1].copy()
    q_goal = qmul(quat(goal[3:])[0], quat([0.0, 179.0 * np.pi / 180, 0.0])[0])  # turned by 179 deg
    goal[3:] = rotvec(q_goal)
    goal[:3] += [0.01, -0.02, 0.0]
    t, Y = revdmp.rollout(m, 0.004, goal=goal)
    assert angle_deg(quat(Y[-1, 3:]), q_goal)[0] <= 0.1
    # Positions at T: within the RDMP's end-point error at T (evaluate reports
    # 0.05-0.3 % of range on these data); 0.5 % of each range as the bound.
    span = demo.Y[:, :3].max(axis=0) - demo.Y[:, :3].min(axis=0)
    assert (np.abs(Y[-1, :3] - goal[:3]) <= 0.005 * span).all()
    # The rotation vector continues smoothly (no flip of ~2 pi between samples).
    assert np.linalg.norm(np.diff(Y[:, 3:], axis=0), axis=1).max() < 0.1
    # Backwards from the goal: back to the start orientation.
    t, Y = revdmp.rollout(m, 0.004, goal=goal, speed=f"0:1,{m.duration}:-1", duration=2 * m.duration)
    assert angle_deg(quat(Y[-1, 3:]), quat(demo.Y[0, 3:]))[0] <= 0.5


def test_pose_model_files_both_ways(cli, tmp_path):
    demo = revdmp.load_demonstration(RETURN)
    m = revdmp.learn(demo, model="pose", orientation_form="angular-velocity")
    m.save(str(tmp_path / "py.json"))
    back = revdmp.load_model(str(tmp_path / "py.json"))
    assert back.kind == "pose" and back.options["orientation_form"] == "angular-velocity"
    t1, Y1 = revdmp.rollout(m, 0.01)
    t2, Y2 = revdmp.rollout(back, 0.01)
    assert np.array_equal(Y1, Y2)
    run_cli(cli, "learn", RETURN, "-o", tmp_path / "cli.json", "--model", "pose", "--orientation-form",
            "angular-velocity")
    t3, Y3 = revdmp.rollout(revdmp.load_model(str(tmp_path / "cli.json")), 0.01)
    assert np.array_equal(Y1, Y3)
    # Unit quaternions out, on one side (signs consistent).
    assert np.abs(np.linalg.norm(Y1[:, 3:], axis=1) - 1).max() <= 1e-12
    assert (np.sum(Y1[1:, 3:] * Y1[:-1, 3:], axis=1) > 0).all()


def test_evaluate_equals_cli_on_ur_pose(cli, tmp_path):
    d = os.environ.get("REVDMP_DATA_DIR")
    if not d or not os.path.isdir(os.path.join(d, "ur_pose")):
        pytest.skip("REVDMP_DATA_DIR is not set to the data directory (ur_pose/)")
    csv = os.path.join(d, "ur_pose", "task_up_18.csv")
    m = revdmp.learn(revdmp.load_demonstration(csv), model="pose")
    m.save(str(tmp_path / "m.json"))
    e = revdmp.evaluate(m, revdmp.load_demonstration(csv))
    out = run_cli(cli, "evaluate", tmp_path / "m.json", csv).stdout
    got = re.search(r"orientation rx\.\.rz \(angle of q_demo\^-1 q\): RMSE ([0-9.]+) deg, max ([0-9.]+) deg", out)
    assert got, out
    assert float(got.group(1)) == pytest.approx(e["orientation"]["rmse_deg"], abs=6e-5)
    assert float(got.group(2)) == pytest.approx(e["orientation"]["max_deg"], abs=6e-5)
    assert e["orientation"]["rmse_deg"] <= ORIENT_RMSE_DEG and e["orientation"]["max_deg"] <= ORIENT_MAX_DEG
