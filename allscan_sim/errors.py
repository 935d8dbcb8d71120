"""Exception hierarchy: everything the package raises on purpose is an :class:`AllscanError`."""

from __future__ import annotations


class AllscanError(Exception):
    """Root of all errors raised by allscan_sim. The message is one line, meant for a user."""


class ScenarioError(AllscanError):
    """A scenario file or value is invalid; the message names the key and what is allowed."""


class UnreachablePose(AllscanError):
    """No inverse-kinematics solution within the joint limits exists for a requested pose."""


class ModelError(AllscanError):
    """An MJCF model or part geometry cannot be loaded or composed."""
