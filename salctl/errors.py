"""The one exception type users see.

Anything raised as `SalctlError` is bad input or a refused operation: the CLI prints its message
on one line and exits non-zero, without a traceback.
"""


class SalctlError(ValueError):
    """Bad input or a refused operation, with a message fit for one line."""
