"""Errors of the grader (instructor-only), rooted at :class:`labkit.errors.LabkitError`.

``python -m autograder`` turns any :class:`GraderError` into one line on
stderr and exit status 2.
"""

from __future__ import annotations

from labkit.errors import LabkitError

__all__ = ["ContractError", "GraderError", "SandboxUnavailable", "WorkerLost"]


class GraderError(LabkitError):
    """Base class of every error the grader raises on purpose."""


class ContractError(GraderError, ValueError):
    """``contract.json`` contradicts itself (points, notebooks, hours, check kinds, uses)."""


class SandboxUnavailable(GraderError):
    """bubblewrap cannot run here: the message says why and what to do."""


class WorkerLost(GraderError):
    """A process running student code stopped answering: it hung, died, flooded or sent junk."""
