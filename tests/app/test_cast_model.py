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
    ("x" * 64, "at most 63 bytes"),
    ("bad\nname", "control or invisible characters"),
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


def test_insert_puts_a_removed_character_back_and_keeps_the_selected_one():
    m = CastModel([CharacterState("A", PALETTE[0]), CharacterState("B", PALETTE[1]),
                   CharacterState("C", PALETTE[2], True)])
    m.select(2)
    m.set_solo(2)
    gone = m.characters[0]
    m.remove(0)
    assert m.names == ("B", "C") and m.current.name == "C" and m.solo == 1
    seen = events(m)
    assert m.insert(0, gone) == 0
    assert m.characters[0] == gone and m.names == ("A", "B", "C")
    assert m.current.name == "C" and m.selected == 2 and m.solo == 2 and m.characters[2].hidden
    assert seen == {"changed": 1, "selected": [2]}
    with pytest.raises(CastModelError, match="already a character named 'B'"):
        m.insert(1, CharacterState("B", PALETTE[3]))
    with pytest.raises(CastModelError, match="#rrggbb"):
        m.insert(1, CharacterState("D", "red"))
    assert m.names == ("A", "B", "C")
    assert m.insert(99, CharacterState("D", PALETTE[3])) == 3 and m.selected == 2  # clipped to the end


def test_the_list_refuses_what_a_project_file_refuses():
    """A name the window accepts is one saving accepts: at most 63 UTF-8 bytes, no ':', not
    another character's after Unicode normalisation and case folding."""
    m = CastModel()
    m.add("Bob")
    for bad, said in (("x" * 64, "at most 63 bytes"), ("\u00e9" * 32, "at most 63 bytes"),
                      ("X:stick_figure", "must not hold ':'"), ("bob", "already a character named 'Bob'"),
                      ("Be\u0301", None)):
        if said is None:
            m.rename(1, "B\u00e9")  # precomposed, then the decomposed spelling of the same name
            with pytest.raises(CastModelError, match="already a character named"):
                m.add(bad)
            continue
        with pytest.raises(CastModelError, match=said):
            m.add(bad)
    m.rename(1, "b\u00e9")  # its own name in another case: a rename, not a clash
    assert m.names == ("A", "b\u00e9")
    assert m.add("y" * 63) == 2


def test_fields_the_list_does_not_show_survive_reset_and_insert():
    m = CastModel()
    m.reset([CharacterState("A", "#d62728"), CharacterState("B", "#1f77b4", extra={"note": "kept"})])
    assert m.characters[1].extra == {"note": "kept"} and m.characters[1] == CharacterState("B", "#1f77b4")
    state = m.characters[1]
    m.remove(1)
    m.insert(1, state)
    assert m.characters[1].extra == {"note": "kept"}
