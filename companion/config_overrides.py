"""KEY=VALUE overrides of a configuration dataclass: the one mechanism the CLI uses to change any
setting (`statrack fly --filter KEY=VALUE`, `--safety KEY=VALUE`). Each value is parsed as the
field's type, and the dataclass's own checks (`__post_init__`) then judge the result, so a bad
setting is refused before anything connects, with the setting named."""

from __future__ import annotations

from dataclasses import fields, replace
from typing import Iterable, TypeVar

T = TypeVar("T")

TRUE, FALSE = ("true", "1", "yes"), ("false", "0", "no")


def with_overrides(config: T, items: Iterable[str], what: str) -> T:
    """`config` with each KEY=VALUE of `items` changed; `what` names the settings in errors
    ("filter", "safety"). An unknown key or an unparseable or refused value is a ValueError."""
    kinds = {f.name: type(getattr(config, f.name)) for f in fields(config)}  # type: ignore[arg-type]
    changes: dict = {}
    for item in items:
        key, sep, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or key not in kinds:
            raise ValueError(f"{what} setting {item!r}: expected KEY=VALUE with KEY one of {', '.join(kinds)}")
        kind = kinds[key]
        try:
            if kind is bool:
                if value.lower() not in TRUE + FALSE:
                    raise ValueError("expected true or false")
                changes[key] = value.lower() in TRUE
            else:
                changes[key] = kind(value)
        except ValueError as exc:
            raise ValueError(f"{what} setting {key}={value!r}: {exc}") from None
    try:
        return replace(config, **changes)  # type: ignore[type-var]
    except ValueError as exc:  # the dataclass's own range checks
        raise ValueError(f"{what} settings {', '.join(items)}: {exc}") from None
