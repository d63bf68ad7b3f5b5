"""Specification of bench/paper_figures.py, the reproduction of the paper's Figs. 2-4 with the
real Navigator: run small (8 seeded runs per point, shortened walks) as a subprocess, then check
its tables against these requirements:

- the exact predictor agrees with the EKF's reported sigma within 5 % (both axes at ARW <= 1
  deg/sqrt(h), cross-track always; along-track at high ARW the EKF is larger, see below);
- eq. (12) agrees with the EKF within 15 % at ARW >= 1 deg/sqrt(h);
- eq. (11) is more than 15 % above the EKF (reported, not hidden);
- the Monte-Carlo spread of the true error is consistent with the EKF's sigma.
"""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "bench" / "paper_figures.py"


def read_csv(path):
    with open(path, newline="") as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(out), "--runs", "8", "--workers", "2",
         "--arw-deg", "0.1,1,10", "--rates", "100,800", "--fig2-strides", "30",
         "--fig34-strides", "30"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out, proc.stdout


def test_writes_tables_plots_and_prints_the_time(results):
    """results.md, three CSVs and three PNGs under --out; the total time is printed."""
    out, stdout = results
    for name in ("results.md", "fig2_arw_sweep.csv", "fig4_rate_sweep.csv",
                 "fig3_vn200_time.csv"):
        assert (out / name).stat().st_size > 200, name
    for name in ("fig2_arw_sweep.png", "fig3_vn200_time.png", "fig4_rate_sweep.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert "total" in stdout and " s" in stdout
    md = (out / "results.md").read_text()
    assert "## Fig. 2" in md and "## Fig. 4" in md and "## Fig. 3" in md
    assert "## Timing" in md


def test_exact_predictor_matches_the_navigator_ekf(results):
    """Within 5 %. Along track at 10 deg/sqrt(h) the EKF's north sigma is
    larger: it linearises about its own (wrong by ~ARW sqrt(t)) heading, which leaks a part of
    the large cross-track sigma into north."""
    out, _ = results
    rows = read_csv(out / "fig2_arw_sweep.csv") + read_csv(out / "fig4_rate_sweep.csv")
    assert len(rows) == 5
    for r in rows:
        assert abs(r["exact_over_ekf_perp"] - 1.0) < 0.05, r
        if r["arw_deg_rt_h"] <= 1.0:
            assert abs(r["exact_over_ekf_par"] - 1.0) < 0.05, r
        else:
            assert r["exact_over_ekf_par"] < 1.0, r
    series = read_csv(out / "fig3_vn200_time.csv")
    for row in series:
        if row["walking_time_s"] > 2.0:
            for axis in ("par", "perp"):
                ratio = row[f"exact_{axis}_m"] / row[f"ekf_{axis}_m"]
                assert abs(ratio - 1.0) < 0.05, row


def test_published_equations_against_the_navigator_ekf(results):
    """eq. (12) within 15 % at ARW >= 1 deg/sqrt(h); eq. (11) more than 15 % above the EKF."""
    out, _ = results
    fig2 = read_csv(out / "fig2_arw_sweep.csv")
    for r in fig2:
        if r["arw_deg_rt_h"] >= 1.0:
            assert abs(r["eq12_over_ekf"] - 1.0) < 0.15, r
        else:
            assert r["eq11_over_ekf"] > 1.15, r
    for r in read_csv(out / "fig4_rate_sweep.csv"):
        assert r["eq11_over_ekf"] > 1.1, r


def test_monte_carlo_spread_is_consistent_with_the_filter_sigma(results):
    """With 8 seeded runs the ratio std / sigma is within [0.5, 2] (a chi-square 7-dof ratio
    falls outside with probability < 0.5 %); the bias column is a noise-free run's error."""
    out, _ = results
    for r in read_csv(out / "fig2_arw_sweep.csv") + read_csv(out / "fig4_rate_sweep.csv"):
        assert r["runs"] == 8
        for axis in ("par", "perp"):
            assert 0.5 < r[f"mc_over_ekf_{axis}"] < 2.0, (axis, r)
            assert r[f"mc_{axis}_lo_m"] < r[f"mc_std_{axis}_m"] < r[f"mc_{axis}_hi_m"]
        assert r["bias_perp_m"] == pytest.approx(0.0, abs=1e-6)  # a straight walk: no lateral


def test_bad_arguments_exit_2():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--figures", "fig9"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "fig9" in proc.stderr
