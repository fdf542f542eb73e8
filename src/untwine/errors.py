"""The project's own error type.

Everything that is the user's fault (bad files, bad sizes, unknown names)
raises :class:`UntwineError` with a one-line message; the CLI prints that
line on stderr and exits with status 2, never a traceback.
"""


class UntwineError(Exception):
    """A clear, user-facing error: bad input, unknown name, impossible setting."""


class PhysicsError(UntwineError):
    """The simulation became invalid (NaN or exploding velocities)."""
