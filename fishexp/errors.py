"""Exceptions that the command line turns into exit codes (SPEC §6b)."""

from __future__ import annotations


class FishexpError(Exception):
    """Base class of the errors fishexp reports without a traceback."""

    exit_code = 1


class InputError(FishexpError):
    """Invalid input: usage, spec, missing or malformed file (exit code 2).

    ``problems`` holds one line per problem, already formatted as ``FILE:LINE: key.path: message``.
    """

    exit_code = 2

    def __init__(self, problems: str | list[str]) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        super().__init__("\n".join(self.problems))


class ComputationError(FishexpError):
    """The computation failed (exit code 1); the run directory records why.

    ``partial`` holds what was reached before the failure, when there is something to keep
    (e.g. the planner's last good iterate)."""

    exit_code = 1

    def __init__(self, message: str, partial: object = None) -> None:
        super().__init__(message)
        self.partial = partial
