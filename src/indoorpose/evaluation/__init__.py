"""Metrics (RMSE, error ratio, CDF) and plots."""

from indoorpose.evaluation.metrics import ErrorSummary, error_cdf, error_ratio, summarize_errors

__all__ = ["ErrorSummary", "error_cdf", "error_ratio", "summarize_errors"]
