"""The errors a user sees for bad input (below every package, so each can raise them), and
the command-line parser that reports a usage mistake as one of them: one line."""

import argparse


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and what is allowed."""


class NonFiniteError(RuntimeError):
    """A NaN or inf where training needs finite numbers (an env's observation, reward or action,
    a loss, a network's weights, a model's prediction on real data). The run stops where it
    is found, before anything non-finite is saved: its last checkpoint stays the latest."""


class EnvError(RuntimeError):
    """An env broke its own contract mid-run (an observation of another shape than its space
    declares). The run stops where it is found: its last checkpoint stays the latest."""


class RenderError(RuntimeError):
    """No OpenGL backend renders on this machine (the message says which were tried and what
    to install or set)."""


class Parser(argparse.ArgumentParser):
    """argparse's parser whose usage mistakes (an unknown option, ``--horizon abc``) are one
    line on stderr, exit code 2, as every other input mistake is (``--help`` keeps the whole
    usage); every command line of the project uses it."""

    def error(self, message: str):
        self.exit(2, f"error: {self.prog}: {message} (see {self.prog} --help)\n")
