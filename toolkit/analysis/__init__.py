"""Consistency statistics, covariance studies, metrics and Monte Carlo campaigns."""
