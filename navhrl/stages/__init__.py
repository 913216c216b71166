"""Pipeline stages: each takes the composed config and a run folder and returns a summary."""
