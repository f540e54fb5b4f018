"""The ValueError-family errors selfplay raises for user mistakes (DESIGN.md "Errors").

The CLI prints any ``ValueError`` as one line and exits 2; these subclasses let callers and tests
tell the kinds apart. Every message says what was expected and what arrived, on one line.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A bad training configuration: unknown key, malformed override, wrong type, out of range."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, unreadable, not ours, other version or game."""


class ReplayError(ValueError):
    """A replay buffer file that cannot be used, or positions that do not fit the buffer."""
