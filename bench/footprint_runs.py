"""The command line the per-stride diagnostics share (running_diagnostics,
stride_length_diagnostics, clip_fit_noise, clip_flag_diagnostics): ``--data DIR``, ``--only
KEYS``, ``--set KEY=VALUE``, and the configuration and recordings they name. No ROS, no side
effect on import (the scripts choose their kernel themselves)."""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from zupt_ros.core.config import NavConfig
from zupt_ros.io import datasets

DEFAULT_DATA = Path(__file__).resolve().parent.parent.parent / "shared" / "data"


def parser(description: str) -> argparse.ArgumentParser:
    """An argument parser with ``--data``, ``--only`` and ``--set`` (repeatable)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--only", default="")
    ap.add_argument("--set", action="append", default=[])
    return ap


def config_and_entries(sets, only_text, truths=None):
    """``NavConfig()`` with the ``--set KEY=VALUE`` overrides (values as YAML) and the
    recordings: those named in ``--only`` (comma-separated keys) whose truth is one of
    ``truths`` (None: any), else the Koroglu runs (foot-print truth in the world frame)."""
    overrides = {}
    for item in sets:
        key, _, text = item.partition("=")
        overrides[key] = yaml.safe_load(text)
    only = set(filter(None, only_text.split(",")))
    if only:
        entries = [e for e in datasets.DATASETS
                   if e.key in only and (truths is None or e.truth in truths)]
    else:
        entries = [e for e in datasets.DATASETS if e.truth == "gcp_wcf"]
    return NavConfig().replace(**overrides), entries
