"""The validation kit every config loader shares: what its messages say."""

from __future__ import annotations

import pytest

from vision_rc.config.validate import (
    apply_overrides,
    check_fields,
    check_required,
    check_tables,
    did_you_mean,
    finite,
    get_field,
    number,
)
from vision_rc.errors import ConfigError

FIELDS = {"rc": ("degree", "kp", "r"), "sim": ("mode",), "sim.encoder": ("noise_rad",),
          "service": ("name",)}


def refused(call, *fragments: str) -> str:
    with pytest.raises(ConfigError) as info:
        call()
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in: {message}"
    return message


def test_a_typo_is_answered_with_the_closest_name_by_spelling_or_case() -> None:
    assert did_you_mean(["kP"], ["degree", "kp"]) == " (did you mean 'kp' for 'kP'?)"
    assert did_you_mean(["TS"], ["ts_ns", "Ts"]) == " (did you mean 'Ts' for 'TS'?)"
    assert did_you_mean(["zzz"], ["kp"]) == ""


def test_an_unknown_field_names_the_place_the_guess_and_what_the_table_takes() -> None:
    refused(lambda: check_fields({"kp": 1, "kP": 2}, ("kp", "r"), "f.toml [rc]",
                                 "[rc] takes kp, r"),
            "f.toml [rc]: unknown field(s) ['kP'] (did you mean 'kp' for 'kP'?); "
            "[rc] takes kp, r")
    check_fields({"kp": 1}, ("kp", "r"), "f.toml [rc]")


def test_every_table_subtable_and_array_entry_is_checked() -> None:
    check_tables({"rc": {"kp": 1}, "sim": {"encoder": {"noise_rad": 0.0}},
                  "service": [{"name": "rc"}]}, FIELDS, "f.toml", "a file", arrays=("service",))
    refused(lambda: check_tables({"rcc": {}}, FIELDS, "f.toml", "a file", arrays=("service",)),
            "f.toml: unknown table(s) or field(s) ['rcc'] at the top level (did you mean 'rc'",
            "a file has the tables [rc], [sim], [[service]]")
    refused(lambda: check_tables({"sim": {"encoder": {"noise": 0.0}}}, FIELDS, "f.toml", "a"),
            "f.toml [sim.encoder]: unknown field(s) ['noise']", "[sim.encoder] takes noise_rad")
    refused(lambda: check_tables({"service": [{"name": "rc"}, {"nam": "sim"}]}, FIELDS,
                                 "f.toml", "a", arrays=("service",)),
            "f.toml [[service]] #2: unknown field(s) ['nam'] (did you mean 'name'")


def test_a_value_of_the_wrong_kind_is_refused_and_a_bool_is_no_number() -> None:
    assert get_field({"n": 3}, "n", int, "f [s]") == 3
    assert get_field({}, "n", int, "f [s]", 60) == 60
    refused(lambda: get_field({"n": True}, "n", int, "f [s]"), "f [s]: field 'n' must be int, "
            "got True")
    refused(lambda: get_field({"T": "0.5"}, "T", (int, float), "f [s]"),
            "field 'T' must be int or float, got '0.5'")
    refused(lambda: get_field({}, "urdf", str, "f [robot]"), "f [robot]: missing field 'urdf'")


def test_numbers_are_finite_and_in_range() -> None:
    assert number({"x": 2}, "x", 1.0, "f") == 2.0
    refused(lambda: number({"x": -1}, "x", 1.0, "f [s]", 0.0), "f [s]: x must be a number >= 0")
    refused(lambda: finite({"x": float("nan")}, "x", "f"), "f: x must be a finite number")
    refused(lambda: check_required({"a": 1}, ("a", "b", "c"), "f"), "missing field(s) ['b', 'c']")


def test_overrides_change_a_copy_and_refuse_what_the_file_could_not_hold() -> None:
    data = {"rc": {"kp": 1.0}}
    out = apply_overrides(data, {"rc.kp": 0.5, "sim.mode": "realtime"}, FIELDS, "f")
    assert out == {"rc": {"kp": 0.5}, "sim": {"mode": "realtime"}} and data["rc"]["kp"] == 1.0
    assert apply_overrides(data, {"rc.kp": None}, FIELDS, "f") == {"rc": {}}
    assert apply_overrides(data, {"sim.encoder.noise_rad": 1e-6}, FIELDS, "f")["sim"] == {
        "encoder": {"noise_rad": 1e-6}}
    refused(lambda: apply_overrides(data, {"rc.Kp": 1}, FIELDS, "f"),
            "f: override 'rc.Kp': [rc] has no field 'Kp' (did you mean 'kp' for 'Kp'?)")
    refused(lambda: apply_overrides({"service": []}, {"service.name": "rc"}, FIELDS, "f"),
            "override 'service.name': [service] is not a table")
