"""Specification of zupt_ros.io.report: report.png of a replay.

- `stance_intervals` turns a stance flag sampled at least at each of its changes into
  (start, duration) runs, each lasting to the next non-stance sample;
- `write_report` draws four panels (plan view with 3-sigma ellipses, sigma along / across the
  walking direction, height with its 3-sigma band, stance timeline) into a PNG, also for a
  replay that never aligned; through `replay_bag` on a real bag it gets the height and the
  stance of every output;
- `ReportProcess` draws the same PNG in a child process (pixel for pixel), raises the child's
  error (an unwritable path), and draws in the caller if the child is gone.
"""

import numpy as np
import pytest

from zupt_ros.io.report import ReportProcess, stance_intervals, write_report


def test_stance_intervals():
    t = np.array([0.0, 0.5, 1.0, 1.2, 2.0, 2.5])
    st = np.array([True, True, False, True, False, True])
    assert stance_intervals(t, st) == [(0.0, 1.0), (1.2, pytest.approx(0.8)), (2.5, 0.0)]
    assert stance_intervals([], []) == []
    assert stance_intervals(t, np.zeros(6, bool)) == []


def _data(k=200, aligned_from=20):
    t = np.linspace(0.0, 20.0, k)
    pos = np.column_stack([np.cos(t / 3), np.sin(t / 3), 0.01 * t])
    cov = np.tile(np.eye(2) * 1e-4, (k, 1, 1)) * (1 + t)[:, None, None]
    aligned = np.arange(k) >= aligned_from
    return {"t_s": t, "aligned": aligned, "position_enu": pos, "covariance_en": cov,
            "sigma_up_m": 0.01 * np.sqrt(1 + t), "sigmas": np.full((k, 4), 0.1),
            "stance_t_s": t, "stance": (np.arange(k) // 10) % 2 == 0}


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_four_panels_including_height_and_stance(tmp_path):
    w, h = _png_size(write_report(tmp_path / "r.png", _data(), title="t"))
    assert (w, h) == (13 * 110, 9 * 110)  # two rows: map + sigma, height + stance
    never = _data(aligned_from=10**6)
    assert _png_size(write_report(tmp_path / "n.png", never)) == (w, h)
    del never["stance_t_s"], never["sigma_up_m"]
    assert _png_size(write_report(tmp_path / "m.png", never)) == (w, h)


def test_replay_writes_the_four_panel_report(tmp_path):
    from pathlib import Path

    from zupt_ros.cli.replay import replay_bag
    from zupt_ros.core.config import NavConfig

    bag = Path(__file__).resolve().parents[1] / "data" / "xio_short_walk" / "bag"
    out = tmp_path / "out"
    out.mkdir()
    replay_bag(bag, out, NavConfig(), exact_predictor=False)
    assert _png_size(out / "report.png") == (13 * 110, 9 * 110)


def _pixels(path):
    from matplotlib.image import imread

    return imread(path)


def test_report_process_draws_the_same_report(tmp_path):
    ref = write_report(tmp_path / "ref.png", _data(), title="t")
    proc = ReportProcess()
    got = proc.draw(tmp_path / "child.png", _data(), title="t")
    assert proc.drawn_in_child
    np.testing.assert_array_equal(_pixels(got), _pixels(ref))


def test_report_process_raises_the_childs_error(tmp_path):
    proc = ReportProcess()
    with pytest.raises(FileNotFoundError):
        proc.draw(tmp_path / "missing" / "r.png", _data(), title="t")
    assert proc.drawn_in_child
    proc.close()  # idempotent


def test_report_process_draws_here_when_the_child_is_gone(tmp_path):
    proc = ReportProcess()
    child = proc._proc
    assert child is not None and child.poll() is None
    child.kill()
    child.wait()
    got = proc.draw(tmp_path / "here.png", _data(), title="t")
    assert not proc.drawn_in_child
    ref = write_report(tmp_path / "ref.png", _data(), title="t")
    np.testing.assert_array_equal(_pixels(got), _pixels(ref))
