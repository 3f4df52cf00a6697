"""The one exception type a user can cause; the CLI turns it into a one-line message."""


class InputError(ValueError):
    """Bad input: a file, a field or an option. The message names it and says why."""
