"""What is wrong with a tree: located problems, collected and raised together."""

from __future__ import annotations

from dataclasses import dataclass

from qdgrasp.errors import ConfigError
from qdgrasp.yamlio import LineMap, Loc, dotted


@dataclass(frozen=True)
class Problem:
    file: str | None
    line: int | None
    field: str | None
    message: str

    def __str__(self) -> str:
        return str(ConfigError(self.message, file=self.file, line=self.line, field=self.field))


class TreeValidationError(ConfigError):
    """Every problem found in a tree; located (file, line, field) at the first, the others listed after it."""

    def __init__(self, problems: list[Problem]):
        self.problems = problems
        first = problems[0]
        message = first.message
        if len(problems) > 1:
            message += f"\n({len(problems) - 1} more problem(s))\n" + "\n".join(f"  {p}" for p in problems[1:])
        super().__init__(message, file=first.file, line=first.line, field=first.field)


class Problems:
    """The problems found so far, each once, in the order found (sorted by file and line when raised)."""

    def __init__(self) -> None:
        self.problems: list[Problem] = []

    def err(self, lines: LineMap, loc: Loc, message: str, line_of: Loc | None = None) -> None:
        """Record a problem at ``loc`` (the field path), on the line of ``line_of`` when given."""
        problem = Problem(lines.file, lines.line(line_of or loc), dotted(loc) or None, message)
        if problem not in self.problems:
            self.problems.append(problem)

    def add(self, error: ConfigError) -> None:
        """A ConfigError raised by the YAML reader, as a problem."""
        prefix = str(ConfigError("", file=error.file, line=error.line, field=error.field))
        self.problems.append(Problem(error.file, error.line, error.field, str(error).removeprefix(prefix)))

    def raise_if_any(self) -> None:
        if self.problems:
            files = list(dict.fromkeys(p.file for p in self.problems))
            raise TreeValidationError(sorted(self.problems, key=lambda p: (files.index(p.file), p.line or 0)))
