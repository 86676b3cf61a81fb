"""Reports (DataFrames) and figures (Display objects) of a verification experiment."""

from ._frame import FrameDisplay
from ._outcomes import (
    ap_table,
    confidence_bands,
    difficulty_counts,
    metric_gains,
    readable,
    strata_table,
    tp_fp_counts,
)
from ._plots import (
    ConfidenceBandDisplay,
    FPReductionDisplay,
    KittiPRCurveDisplay,
    StrataDisplay,
)
from ._splits import PAPER_TED, paper_table, summarise_splits, ted_table

__all__ = [
    "PAPER_TED",
    "ConfidenceBandDisplay",
    "FPReductionDisplay",
    "FrameDisplay",
    "KittiPRCurveDisplay",
    "StrataDisplay",
    "ap_table",
    "confidence_bands",
    "difficulty_counts",
    "metric_gains",
    "paper_table",
    "readable",
    "strata_table",
    "summarise_splits",
    "ted_table",
    "tp_fp_counts",
]
