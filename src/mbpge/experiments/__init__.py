"""Experiment tooling: run folders, launchers, statistics and plots (imports the algorithms)."""
