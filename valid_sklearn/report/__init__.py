"""Reports (DataFrames) and figures (Display objects) of a verification experiment."""

from ._frame import FrameDisplay
from ._plots import ConfidenceBandDisplay, FPReductionDisplay, KittiPRCurveDisplay
from ._tables import (
    ap_table,
    confidence_bands,
    difficulty_counts,
    paper_table,
    summarise_splits,
    tp_fp_counts,
)

__all__ = [
    "ConfidenceBandDisplay",
    "FPReductionDisplay",
    "FrameDisplay",
    "KittiPRCurveDisplay",
    "ap_table",
    "confidence_bands",
    "difficulty_counts",
    "paper_table",
    "summarise_splits",
    "tp_fp_counts",
]
