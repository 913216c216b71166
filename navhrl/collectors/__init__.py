"""Data collectors: the phase-separated exploration that makes the cells' training data."""
