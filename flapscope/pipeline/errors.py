"""The pipeline's own error."""

from __future__ import annotations


class ProcessingError(ValueError):
    """A session or campaign that cannot be processed; the message says why and what to do."""
