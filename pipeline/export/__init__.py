"""Exports and inspection of runs: LeRobot v3.0 datasets (``lerobot``), a shard summary for
Foxglove users (``inspect``, plus ``foxglove_layout.json``) and the paper's descriptive dataset
statistics (``stats``)."""
from __future__ import annotations

from pathlib import Path

FOXGLOVE_LAYOUT = Path(__file__).with_name("foxglove_layout.json")


class ExportError(Exception):
    """Bad input to an export (a run, a shard, an option): one line naming the file and field."""
