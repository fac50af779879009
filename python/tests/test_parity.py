"""The Python module gives the CLI's numbers: evaluate --json, optimize's best.json,
export-trajectory's file, and the CLI's error messages."""

import json

import numpy as np
import pytest

import mocap_retarget as mr
from conftest import cli_error, cli_json


def weights_file(tmp_path, w):
    path = tmp_path / "w.json"
    path.write_text(json.dumps({"weights": w.tolist()}))
    return path


@pytest.mark.parametrize("backend", ["cpu-ref", "cpu"])
def test_evaluate_equals_cli_evaluate_json(cli, walk, tmp_path, backend):
    p = mr.Problem(mr.load(walk), markers="full20", fitness="ejdm", backend=backend)
    m, c = p.weights_shape
    rng = np.random.default_rng(7)
    pop = rng.uniform(-0.5, 0.5, (5, p.n_genes))
    f = p.evaluate(pop)
    assert f.shape == (5,) and f.dtype == np.float64
    for i in (0, 3):
        w = pop[i].reshape(m, c)
        doc = cli_json(cli("evaluate", walk, "--weights", weights_file(tmp_path, w), "--markers", "full20",
                           "--fitness", "ejdm", "--backend", backend, "--json"))
        assert abs(f[i] - doc["fitness"]) <= 1e-9 * max(1.0, abs(doc["fitness"])), (f[i], doc["fitness"])
        rep = p.report(pop[i])
        assert abs(rep["fitness_ref"] - doc["fitness_ref"]) <= 1e-9 * abs(doc["fitness_ref"])
        assert rep["verdict"] == doc["verdict"]
        assert rep["feasibility"]["G"] == pytest.approx(doc["feasibility"]["G"], rel=1e-12, abs=1e-12)


def test_evaluate_with_violations_equals_cli(cli, walk, tmp_path):
    p = mr.Problem(walk, markers="full7", backend="cpu-ref", bias=True, time_scale=2.0, feasibility="strict")
    w = p.start()
    w[:3] += 0.05
    f, g = p.evaluate(w[None, :], with_violations=True)
    doc = cli_json(cli("evaluate", walk, "--weights", weights_file(tmp_path, w.reshape(p.weights_shape)),
                       "--markers", "full7", "--bias", "--time-scale", "2", "--feasibility", "strict",
                       "--backend", "cpu-ref", "--json"))
    assert abs(f[0] - doc["fitness"]) <= 1e-9 * abs(doc["fitness"])
    assert abs(g[0] - doc["feasibility"]["G"]) <= 1e-9 * max(1.0, doc["feasibility"]["G"])


def read_best(folder):
    return json.loads((folder / "best.json").read_text())


@pytest.mark.parametrize(
    "args,kwargs",
    [
        (["--optimizer", "ga", "--pop", "40", "--gens", "6"], dict(optimizer="ga", pop=40, gens=6)),
        (["--optimizer", "cmaes", "--evals", "600"], dict(optimizer="cmaes", evals=600)),
        (["--optimizer", "lbfgs", "--evals", "400", "--grad-cost", "3"],
         dict(optimizer="lbfgs", evals=400, grad_cost=3.0)),
    ],
    ids=["ga", "cmaes", "lbfgs"],
)
def test_optimize_same_seed_same_best_json(cli, walk, tmp_path, args, kwargs):
    common = ["--markers", "full7", "--fitness", "ejdm", "--backend", "cpu", "--runs", "2", "--seed", "5"]
    cli("optimize", walk, *common, *args, "--out", tmp_path / "cli", "--no-report", "--quiet")
    p = mr.Problem(str(walk), markers="full7", fitness="ejdm", backend="cpu")
    r = mr.optimize(p, runs=2, seed=5, out=tmp_path / "py", **kwargs)
    want, got = read_best(tmp_path / "cli"), read_best(tmp_path / "py")
    assert got == want
    assert r.fitness == want["overall"]["fitness"]
    np.testing.assert_array_equal(r.weights, np.array(want["weights"]))
    assert r.folder == str(tmp_path / "py")
    # The logbooks agree row for row as well.
    assert (tmp_path / "py" / "logbook.csv").read_text() == (tmp_path / "cli" / "logbook.csv").read_text()


def test_optimize_without_out_leaves_nothing_and_matches(walk, tmp_path):
    p = mr.Problem(walk, markers="full7", backend="cpu")
    a = mr.optimize(p, optimizer="cmaes", evals=300, seed=3)
    b = mr.optimize(p, optimizer="cmaes", evals=300, seed=3, out=tmp_path / "r")
    assert a.folder is None
    assert a.best == b.best
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    assert a.trajectory.shape == (p.frames, 6)
    assert set(a.logbook) >= {"run", "gen", "nevals", "min", "max", "avg", "std"}
    assert a.verdict.startswith("executable on ur5: ")
    assert set(a.feasibility) >= {"G", "feasible", "pos", "vel"}


def test_existing_out_is_refused_like_the_cli(cli, walk, tmp_path):
    p = mr.Problem(walk, markers="full7", backend="cpu")
    mr.optimize(p, optimizer="cmaes", evals=200, out=tmp_path / "r")
    with pytest.raises(FileExistsError) as e:
        mr.optimize(p, optimizer="cmaes", evals=200, out=tmp_path / "r")
    proc = cli("optimize", walk, "--markers", "full7", "--optimizer", "cmaes", "--evals", "200",
               "--out", tmp_path / "r", check=False)
    assert str(e.value) == cli_error(proc)
    mr.optimize(p, optimizer="cmaes", evals=200, out=tmp_path / "r", force=True)


