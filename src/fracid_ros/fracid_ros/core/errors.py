"""Exceptions of the numerical core; all bad-data errors are ValueError subclasses."""


class FracidError(Exception):
    """Base class of every error the core raises on purpose."""


class InvalidRecordError(FracidError, ValueError):
    """The record (t, u1, u2, y1, y2, relay) cannot be used: the message names the problem."""


class InputTooLargeError(InvalidRecordError):
    """
    A file or a record beyond a size limit, refused before it is read whole.

    ``limit`` says which: ``'bytes'`` (the file's size) or ``'samples'`` (its rows or messages).
    """

    def __init__(self, message: str, limit: str) -> None:
        super().__init__(message)
        self.limit = limit


class InvalidModelError(FracidError, ValueError):
    """A model's coefficients, orders or delay are not valid."""


class IdentificationError(FracidError, ValueError):
    """The data make the identification problem ill-posed (no excitation, too short, ...)."""
