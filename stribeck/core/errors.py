"""The exception family of ``core``: every error a user can cause is one of these."""


class StribeckError(Exception):
    """Base of all errors raised on bad input to the project's own code."""


class ParameterError(StribeckError, ValueError):
    """A parameter (gain, weight, rig value) is non-finite, out of range or of the wrong shape."""


class DataError(StribeckError, ValueError):
    """Input data (identification pairs, weights file, recording) is missing or malformed."""
