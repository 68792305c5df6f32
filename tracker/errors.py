"""The root of every error a user can cause (bad config, file, input). The CLI prints these
as one clear line; anything else is a bug and keeps its traceback."""


class StatrackError(Exception):
    """An error caused by what the user gave us; its message says what is wrong."""


def yaml_problem(exc: Exception) -> str:
    """A YAML parse error in one line: where it is and what is wrong (PyYAML's own text spans
    several lines and draws the offending one)."""
    mark = getattr(exc, "problem_mark", None)
    problem = " ".join(str(getattr(exc, "problem", None) or exc).split())
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}" if mark is not None else problem
