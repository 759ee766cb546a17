"""The exceptions matchfuse raises. Their messages are the command line's:
the file (and line or field) that was wrong and what was expected."""


class MatchfuseError(Exception):
    """Anything matchfuse reports; the command line exits 1 for these."""


class InputError(MatchfuseError, ValueError):
    """A bad argument, file, config field or value (the command line's exit code 2)."""


class FileError(MatchfuseError, OSError):
    """A file could not be read or written (the command line's exit code 2)."""
