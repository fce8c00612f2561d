"""The errors a user sees for bad input (below every package, so each can raise them)."""


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and what is allowed."""
