"""Field coercion: str, Literal and every member of a Union, each refused value a ConfigError naming
the field and what it allows (in Python and through the CLI's flags)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pytest

from uav_marl.cli import parse
from uav_marl.config import ConfigError
from uav_marl.config.fields import Section, bounded


@dataclass(frozen=True)
class Toy(Section):
    """A section with a field of each kind the coercion handles."""

    section = "toy"
    name: str = "auto"
    """A free-form name."""
    mode: Literal["fast", "exact"] = "fast"
    """A choice."""
    ent_coef: float | Literal["auto"] = bounded("auto", gt=0.0)
    """A positive number, or 'auto'."""
    limit: int | None = bounded(None, ge=1)
    """An integer of at least 1, or None."""
    label: int | str | None = None
    """An integer, a string, or None."""


@pytest.mark.parametrize(("given", "field", "value"), [
    ({"name": "x"}, "name", "x"),
    ({"name": np.str_("x")}, "name", "x"),
    ({"mode": "exact"}, "mode", "exact"),
    ({"ent_coef": 0.5}, "ent_coef", 0.5),
    ({"ent_coef": 2}, "ent_coef", 2.0),
    ({"ent_coef": "auto"}, "ent_coef", "auto"),
    ({"limit": 3}, "limit", 3),
    ({"limit": None}, "limit", None),
    ({"label": 7}, "label", 7),
    ({"label": "seven"}, "label", "seven"),
    ({"label": None}, "label", None),
])
def test_every_union_member_and_str_are_accepted(given, field, value):
    got = getattr(Toy(**given), field)
    assert got == value and type(got) is type(value)


@pytest.mark.parametrize(("given", "message"), [
    ({"name": 3}, "toy.name: got 3; expected a string"),
    ({"name": None}, "toy.name: got None; expected a string"),
    ({"mode": "slow"}, "toy.mode: got 'slow'; allowed: 'fast', 'exact'"),
    ({"ent_coef": -1.0}, "toy.ent_coef: got -1.0; allowed: a finite number > 0 or 'auto'"),
    ({"ent_coef": "autox"}, "toy.ent_coef: got 'autox'; allowed: a finite number > 0 or 'auto'"),
    ({"ent_coef": None}, "toy.ent_coef: got None; allowed: a finite number > 0 or 'auto'"),
    ({"ent_coef": True}, "toy.ent_coef: got True; allowed: a finite number > 0 or 'auto'"),
    ({"limit": 0}, "toy.limit: got 0; allowed: an integer >= 1"),  # one type and None: that type's message
    ({"limit": "3"}, "toy.limit: got '3'; expected an integer >= 1"),
    ({"label": 1.5}, "toy.label: got 1.5; allowed: an integer or a string or null"),
])
def test_a_refused_value_is_a_config_error_naming_the_field_and_what_it_allows(given, message):
    with pytest.raises(ConfigError) as err:
        Toy(**given)
    assert str(err.value) == message


@dataclass
class ToyCommand:
    """A command over the toy section."""

    toy: Toy


@pytest.mark.parametrize(("argv", "expected"), [
    (["--toy.ent-coef", "0.25", "--toy.name", "run"], Toy(ent_coef=0.25, name="run")),
    (["--toy.ent-coef", "auto", "--toy.label", "7"], Toy(label=7)),
    (["--toy.label", "seven", "--toy.limit", "None"], Toy(label="seven")),
])
def test_the_cli_flags_coerce_every_union_member(argv, expected):
    assert parse(ToyCommand, argv, "toy").toy == expected


@pytest.mark.parametrize(("argv", "message"), [
    (["--toy.ent-coef", "-1"], "toy.ent_coef: got -1.0; allowed: a finite number > 0 or 'auto'"),
    (["--toy.limit", "0"], "toy.limit: got 0; allowed: an integer >= 1"),
    (["--toy.mode", "slow"], "--toy.mode: got 'slow'; allowed: fast, exact"),
])
def test_a_refused_cli_flag_is_one_line_and_exit_code_2(argv, message, capsys):
    with pytest.raises(SystemExit) as done:
        parse(ToyCommand, argv, "toy")
    assert done.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err
