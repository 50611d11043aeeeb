"""The one family of a user's mistakes: a bad config value, map, checkpoint, trace, task file or port.

Each area's error (``ConfigError``, ``LayoutError``, ``CheckpointError``, ``ShiftError``, ``TraceError``,
``LiveError``, ``CurveError``) derives from ``UserError`` and keeps its builtin base (``ValueError`` or
``RuntimeError``), so that ``except ValueError`` still catches it. Every entry point catches ``UserError``
alone and prints its message as one line, with no traceback; anything else is a bug and keeps its traceback.
"""


class UserError(Exception):
    """A mistake in what the user gave (a file, a key, a value); the message names it."""
