"""The errors a user sees for bad input (below every package, so each can raise them)."""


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
