"""Running: one run from its spec to its folder (spec, run_folder, training, recovery,
provenance), the SB3 peers, and the local and Ray launchers of many runs; the study data
(``studies/``). Imports the core only, never :mod:`mbpge.reporting` or :mod:`mbpge.workflows`."""
