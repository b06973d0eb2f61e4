"""Metrics (RMSE, error ratio, CDF) and plots."""

from indoorpose.evaluation.metrics import ErrorSummary, error_cdf, error_ratio, summarize_errors
from indoorpose.evaluation.trajectory import Trajectory, read_tum, write_tum

__all__ = ["ErrorSummary", "error_cdf", "error_ratio", "summarize_errors", "Trajectory", "read_tum", "write_tum"]
