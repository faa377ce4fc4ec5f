"""The one validation kit for the project's TOML and YAML files.

Every loader in :mod:`vision_rc.config` (and :mod:`vision_rc.sim.truth`) reads its file
with :func:`read_toml` / :func:`read_yaml`, refuses names it does not know with
:func:`check_tables` / :func:`check_fields`, and takes each value with :func:`get_field`,
:func:`number` or :func:`finite_vector`. Every message names the file (``where``), the
field, what was wrong and what would be right; an unknown name is refused with the
closest known one (:func:`did_you_mean`), since a typo would otherwise fall back to a
default without a word. :func:`apply_overrides` changes a parsed TOML document by
``"table.field"`` keys, checked against the same tables, so that code and tests change a
file's values without editing its text.
"""

from __future__ import annotations

import copy
import difflib
import math
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from vision_rc.errors import ConfigError

__all__ = [
    "REQUIRED",
    "apply_overrides",
    "check_fields",
    "check_required",
    "check_tables",
    "did_you_mean",
    "finite",
    "finite_vector",
    "get_field",
    "number",
    "read_toml",
    "read_yaml",
    "table",
]

#: the ``default`` of :func:`get_field` for a field the file must hold
REQUIRED: Any = ...

_KIND_NAMES = {int: "int", float: "float", str: "str", list: "list", bool: "bool",
               dict: "table", type(None): "null"}


def read_toml(path: Path, what: str = "") -> dict[str, Any]:
    """Parse a TOML file; ``what`` names it in a read error (``"the launch file"``)."""
    try:
        return tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read{' ' + what if what else ''}: "
                          f"{exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def read_yaml(path: Path) -> Any:
    """Parse a YAML file (``safe_load``)."""
    try:
        return yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from exc


def did_you_mean(unknown: Sequence[str], known: Iterable[str]) -> str:
    """`` (did you mean 'kp' for 'kP'?)`` for the first unknown name with a close known
    one (by spelling, or by case), else ``""``."""
    names = [str(k) for k in known]
    for name in unknown:
        close = difflib.get_close_matches(str(name), names, n=1, cutoff=0.6)
        if not close:
            close = [k for k in names if k.lower() == str(name).lower()]
        if close:
            return f" (did you mean {close[0]!r} for {name!r}?)"
    return ""


def check_fields(table_: Mapping[str, Any], known: Iterable[str], where: str,
                 expected: str | None = None) -> None:
    """Refuse a field of ``table_`` not in ``known``, with the closest known name and
    ``expected`` (what the table takes; default: the known names)."""
    names = list(known)
    unknown = sorted(str(k) for k in table_ if k not in names)
    if unknown:
        raise ConfigError(f"{where}: unknown field(s) {unknown}"
                          f"{did_you_mean(unknown, names)}; "
                          f"{expected or 'known: ' + ', '.join(names)}")


def check_tables(data: Mapping[str, Any], fields: Mapping[str, Iterable[str]], where: str,
                 what: str, arrays: Iterable[str] = ()) -> None:
    """Refuse a top-level name of a TOML document ``what`` (``"a cell file"``) that is
    not a table of ``fields``, and in each table a field it does not take.

    ``fields`` maps a table name to its fields; ``"sim.encoder"`` is the subtable
    ``[sim.encoder]`` (``encoder`` is then a field of ``[sim]``). The tables named in
    ``arrays`` are arrays of tables (``[[service]]``): each entry is checked.
    """
    arrays = set(arrays)
    top = [t for t in fields if "." not in t]
    unknown = sorted(k for k in data if k not in top)
    if unknown:
        listed = ", ".join(f"[[{t}]]" if t in arrays else f"[{t}]" for t in top)
        raise ConfigError(f"{where}: unknown table(s) or field(s) {unknown} at the top "
                          f"level{did_you_mean(unknown, top)}; {what} has the tables {listed}")
    for name, value in data.items():
        if name in arrays and isinstance(value, list):
            for i, entry in enumerate(value):
                if isinstance(entry, dict):
                    _check_table_fields(entry, name, fields, f"{where} [[{name}]] #{i + 1}")
        elif isinstance(value, dict):
            _check_table_fields(value, name, fields, f"{where} [{name}]")


def _check_table_fields(entry: Mapping[str, Any], name: str,
                        fields: Mapping[str, Iterable[str]], where: str) -> None:
    subtables = [t.split(".", 1)[1] for t in fields if t.startswith(name + ".")]
    known = list(fields[name])
    check_fields(entry, known + [s for s in subtables if s not in known], where,
                 f"[{name}] takes {', '.join(known)}")
    for sub in subtables:
        value = entry.get(sub)
        if isinstance(value, dict):
            _check_table_fields(value, f"{name}.{sub}", fields,
                                where.rsplit(" [", 1)[0] + f" [{name}.{sub}]")


