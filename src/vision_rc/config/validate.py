"""The one validation kit for the project's TOML and YAML files.

Every message names the file (``where``), the field, what was wrong and what would be
right; an unknown field is refused with the closest known name, since a typo would
otherwise fall back to a default without a word.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any

from vision_rc.errors import ConfigError


def _get(table: dict[str, Any], key: str, kind: type | tuple[type, ...], where: str,
         default: Any = ...) -> Any:
    if key not in table:
        if default is ...:
            raise ConfigError(f"{where}: missing field {key!r}")
        return default
    value = table[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    names = {int: "int", float: "float", str: "str", list: "list", bool: "bool"}
    want = " or ".join(names.get(k, k.__name__) for k in kinds)
    if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kind):
        raise ConfigError(f"{where}: field {key!r} must be {want}, got {value!r}")
    return value


def _did_you_mean(unknown: list[str], known: Iterable[str]) -> str:
    """`` (did you mean 'kp'?)`` for the first unknown name with a close known one."""
    for name in unknown:
        close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
        if not close:
            close = [k for k in known if k.lower() == name.lower()]
        if close:
            return f" (did you mean {close[0]!r} for {name!r}?)"
    return ""


