"""Error types. A user error (bad file, bad field, bad flag) is an :class:`AnimreconError`:
the CLI prints its message as one line and exits with status 2; ``--debug`` shows the
traceback. Anything else is a bug and is shown in full."""


class AnimreconError(Exception):
    """A problem with the user's input: the message names the file and field."""


class ConfigError(AnimreconError):
    """An unknown or ill-typed configuration key."""


class ArtifactError(AnimreconError):
    """A missing, unreadable, corrupt or wrong-schema artifact."""


class ShapeError(AnimreconError, ValueError):
    """An array whose shape or values do not match what a function expects."""