def check_required(table_: Mapping[str, Any], keys: Iterable[str], where: str) -> None:
    """Refuse ``table_`` unless it holds every field of ``keys`` (all missing ones named)."""
    missing = [k for k in keys if k not in table_]
    if missing:
        raise ConfigError(f"{where}: missing field(s) {missing}")


def table(data: Mapping[str, Any], name: str, where: str) -> dict[str, Any]:
    """``data[name]`` as a table (``{}`` when absent)."""
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: [{name}] must be a table, got {value!r}")
    return value


def get_field(table_: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str,
          default: Any = REQUIRED) -> Any:
    """``table_[key]`` if it is of ``kind`` (a bool is no int), ``default`` when absent;
    a :data:`REQUIRED` field that is absent is refused."""
    if key not in table_:
        if default is REQUIRED:
            raise ConfigError(f"{where}: missing field {key!r}")
        return default
    value = table_[key]
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
        want = " or ".join(_KIND_NAMES.get(k, k.__name__) for k in kinds)
        raise ConfigError(f"{where}: field {key!r} must be {want}, got {value!r}")
    return value


def number(table_: Mapping[str, Any], key: str, default: float, where: str,
           minimum: float = 0.0) -> float:
    """A finite number ``>= minimum`` (``default`` when absent)."""
    value = float(get_field(table_, key, (int, float), where, default))
    if not (math.isfinite(value) and value >= minimum):
        raise ConfigError(f"{where}: {key} must be a number >= {minimum}, got {value}")
    return value


def finite(table_: Mapping[str, Any], key: str, where: str, default: Any = REQUIRED) -> float:
    """A finite number (``default`` when absent; :data:`REQUIRED`: it must be there)."""
    if key not in table_ and default is REQUIRED:
        raise ConfigError(f"{where}: missing field {key!r}")
    value = table_.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{where}: {key} must be a finite number, got {value!r}")
    return float(value)


def finite_vector(value: Any, size: int, where: str, name: str) -> NDArray[np.float64]:
    """``value`` as ``size`` finite numbers."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {name} must be a list of {size} numbers, got "
                          f"{value!r}") from exc
    if arr.shape != (size,):
        raise ConfigError(f"{where}: {name} must be a list of {size} numbers, got "
                          f"{value!r}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: {name} must be finite, got {value!r}")
    return arr


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any],
                    fields: Mapping[str, Iterable[str]], where: str) -> dict[str, Any]:
    """A copy of the parsed document ``data`` with ``overrides`` applied.

    A key ``"table.field"`` sets one field of a table (``"rc.kp"``); a key naming an
    array of tables (``"service"``) replaces the whole array. ``None`` removes the field
    (its default applies); a :class:`~pathlib.Path` is written as its string. Keys are
    checked against ``fields`` (as :func:`check_tables` takes them) and refused with the
    closest known one; the values are checked by the loader, as if the file held them.
    """
    out = copy.deepcopy(dict(data))
    top = [t for t in fields if "." not in t]
    for key, value in overrides.items():
        if isinstance(value, os.PathLike):
            value = os.fspath(value)
        name, _, leaf = key.rpartition(".")
        if not name:
            if key not in top or not isinstance(value, list | type(None)):
                dotted = [f"{t}.{f}" for t in top for f in fields[t]]
                same = [d for d in dotted if d.endswith(f".{key}")]
                hint = f" (did you mean {same[0]!r}?)" if same else did_you_mean([key], dotted)
                raise ConfigError(f"{where}: override {key!r} is not 'table.field'{hint}; "
                                  "only an array of tables is replaced whole (a list of "
                                  "tables)")
            _set(out, key, value)
            continue
        if name not in fields:
            raise ConfigError(f"{where}: override {key!r}: no table [{name}]"
                              f"{did_you_mean([name], fields)}; the tables are "
                              f"{', '.join(f'[{t}]' for t in fields)}")
        known = list(fields[name])
        if leaf not in known:
            raise ConfigError(f"{where}: override {key!r}: [{name}] has no field {leaf!r}"
                              f"{did_you_mean([leaf], known)}; [{name}] takes "
                              f"{', '.join(known)}")
        node = out
        for part in name.split("."):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"{where}: override {key!r}: [{name}] is not a table in "
                                  "the file")
            node = child
        _set(node, leaf, value)
    return out


def _set(node: dict[str, Any], key: str, value: Any) -> None:
    if value is None:
        node.pop(key, None)
    else:
        node[key] = value
