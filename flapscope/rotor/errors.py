"""The typed failure of every rotor and analysis fit: a fit that cannot be trusted says why."""

from __future__ import annotations


class FitError(ValueError):
    """A fit or estimator that cannot give a trustworthy answer.

    ``reason`` is a short, stable code a program can test (``"too_few_points"``,
    ``"ill_conditioned"``, ``"degenerate"``, ``"short_arc"``, ``"too_many_rejected"``,
    ``"incomplete_series"``, ``"no_reference"``, ``"no_convergence"``); the message says
    what was found and what would fix it.
    """

    def __init__(self, reason: str, message: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {message}")
