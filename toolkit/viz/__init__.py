"""Rerun logging, blueprints and viewer launch (the only package that imports rerun)."""
