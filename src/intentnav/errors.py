"""Domain exceptions. The CLI prints their message as one line and exits with status 2."""


def one_line(text: str, limit: int = 300) -> str:
    """``text`` (e.g. a library's message) on one line, at most ``limit`` characters."""
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[: limit - 3] + "..."


class IntentNavError(Exception):
    """Base class of every error that intentnav reports to a user without a traceback."""


class DataError(IntentNavError):
    """Input data is missing, malformed or unusable (the message names the file and line)."""


class CheckpointError(IntentNavError):
    """A checkpoint cannot be read or does not fit the requested configuration."""


class ConfigError(IntentNavError):
    """An invalid option or configuration value."""


class OutputError(IntentNavError):
    """An output cannot be written (no permission, a file in the way, a full disk)."""


class Interrupted(KeyboardInterrupt):
    """A run stopped on SIGINT or SIGTERM after saving what it had finished (``signum``)."""

    def __init__(self, signum: int, message: str) -> None:
        super().__init__(message)
        self.signum = signum

    def __reduce__(self) -> tuple[type, tuple[int, str]]:
        # A worker process hands it to its parent pickled (Ctrl-C stops both).
        return type(self), (self.signum, str(self))
