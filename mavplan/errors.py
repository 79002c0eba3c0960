"""Errors the command line turns into exit statuses.

``InputError`` (exit 2) is bad input: a scenario, a solution file or a command
line option that cannot be used.  It carries one ``Problem`` per thing that is
wrong, each naming the key path, the value found and what was expected, so the
CLI can print one line per problem and no traceback.

``JobError`` (exit 1) is a failure of the job itself: an infeasible plan, a
solver that failed, a link that timed out, an upload that did not verify.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Problem:
    """One thing wrong with the input: where, what was found, what was expected."""

    path: str
    value: Any
    expected: str

    def __str__(self) -> str:
        shown = repr(self.value)
        # a long value keeps its head and its tail: a path's file name is at its end
        limit = 160 if isinstance(self.value, str) else 80
        if len(shown) > limit:
            keep = (limit - 3) // 2
            shown = shown[:keep] + "..." + shown[-keep:]
        where = self.path or "<top>"
        return f"{where}: got {shown}, expected {self.expected}"


class InputError(Exception):
    """Bad input (exit status 2): one or more ``Problem``s."""

    def __init__(self, problems: Iterable[Problem] | Problem, source: str | None = None):
        if isinstance(problems, Problem):
            problems = [problems]
        self.problems: list[Problem] = list(problems)
        self.source = source
        super().__init__(self.render())

    def render(self) -> str:
        prefix = f"{self.source}: " if self.source else ""
        return "\n".join(prefix + str(p) for p in self.problems)


class JobError(Exception):
    """The job failed (exit status 1): solver, infeasible plan, link, verification."""
