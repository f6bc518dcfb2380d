"""Error types shared by the whole project.

``InputError`` marks bad user input (missing file, corrupt image, NaN depth, ...): the CLI
prints its message without a traceback and exits with status 2.
"""


class InputError(ValueError):
    """Bad input that the user can fix; the message names the problem and the file."""


def is_count(value: object, lo: int, hi: int) -> bool:
    """Whether ``value`` is an int (a bool is not) within ``lo..hi``."""
    return not isinstance(value, bool) and isinstance(value, int) and lo <= value <= hi


class DetectionFailure(RuntimeError):
    """Perception ran but found no usable grasp; ``reason`` is a short machine-readable tag."""

    def __init__(self, reason: str, message: str = "") -> None:
        super().__init__(message or reason)
        self.reason = reason
