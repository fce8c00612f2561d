"""Workflows of many runs that both run and report: ``mbpge confirm`` (a committed plan, run
and checked) and ``mbpge tune`` (a search). The top of the library, under the CLI only."""
