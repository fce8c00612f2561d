"""This repository's own process, out of the installed package: the results index
(``python -m project.index``), the bit-for-bit guard's replay and recording
(``python -m project.record_guard``). Run from the repository root."""
