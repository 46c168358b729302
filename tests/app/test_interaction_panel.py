"""Measurements between two characters in the window: the model and the Interactions panel.

On tests/_two_people.py's scene (two CMU walks meeting about 1 s in), the panel's results must be
exactly :func:`sketchanim.core.cast.measure`'s (distance, closing speed, contacts), its contact
table must list every contact, and ``contacts_changed`` must carry their intervals (what the
timeline's ``set_contacts`` takes). A spec naming a character the scene lacks is kept, not
measured, and said. Screenshot: tests/screenshots/cast_interactions.png.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pytestqt")

from _cast_scene import two_people_cast  # noqa: E402  (tests/app is on sys.path)


@pytest.fixture(scope="module")
def two_people(tmp_path_factory):
    from _two_people import two_people_db

    d = tmp_path_factory.mktemp("two_people_i")
    cast, _tls, specs = two_people_cast(two_people_db(d / "two_people.sqlite"), d)
    return cast, specs


def test_model_measures_what_core_measures(two_people):
    from sketchanim.app.models.interaction_model import InteractionModel
    from sketchanim.core.cast import ANY_JOINT, DEFAULT_CONTACT_M, MeasurementSpec, measure

    cast, specs = two_people
    m = InteractionModel()
    seen = []
    m.contacts_changed.connect(seen.append)
    m.set_cast(cast)
    # no spec stated: the default, nearest joints under 10 cm
    assert m.using_defaults
    assert m.measured_specs() == (MeasurementSpec("A", ANY_JOINT, "B", ANY_JOINT, DEFAULT_CONTACT_M),)
    m.set_specs(specs)
    assert m.measured_specs() == specs and not m.skipped
    want = [measure(cast, s) for s in specs]
    for got, ref in zip(m.interactions, want):
        assert got.contacts == ref.contacts and len(ref.contacts) >= 1
        np.testing.assert_array_equal(got.distance, ref.distance)
        np.testing.assert_array_equal(got.closing_speed, ref.closing_speed)
    intervals = sorted((c.start_s, c.end_s) for r in want for c in r.contacts)
    assert m.contacts() == intervals and seen[-1] == intervals
    # the pelvises meet: under 30 cm about 0.9-1.2 s into the scene
    (c,) = want[0].contacts
    assert 0.8 < c.start_s < c.end_s < 1.3 and c.joints == ("pelvis", "pelvis")

    # a spec naming a character the scene lacks (hidden, or no blocks): kept, not measured
    ghost = MeasurementSpec("C", "head", "A", "head", 0.2)
    m.add(ghost)
    assert m.specs[-1] == ghost and m.measured_specs() == specs
    assert m.skipped[0][0] == ghost and "C is not in the scene" in m.skipped[0][1]
    assert m.add(ghost) == len(specs)  # not added twice
    m.remove(len(specs))
    assert m.specs == specs

    m.set_cast(None)
    assert m.interactions == () and m.contacts() == [] and seen[-1] == []


def test_panel_plots_and_lists_the_contacts(qtbot, two_people, screenshots):
    from sketchanim.app.interaction_panel import InteractionPanel
    from sketchanim.core.cast import measure

    cast, specs = two_people
    panel = InteractionPanel()
    qtbot.addWidget(panel)
    panel.resize(900, 560)
    panel.show()
    assert "two characters" in panel.status.text()
    panel.set_specs(specs)
    with qtbot.waitSignal(panel.contacts_changed, timeout=1000) as sig:
        panel.set_cast(cast)
    want = [measure(cast, s) for s in specs]
    contacts = [c for r in want for c in r.contacts]
    assert sig.args[0] == sorted((c.start_s, c.end_s) for c in contacts)
    assert [i.contacts for i in panel.interactions()] == [r.contacts for r in want]
    # the table: one row per contact, its numbers the core's
    rows = panel.contact_rows()
    assert panel.contact_table.topLevelItemCount() == len(rows) == len(contacts)
    for row, c in zip(rows, contacts):
        assert row[1] == f"{c.first_frame}-{c.last_frame}"
        assert float(row[2]) == pytest.approx(c.start_s, abs=5e-4) and float(row[3]) == pytest.approx(c.end_s, abs=5e-4)
        assert float(row[4]) == pytest.approx(c.min_distance_m * 100, abs=0.05)
        assert row[6] == " - ".join(c.joints)
    assert panel.measurements.count() == len(specs)
    assert panel.plot.interaction is panel.interactions()[0]

    # the plot maps scene time to x and back; a click reports the time under it
    x = panel.plot.time_to_x(1.0)
    assert panel.plot.x_to_time(x) == pytest.approx(1.0)
    from PyQt6.QtCore import QPoint, Qt

    with qtbot.waitSignal(panel.time_clicked, timeout=1000) as sig:
        qtbot.mouseClick(panel.plot, Qt.MouseButton.LeftButton, pos=QPoint(int(round(x)), 60))
    assert sig.args[0] == pytest.approx(1.0, abs=2 * (cast.end_s - cast.start_s) / panel.plot.width())

    # the picker: A r_hand to B head under 30 cm, added and removed again
    panel.joint_a.setCurrentText("r_hand")
    panel.joint_b.setCurrentText("head")
    panel.threshold.setValue(30.0)
    with qtbot.waitSignal(panel.specs_changed, timeout=1000):
        assert panel.add_from_picker()
    new = panel.specs()[-1]
    assert (new.a, new.joint_a, new.b, new.joint_b, new.threshold_m) == ("A", "r_hand", "B", "head", 0.3)
    assert panel.measurements.currentRow() == len(specs)
    assert panel.plot.interaction.spec == new
    assert panel.interactions()[-1].contacts == measure(cast, new).contacts
    # the same joint of the same character: refused with the reason, nothing added
    panel.char_b.setCurrentText("A")
    panel.joint_b.setCurrentText("r_hand")
    assert not panel.add_from_picker() and "to itself" in panel.status.text()
    assert panel.remove_current() and panel.specs() == specs

    panel.char_b.setCurrentText("B")
    panel.joint_b.setCurrentText("head")
    panel.measurements.setCurrentRow(0)
    panel.set_time(1.05)
    qtbot.wait(20)
    panel.grab().save(str(screenshots / "cast_interactions.png"))

    # the defaults are kept as stated specs by the first Add
    fresh = InteractionPanel()
    qtbot.addWidget(fresh)
    fresh.set_cast(cast)
    assert fresh.model.using_defaults and "(default)" in fresh.measurements.item(0).text()
    assert not fresh.remove_button.isEnabled()
    fresh.joint_a.setCurrentText("head")
    assert fresh.add_from_picker()
    assert len(fresh.specs()) == 2 and fresh.specs()[0].joint_a == "any"
