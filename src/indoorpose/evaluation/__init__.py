"""Metrics (RMSE, error ratio, CDF), the comparison of trajectories (``indoorpose evaluate``) and plots; the
trajectory files themselves are :mod:`indoorpose.trajectories`."""

from indoorpose.evaluation.metrics import ErrorSummary, error_cdf, error_ratio, summarize_errors

__all__ = ["ErrorSummary", "error_cdf", "error_ratio", "summarize_errors"]
