"""The ValueError-family errors selfplay raises for user mistakes (docs/architecture.md#contracts).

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


def missing_package(error: ImportError, package: str) -> bool:
    """Whether ``error`` says the optional ``package`` (a top-level name: "ray", "openvino") is
    not installed, rather than something inside it or inside us failing to import."""
    return error.name is not None and error.name.split(".")[0] == package
