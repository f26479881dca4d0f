"""Closed-loop simulation of the paper's spacecraft (truth, sensors, control). Never imports estimators."""
