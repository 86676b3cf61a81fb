"""The VaLID experiment on the embedded KITTI val data: the protocol (:mod:`._protocol`:
frame splits, fits, controls, tidy rows) apart from its presentation (:mod:`._presentation`:
tables and the demo; :mod:`._figures`: its pictures)."""

from ..pipeline import make_valid_pipeline
from ._presentation import MAIN_SETTINGS, methods_table, run_demo
from ._protocol import (
    CAMERAS,
    CLOCS,
    DEFAULT,
    DEFAULT_PIPELINE,
    EVAL_METRICS,
    LIDAR_ONLY,
    LIDARS,
    MATCH_GRID,
    PAPER,
    PAPER_PIPELINE,
    SETTINGS,
    run_experiment,
    run_split,
    split_frames,
)

__all__ = [
    "CAMERAS",
    "CLOCS",
    "DEFAULT",
    "DEFAULT_PIPELINE",
    "EVAL_METRICS",
    "LIDARS",
    "LIDAR_ONLY",
    "MAIN_SETTINGS",
    "MATCH_GRID",
    "PAPER",
    "PAPER_PIPELINE",
    "SETTINGS",
    "make_valid_pipeline",
    "methods_table",
    "run_demo",
    "run_experiment",
    "run_split",
    "split_frames",
]