def test_export_equals_cli_export_trajectory(cli, walk, tmp_path):
    p = mr.Problem(walk, markers="full7", backend="cpu")
    r = mr.optimize(p, optimizer="cmaes", evals=300, seed=2, out=tmp_path / "r")
    s = mr.export(r, rate=250, retime="uniform:auto", format="json", force=True)
    proc = cli("export-trajectory", tmp_path / "r", "--format", "json", "--rate", "250",
               "--retime", "uniform:auto", "--out", "-", "--force")
    assert s["text"] == proc.stdout
    n = len(s["time_s"])
    assert s["positions"].shape == (n, 6) == s["velocities"].shape == s["accelerations"].shape
    assert np.allclose(np.diff(s["time_s"])[:-1], 1 / 250)  # the last sample at the exact end
    assert s["report"]["mode"] == "uniform:auto"
    assert s["verdict"].startswith("executable on ur5: ")


def test_retarget_equals_cli_retarget(cli, walk, shared, tmp_path):
    other = shared / "HDM_mm_01-02_03_120.c3d"
    p = mr.Problem(walk, markers="full7", backend="cpu")
    r = mr.optimize(p, optimizer="cmaes", evals=300, seed=2, out=tmp_path / "r")
    t = mr.retarget(mr.load(other), r)
    doc = cli_json(cli("retarget", other, "--weights", tmp_path / "r", "--out", tmp_path / "t", "--json",
                       "--no-report"))
    assert t.fitness == doc["fitness"]
    assert t.verdict == doc["verdict"]
    assert t.frames_verdict == doc["frames_verdict"]
    assert t.retime == doc["retime"]
    assert t.angles.shape == (doc["frames"], 6)
    s = mr.export(t, rate=125)
    assert s["positions"].shape[1] == 6


def test_errors_carry_the_cli_message(cli, walk, tmp_path):
    missing = tmp_path / "nofile.c3d"
    with pytest.raises(FileNotFoundError) as e:
        mr.load(missing)
    assert isinstance(e.value, OSError)
    assert str(e.value) == cli_error(cli("inspect", missing, check=False))

    with pytest.raises(mr.MocapError) as e:
        mr.Problem(walk, markers="nope")
    assert isinstance(e.value, ValueError)
    assert str(e.value) == cli_error(cli("evaluate", walk, "--one-to-one", "--markers", "nope", check=False))

    with pytest.raises(mr.MocapError) as e:
        mr.Problem(walk, markers="full20", angle_filter=2.0)
    assert str(e.value) == cli_error(cli("evaluate", walk, "--one-to-one", "--markers", "full20",
                                         "--angle-filter", "2", check=False))

    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"not a c3d file at all")
    with pytest.raises(mr.MocapError) as e:
        mr.load(bad)
    assert str(e.value) == cli_error(cli("inspect", bad, check=False))

    p = mr.Problem(walk, markers="full7")
    with pytest.raises(mr.MocapError) as e:
        mr.optimize(p, optimizer="ga", pop=1)
    assert str(e.value) == cli_error(cli("optimize", walk, "--markers", "full7", "--pop", "1",
                                         "--out", tmp_path / "o", check=False))


def test_playback_equals_cli_playback(cli, walk, tmp_path):
    p = mr.Problem(walk, markers="full7", backend="cpu", bias=True, time_scale=2.0, feasibility="strict")
    r = mr.optimize(p, optimizer="cmaes", evals=300, sigma0=0.05, seed=4, out=tmp_path / "r")
    got = mr.playback(r)
    doc = cli_json(cli("playback", tmp_path / "r", "--json"))
    assert got["verdict"] == doc["verdict"]
    assert got["retime"] == doc["retime"]
    assert got["feasibility"] == doc["feasibility"]
    assert got["tracking"] == doc["tracking"]
    assert got["torque"] is not None and got["simulated"].shape == got["commanded"].shape


def test_retarget_keeps_the_recorded_floor(cli, walk, shared, tmp_path):
    other = shared / "HDM_mm_01-02_03_120.c3d"
    p = mr.Problem(walk, markers="full7", backend="cpu", floor=None)  # --no-floor
    r = mr.optimize(p, optimizer="cmaes", evals=200, seed=2, out=tmp_path / "r")
    t = mr.retarget(other, r)
    doc = cli_json(cli("retarget", other, "--weights", tmp_path / "r", "--out", tmp_path / "t", "--json",
                       "--no-report"))
    assert t.feasibility == doc["feasibility"]
    assert t.verdict == doc["verdict"]
    floored = mr.retarget(other, r, floor=0.0)
    doc = cli_json(cli("retarget", other, "--weights", tmp_path / "r", "--out", tmp_path / "t2", "--json",
                       "--no-report", "--floor", "0"))
    assert floored.feasibility == doc["feasibility"]


def test_features_equal_cli_features(cli, walk):
    doc = cli_json(cli("features", walk, "--markers", "full7", "--angles", "xyz", "--bias", "--format", "json"))
    f = mr.Problem(walk, markers="full7", angles="xyz", bias=True).features()
    assert f["names"] == doc["names"] and f["fps"] == doc["fps"]
    # Bit-equal: the same library computes both; JSON round-trips every f64.
    np.testing.assert_array_equal(f["q"], np.array(doc["q"]))
    np.testing.assert_array_equal(f["qd"], np.array(doc["qd"]))
    np.testing.assert_array_equal(f["theta"], np.array(doc["theta"]))
