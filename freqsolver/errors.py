"""Typed errors for bad input.

Every check that rejects user input raises :class:`ModelInputError`, a
``ValueError`` whose message names the field, the value given and what is
allowed. The command-line tools turn it into exit code 2 with that message.
"""

from __future__ import annotations

__all__ = ["ModelInputError"]


class ModelInputError(ValueError):
    """Invalid model input (parameter file, override, speed or frequency grid).

    Parameters
    ----------
    field : str
        Dotted name of the offending input, e.g. ``"track.fastener.k"`` or ``"f"``.
    value : object
        The value that was given.
    allowed : str
        Plain-language statement of what is allowed.
    """

    def __init__(self, field: str, value: object, allowed: str):
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r}: {allowed}")
