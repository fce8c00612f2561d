"""Reporting: reading run folders (loading, evaluations), statistics, tables, plots, the
standard benchmark's report, diagnostics and videos. Imports the core and
:mod:`mbpge.running` (the run folder, the study data), never :mod:`mbpge.workflows`."""
