"""Errors raised for bad input and bad parameters, shared by every model and the CLI.

Both derive from ``ValueError`` so plain callers can catch them as such; the CLI maps them to
exit code 2 with the message alone (no traceback).
"""


class InputError(ValueError):
    """A clip or file that cannot be processed (shape, dtype, NaN, unreadable, corrupt)."""


class ParameterError(ValueError):
    """A parameter or configuration value that is out of its valid range."""
