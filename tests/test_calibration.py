"""cps+'s information calibration (``calibrate_below``): a graph whose information states variances
far above its residuals' (the bundled garage: 4.5e-5 at its optimum) lets false loop closures fit
within the gate; cps+ measures the variance factor at its answers, scales the information and runs
again. Checked against least squares on the clean graph (not our own metrics) and off / on."""

import json
import subprocess
import sys

import numpy as np
import pytest

import loopsieve as ls


@pytest.fixture(scope="module")
def garage500():
    """The first 500 poses of the bundled garage (145 loop closures) with 20 % random outliers
    (seed 1), and the least-squares optimum of the clean subgraph."""
    sub = ls.read("garage").prefix(500)
    clean = ls.optimize(sub, "l2")
    injected, labels = ls.inject(sub, scheme="random", outliers=20, seed=1)
    return injected, labels, clean


def _counts(result, labels):
    acc = np.asarray(result.accepted)
    false_accepted = int(acc[np.asarray(labels.outlier_indices)].sum())
    return false_accepted, int((~acc[np.asarray(labels.inlier_indices)]).sum())


def test_loose_information_is_calibrated(garage500):
    g, labels, clean = garage500
    off = ls.optimize(g, "cps+", calibrate_below=0.0)
    # the information as given: false loop closures fit within the gate and bend the map
    assert _counts(off, labels)[0] >= 3
    assert np.abs(off.poses[:, :3] - clean.poses[:, :3]).max() > 10.0
    assert off.to_dict()["calibration"]["scale"] == 1.0
    on = ls.optimize(g, "cps+")
    assert _counts(on, labels) == (0, 0)
    assert np.abs(on.poses[:, :3] - clean.poses[:, :3]).max() < 1e-5
    cal = on.to_dict()["calibration"]
    factors = cal["variance_factors"]
    assert factors[0] < 5e-3 and len(factors) >= 2 and cal["scale"] > 10.0
    # the last run's factor reached ¾ of calibrate_to
    assert factors[-1] >= 0.75 * 2e-2
    # the result is on the graph as given: its cost in the file's units
    chi2 = on.graph.edge_chi2()
    assert on.cost == pytest.approx(chi2[np.asarray(on.accepted)].sum(), rel=1e-9)
    assert np.array_equal(on.graph.information, g.information)
    # and the parameters with their defaults in the result
    params = on.to_dict()["params"]
    assert params["calibrate_below"] == 5e-3 and params["calibrate_to"] == 2e-2


def test_calibrated_graphs_are_left_as_they_are():
    """The bundled synthetic graphs sit far above the trigger (csail 0.1 at its optimum): the
    factor is reported, nothing scaled, the result that of cps+ without calibration."""
    g, _ = ls.inject(ls.read("csail"), scheme="random", outliers=30, seed=1)
    on = ls.optimize(g, "cps+")
    off = ls.optimize(g, "cps+", calibrate_below=0.0)
    cal = on.to_dict()["calibration"]
    assert cal["scale"] == 1.0 and cal["variance_factors"][0] > 0.05
    assert np.array_equal(on.poses, off.poses) and np.array_equal(on.accepted, off.accepted)


def test_cli_reports_the_calibration(garage500, tmp_path):
    g, _, _ = garage500
    path = tmp_path / "garage500.g2o"
    g.write(path)
    cmd = [sys.executable, "-m", "loopsieve", "optimize", str(path), "-m", "cps+", "--json", "-", "-q"]
    out = subprocess.run(
        cmd,
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["calibration"]["scale"] > 10.0
    off = subprocess.run(
        [*cmd, "-p", "calibrate_below=0"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert off.returncode == 0, off.stderr
    assert json.loads(off.stdout)["calibration"]["scale"] == 1.0


def test_online_result_is_the_calibrated_batch_answer(garage500):
    """An online session judges loop closures on the information as given (its updates do not
    calibrate); its result compares the stream's answer with a fresh run by the truncated cost on
    the information as the fresh run's calibration scaled it, so the session ends where batch
    cps+ does (on the file's information the bent answer with false loop closures has the lower F)."""
    g, labels, _ = garage500
    batch = ls.optimize(g, "cps+")
    session = ls.replay(g, "cps+", every=20)
    assert session.fresh_wins >= 1
    assert np.array_equal(session.result.accepted, batch.accepted)
    assert np.abs(session.result.poses - batch.poses).max() < 1e-6
    assert _counts(session.result, labels) == (0, 0)


@pytest.mark.parametrize(("method", "within"), [("dcs", 1e-3), ("sc", 0.1), ("geman-mcclure", 0.1)])
def test_back_end_methods_calibrate_too(garage500, method, within):
    """dcs, sc and geman-mcclure on the same graph: at the information as given they accept false loop
    closures and end 20–190 m from the clean optimum; calibrated (scale ≈ 865), none is accepted and
    the map is the clean one within 0.24 mm (dcs), 7 cm (sc), 8 cm (geman-mcclure: a few true loop
    closures rejected). The result is on the graph as given."""
    g, labels, clean = garage500
    off = ls.optimize(g, method, calibrate_below=0.0)
    on = ls.optimize(g, method)
    assert _counts(off, labels)[0] >= 1
    assert np.abs(off.poses[:, :3] - clean.poses[:, :3]).max() > 10.0
    assert off.calibration is None and "calibration" not in off.to_dict()
    assert _counts(on, labels)[0] == 0
    assert np.abs(on.poses[:, :3] - clean.poses[:, :3]).max() < within
    assert on.calibration["scale"] > 100.0 and on.calibration["variance_factors"][0] < 5e-3
    assert np.array_equal(on.graph.information, g.information)
    assert on.to_dict()["calibration"] == on.calibration
    assert on.to_dict()["params"]["calibrate_below"] == 5e-3


def test_a_contaminated_answer_does_not_trigger(garage500):
    """The calibration's limit: pcm's and gnc's answers keep 25–27 false loop closures, which bend the
    map and raise their variance factor to 0.5–1.1 — far above the trigger — so they are not
    calibrated (cps+ takes the lowest factor over several answers instead)."""
    g, _, _ = garage500
    for method in ("pcm", "gnc"):
        r = ls.optimize(g, method)
        assert r.calibration["scale"] == 1.0 and r.calibration["variance_factors"][0] > 0.1, method


def test_methods_without_calibration_have_no_parameter():
    """l2, tukey, maxmix, cps and ofcc do not calibrate (docs/methods.md): the parameter is unknown
    there."""
    names = {m["name"]: {p["name"] for p in m["params"]} for m in ls.methods()}
    for m in ("l2", "tukey", "maxmix", "cps", "ofcc"):
        assert "calibrate_below" not in names[m], m
    for m in (
        "dcs",
        "sc",
        "gnc",
        "huber",
        "cauchy",
        "geman-mcclure",
        "welsch",
        "pcm",
        "pcm+gnc",
        "cps+",
    ):
        assert {"calibrate_below", "calibrate_to", "calibrate_runs"} <= names[m], m
    with pytest.raises(ls.ParameterError):
        ls.optimize(ls.read("csail"), "l2", calibrate_below=0.0)
