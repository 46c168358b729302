"""CastModel without Qt: names (unique, non-empty, refused with a message), colours, hidden /
solo rules, selection and removal (never the last character)."""

from __future__ import annotations

import pytest

from sketchanim.app.models.cast_model import PALETTE, CastModel, CastModelError, CharacterState


def events(m: CastModel) -> dict:
    seen = {"changed": 0, "selected": []}
    m.changed.connect(lambda: seen.__setitem__("changed", seen["changed"] + 1))
    m.selection_changed.connect(seen["selected"].append)
    return seen


def test_default_is_one_character_a_in_the_first_colour():
    m = CastModel()
    assert m.characters == (CharacterState("A", PALETTE[0], False),)
    assert m.selected == 0 and m.solo is None and not m.several and m.visible(0)


def test_add_names_and_colours_in_turn_and_does_not_select():
    m = CastModel()
    seen = events(m)
    assert m.add() == 1 and m.add() == 2
    assert m.names == ("A", "B", "C")
    assert [c.colour for c in m.characters] == list(PALETTE[:3])
    assert m.selected == 0 and seen["selected"] == [] and seen["changed"] == 2
    assert m.add("Driver", "#00FF00") == 3 and m.characters[3].colour == "#00ff00"
    m.rename(1, "A2")
    assert m.next_name() == "B"


@pytest.mark.parametrize("name, why", [
    ("A", "already a character named 'A'"),
    ("   ", "needs a name"),
    ("", "needs a name"),
    ("x" * 65, "at most 64"),
    ("bad\nname", "control characters"),
    (7, "must be text"),
])
def test_bad_names_are_refused_and_change_nothing(name, why):
    m = CastModel()
    m.add("B")
    seen = events(m)
    with pytest.raises(CastModelError, match=why):
        m.rename(1, name)
    with pytest.raises(CastModelError, match=why):
        m.add(name)
    assert m.names == ("A", "B") and seen["changed"] == 0


def test_rename_strips_and_same_name_is_no_change():
    m = CastModel()
    seen = events(m)
    m.rename(0, "A")
    assert seen["changed"] == 0
    m.rename(0, "  Victim ")
    assert m.names == ("Victim",) and seen["changed"] == 1
    assert m.index("Victim") == 0
    with pytest.raises(CastModelError, match="no character named 'A'"):
        m.index("A")


@pytest.mark.parametrize("colour", ["red", "#12345", "#1234567", "#gggggg", None])
def test_bad_colours_are_refused(colour):
    m = CastModel()
    with pytest.raises(CastModelError, match="#rrggbb"):
        m.set_colour(0, colour)
    assert m.characters[0].colour == PALETTE[0]


def test_hidden_and_solo_rules():
    m = CastModel()
    m.add(), m.add()
    m.set_hidden(1, True)
    assert [m.visible(i) for i in range(3)] == [True, False, True]
    m.set_solo(2)
    assert [m.visible(i) for i in range(3)] == [False, False, True]
    m.set_solo(1)  # a hidden character made solo is shown alone
    assert [m.visible(i) for i in range(3)] == [False, True, False]
    m.set_solo(None)
    assert [m.visible(i) for i in range(3)] == [True, False, True]
    with pytest.raises(CastModelError, match="no character 3"):
        m.set_solo(3)
    with pytest.raises(CastModelError, match="no character True"):
        m.visible(True)


def test_select_and_remove_keep_the_selected_character():
    m = CastModel()
    m.add(), m.add()  # A B C
    seen = events(m)
    m.select(2)
    assert seen["selected"] == [2]
    m.select(2)
    assert seen["selected"] == [2]
    m.remove(0)  # C stays selected at its new index
    assert m.names == ("B", "C") and m.selected == 1 and m.current.name == "C"
    m.remove(1)  # the selected one removed: the one before is selected
    assert m.names == ("B",) and m.selected == 0
    with pytest.raises(CastModelError, match="at least one character"):
        m.remove(0)
    assert m.names == ("B",)


def test_remove_moves_solo_with_its_character():
    m = CastModel()
    m.add(), m.add()
    m.set_solo(2)
    m.remove(1)
    assert m.solo == 1 and m.names[m.solo] == "C"
    m.remove(1)
    assert m.solo is None


def test_reset_refuses_duplicate_names():
    m = CastModel()
    with pytest.raises(CastModelError, match="two characters are named 'B'"):
        m.reset([CharacterState("B", "#000000"), CharacterState("B", "#111111")])
    m.reset([CharacterState("P", "#000000"), CharacterState("Q", "#111111", True)])
    assert m.names == ("P", "Q") and m.selected == 0 and not m.visible(1)
