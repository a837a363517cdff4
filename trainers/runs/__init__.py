"""Run files: run directories, checkpoints, atomic writes, provenance, plots, progress."""
