"""``ebmbd reproduce figures`` on small configurations: data, trends and the command line."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

from ebmbd import analysis as A
from ebmbd.cli import main as cli
from ebmbd.experiments import figures

SMALL_KAPPA = [
    "--kappas",
    "0.05,10",
    "--kappa-seeds",
    "3",
    "--kappa-samples",
    "64",
    "--kappa-steps",
    "40",
]


@pytest.fixture(scope="module")
def kappa_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("figs")
    assert cli(["reproduce", "figures", "--out", str(out), "--only", "kappa,mountain", *SMALL_KAPPA]) == 0
    return out


@pytest.mark.slow
def test_kappa_sweep_trend(kappa_run):
    """Large κ: barely any dead sample until late, then every sample dead at the end; small κ:
    dead and violating samples early like MBD, and a worse final cost."""
    data = json.loads((kappa_run / "kappa_sweep.json").read_text())
    rows = {}
    with open(kappa_run / "kappa_sweep.csv") as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["config"], []).append((float(r["dead_pct"]), float(r["violating_pct"])))
    assert set(rows) == {"kappa=0.05", "kappa=10", "mbd"}
    big, small, mbd = (np.array(rows[n]) for n in ("kappa=10", "kappa=0.05", "mbd"))
    assert big.shape == (40, 2)
    assert big[-1, 0] == 100.0  # every sample dead at the last step
    assert big[:20, 0].max() < 5.0  # and almost none in the first half
    assert small[-1, 0] < 90.0
    quarter = slice(0, 10)
    assert small[quarter, 1].mean() > 0.8 * mbd[quarter, 1].mean()  # violates like MBD early
    assert small[1:20, 0].mean() > 30.0 > big[1:20, 0].mean()
    t = data["rows"]
    assert t["kappa=0.05"]["final_cost_mean"] > t["kappa=10"]["final_cost_mean"]
    assert t["kappa=10"]["feasible_pct"] == 0.0
    # the markdown table is written from the same data
    md = (kappa_run / "kappa_sweep.md").read_text()
    assert "kappa=10" in md and "dead k=25" in md
    assert (kappa_run / "kappa_sweep.png").stat().st_size > 10_000


def test_mountain_data_matches_closed_forms(kappa_run):
    d = figures.mountain_data()
    cfg = d["settings"]
    x = np.asarray(d["x"])
    for c in d["curves"]:
        p, off = c["k"] / (cfg["num_steps"] - 1), c["offset"]
        assert c["progress"] == pytest.approx(p)
        assert off == pytest.approx(cfg["c_max"] * (1 - p ** cfg["kappa"]), abs=1e-6)
        dens = np.asarray(c["density"])
        assert np.trapezoid(dens, x) == pytest.approx(1.0)
        dead = 1 - np.abs(x) + off <= 0
        assert np.all(dens[dead] == 0) and np.all(np.isinf(np.asarray(c["j_hat"])[dead]))
    # at c = 0 the mode is the minimiser of ½(x - a)² - μ log(1 - x) on (0, 1):
    # (x - a)(1 - x) + μ = 0  ->  x = ((1 + a) - √((1 + a)² - 4(a - μ))) / 2
    a, mu = cfg["x_goal"], cfg["mu"]
    x_star = ((1 + a) - np.sqrt((1 + a) ** 2 - 4 * (a - mu))) / 2
    last = d["curves"][-1]
    assert last["offset"] == 0.0
    assert abs(x[np.argmax(last["density"])] - x_star) <= (x[1] - x[0])
    assert (kappa_run / "mountain.png").exists() and (kappa_run / "mountain.csv").exists()


def test_resume_reuses_records_and_rewrites_outputs(kappa_run):
    recs = sorted((kappa_run / "records").glob("kappa__*.json"))
    assert len(recs) == 3 * 3, "one record per (configuration, seed)"
    before = {p: p.stat().st_mtime_ns for p in recs}
    (kappa_run / "kappa_sweep.png").unlink()
    assert (
        cli(["reproduce", "figures", "--out", str(kappa_run), "--only", "kappa", "--resume", *SMALL_KAPPA])
        == 0
    )
    assert {p: p.stat().st_mtime_ns for p in recs} == before
    assert (kappa_run / "kappa_sweep.png").exists()


def test_bound_figure_data(tmp_path):
    args = ["reproduce", "figures", "--out", str(tmp_path), "--only", "bound"]
    assert cli([*args, "--bound-seeds", "3", "--bound-steps", "30"]) == 0
    data = json.loads((tmp_path / "bound.json").read_text())
    task = data["task"]
    assert task["L_J"] == pytest.approx(task["L"] + task["eps"] * task["R"])
    with open(tmp_path / "bound.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 30
    problem, w, consts = figures.bound_task()
    from ebmbd.barriers import EmergingBarrier
    from ebmbd.methods import EBMBD

    m = EBMBD(
        num_samples=200,
        num_steps=30,
        temperature=task["temperature"],
        barrier=EmergingBarrier(c_max=task["c_max"], kappa=2.0, mu=task["mu"]),
    )
    th = A.theorem1_schedule(m, consts["L_J"], consts["R"])
    got = np.array([float(r["theorem1"]) for r in rows if r["kappa"] == "2"])
    np.testing.assert_allclose(got[1:], th[1:], rtol=1e-9)
    alive = np.array([float(r["alive_mean"]) for r in rows if r["kappa"] == "2"])
    lemma = np.array([float(r["lemma1_mean"]) for r in rows if r["kappa"] == "2"])
    # Lemma 1 is rigorous at the recorded iterates: the mean over 3 seeds × 200 samples
    # cannot sit far below it
    assert np.all(alive >= lemma - 4 * np.sqrt(0.25 / 600))
    for kap in ("2", "6"):
        assert data["summary"][kap]["lemma1_rejected_bonferroni"] == 0


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert cli(["reproduce", "figures", "--out", str(tmp_path), "--only", "fig9"]) == 2
    assert "unknown figure" in capsys.readouterr().err
    assert cli(["reproduce", "figures", "--out", str(tmp_path), "--kappa-seeds", "0"]) == 2
    assert "--kappa-seeds must be a positive integer" in capsys.readouterr().err
    (tmp_path / "x.txt").write_text("keep")
    assert cli(["reproduce", "figures", "--out", str(tmp_path), "--only", "mountain"]) == 2
    assert "--resume" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli(["reproduce", "figures", "--out", str(tmp_path), "--kappas", "0,-1"])


@pytest.mark.slow
def test_degradation_and_iterates_small(tmp_path):
    out = tmp_path / "f"
    args = ["reproduce", "figures", "--out", str(out), "--only", "degradation,iterates"]
    assert cli([*args, "--trajectories", "4", "--every", "25"]) == 0
    data = json.loads((out / "degradation.json").read_text())
    assert set(data["rows"]) == {"0.45", "0.8"}
    assert all(r["trajectories"] == 4 for r in data["rows"].values())
    it = json.loads((out / "iterates.json").read_text())
    assert it["rows"]["eb-mbd"]["steps"] == [24, 49, 74, 99]
    for name in ("degradation.png", "iterates.png", "degradation_r0.8.csv", "iterates.csv"):
        assert os.path.getsize(out / name) > 0
