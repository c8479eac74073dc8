"""The presets registry: every entry is frozen, named, JSON-safe and rebuilt by from_dict."""

from __future__ import annotations

import dataclasses
import json

import pytest

from efb_pin.presets import PRESETS, get_preset


ENTRIES = [(kind, name) for kind, entries in PRESETS.items() for name in entries]


@pytest.mark.parametrize("kind,name", ENTRIES)
def test_every_preset_is_frozen_and_round_trips(kind, name):
    entry = get_preset(kind, name)
    assert dataclasses.is_dataclass(entry)
    field = dataclasses.fields(entry)[0].name
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(entry, field, getattr(entry, field))
    d = entry.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d  # JSON-safe as it is
    again = type(entry).from_dict(json.loads(json.dumps(d)))
    assert type(again) is type(entry) and again.to_dict() == d
    if hasattr(entry, "name"):
        assert entry.name == name
    with pytest.raises(ValueError, match="unknown"):
        type(entry).from_dict({**d, "no_such_setting": 1})


def test_the_defaults_are_the_presets():
    """What the library uses when nothing is said is what the registry names."""
    from efb_pin.collect import CollectionSetup
    from efb_pin.dynamics import Whiteboard
    from efb_pin.presets import BoardSettings, OperatorStyle, Recipe
    from efb_pin.run_settings import RunSettings

    setup = CollectionSetup()
    assert setup.gains is get_preset("gains", "crane_x7_rig")
    assert setup.style == get_preset("operator_style", "careful") == OperatorStyle()
    assert Whiteboard().to_dict() == get_preset("board", "horizontal").to_dict()
    assert Whiteboard().to_dict() == setup.board.to_dict() == BoardSettings().to_dict()
    assert Recipe() == get_preset("recipe", "paper")
    assert RunSettings() == get_preset("run", "paper")
    # a board rebuilt from a recording's meta is the same board
    assert Whiteboard.from_dict(setup.board.summary()).to_dict() == setup.board.to_dict()
