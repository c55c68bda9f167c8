"""The error every scenario reader raises (kept apart so the current readers can raise it too)."""


class ScenarioError(ValueError):
    """A scenario file or dict is malformed; the message names the field and allowed range."""
