"""Print a pip constraints file that pins every dependency in pyproject.toml at its lower bound.

`make test-floors` installs the project against this file, so each `>=X` in pyproject.toml is a
version the fast tests have run on. A bound that is not a released version (say `>=1.2` where
only 1.2.1 exists) makes that install fail, which is the point: the floor must be installable.

Usage: python .ci/floor_constraints.py [pyproject.toml] > constraints-floors.txt
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

try:
    import tomllib
except ImportError:  # Python 3.10
    import tomli as tomllib

REQUIREMENT = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*?)\s*(;.*)?$")


def floors(pyproject: Path) -> list[str]:
    project = tomllib.loads(pyproject.read_text())["project"]
    requirements = list(project.get("dependencies", []))
    for extra in project.get("optional-dependencies", {}).values():
        requirements += extra
    lines = []
    for requirement in requirements:
        match = REQUIREMENT.match(requirement)
        if match is None:
            raise SystemExit(f"cannot parse requirement {requirement!r}")
        name, specifiers = match.group(1), match.group(3)
        lower = [s.strip()[2:].strip() for s in specifiers.split(",") if s.strip().startswith(">=")]
        if len(lower) != 1:
            raise SystemExit(f"{requirement!r} needs exactly one '>=' lower bound to be tested at it")
        lines.append(f"{name}=={lower[0]}")
    return lines


if __name__ == "__main__":
    path = Path(sys.argv[1] if len(sys.argv) > 1 else "pyproject.toml")
    print(f"# generated from {path.name} by .ci/floor_constraints.py: every dependency at its lower bound")
    print("\n".join(floors(path)))
