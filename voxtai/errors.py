"""The one exception type that the CLI turns into a one-line message."""


class VoxtaiError(ValueError):
    """Bad input or an unusable result directory; the message names the problem."""
