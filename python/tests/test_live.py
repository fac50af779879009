"""The live path (SPEC §17) frame by frame: mr.Mapping against the offline trajectory, and
mr.Limiter's commands within the arm's limits."""

import csv

import numpy as np
import pytest

import mocap_retarget as mr


@pytest.fixture(scope="module")
def results(cli, walk, tmp_path_factory):
    out = tmp_path_factory.mktemp("live") / "w"
    cli("optimize", walk, "--markers", "full20", "--bias", "--optimizer", "cmaes", "--sigma0", "0.05",
        "--evals", "300", "--runs", "1", "--backend", "cpu", "--quiet", "--no-report", "--out", out)
    return out


def offline(results):
    with open(results / "trajectory.csv") as f:
        rows = list(csv.reader(f))
    return np.array([[float(x) for x in r[2:]] for r in rows[1:]])


def test_mapping_gives_the_offline_angles_frame_by_frame(results, walk):
    m = mr.load(walk)
    mapping = mr.Mapping(results, m.labels, fps=m.fps)
    assert mapping.robot == "ur5" and len(mapping.joint_names) == 6
    assert mapping.angle_filter is None
    want = offline(results)
    # Offline, gaps are filled from both sides; live, a missing marker holds its last value:
    # compare the frames before the first gap of any marker.
    gap = np.isnan(m.positions).any(axis=(1, 2))
    upto = int(np.argmax(gap)) if gap.any() else m.frames
    assert upto > 100
    got = np.array([mapping.apply(np.ascontiguousarray(m.positions[t])) for t in range(upto)])
    assert np.max(np.abs(got - want[:upto])) < 1e-9


def test_mapping_checks_its_markers(results, walk):
    m = mr.load(walk)
    mapping = mr.Mapping(results, m.labels)
    with pytest.raises(mr.MocapError, match=r"\(44, 3\)"):
        mapping.apply(np.zeros((3, 3)))
    with pytest.raises(mr.MocapError, match="float64"):
        mapping.apply([[0.0, 0.0, 0.0]])
    with pytest.raises(mr.MocapError, match="needs"):
        mr.Mapping(results, ["A", "B"])


def test_limiter_tracks_within_the_limits_and_refuses_the_floor(results, walk):
    m = mr.load(walk)
    mapping = mr.Mapping(results, m.labels, fps=m.fps)
    lim = mr.Limiter(str(results), rate=500.0)
    cmds = []
    for t in range(240):
        target = mapping.apply(np.ascontiguousarray(m.positions[t]))
        for _ in range(4):
            cmds.append(lim.step(list(target)))
    q = np.array(cmds)
    v = np.diff(q, axis=0) * 500.0
    assert np.all(np.abs(v) <= np.pi + 1e-9)  # UR5: vmax π rad/s
    assert lim.events["refused"] == 0
    # A target in the floor is not followed.
    home = mr.Limiter("ur5").step()
    low = list(home)
    low[1] += 2.0
    floor = mr.Limiter("ur5")
    for _ in range(10):
        out = floor.step(low)
    assert np.allclose(out, home) and floor.events["refused"] == 10
    with pytest.raises(mr.MocapError, match="6 finite"):
        floor.step([0.0, 1.0])
