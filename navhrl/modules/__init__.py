"""Reusable numerical modules: SFA, ICA, GWR (usable outside the pipeline)."""
