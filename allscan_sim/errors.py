"""Exception hierarchy: everything the package raises on purpose is an :class:`AllscanError`.

Domain objects (a scanner spec, a surface, a robot) raise :class:`SpecError` naming their own
field; only the config layer (``scenario``) knows the scenario keys, and it turns a
``SpecError`` into a :class:`ScenarioError` naming the key.
"""

from __future__ import annotations


class AllscanError(Exception):
    """Root of all errors raised by allscan_sim. The message is one line, meant for a user."""


class ScenarioError(AllscanError):
    """A scenario file or value is invalid; the message names the key and what is allowed."""


class SpecError(AllscanError):
    """A domain object was given an impossible value; ``field`` names the attribute."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message


class UnreachablePose(AllscanError):
    """No inverse-kinematics solution within the joint limits exists for a requested pose."""


class ModelError(AllscanError):
    """An MJCF model or part geometry cannot be loaded or composed."""


class ProgramError(AllscanError):
    """A robot program (a FANUC ``.LS`` file, a joints CSV) cannot be read or driven: ``path``,
    ``line`` (1-based, of that file) and what is wrong; the message reads "path:line: message"."""

    def __init__(self, path: str, line: int, message: str):
        super().__init__(f"{path}:{line}: {message}")
        self.path, self.line, self.message = path, line, message

    def __reduce__(self):  # a worker process (a study's point) sends it back whole
        return (type(self), (self.path, self.line, self.message))
