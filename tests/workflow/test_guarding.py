"""Which sensing presses the item on: ``closed`` (the default) and its alias ``guarded``; only
``open`` neither looks nor presses."""

from types import SimpleNamespace

import pytest
from hrcc_server.workflow.engine import Sensing, WorkflowSettings
from hrcc_server.workflow.guarding import Guarding


class ForceDriver:
    """A driver with a force/torque path (what ``Guarding`` asks of one)."""

    def guarded_place(self, guard, approval):  # pragma: no cover - never called here
        raise AssertionError("not reached")


@pytest.mark.parametrize("sensing, looks, presses", [
    (Sensing.OPEN, False, False), (Sensing.CLOSED, True, True),
    (Sensing.GUARDED, True, True)])
def test_closed_sensing_presses_and_only_open_neither_looks_nor_presses(sensing, looks, presses):
    assert (sensing.looks, sensing.presses) == (looks, presses)
    workflow = SimpleNamespace(settings=WorkflowSettings(sensing=sensing), driver=ForceDriver(),
                               planner=None, twin=None, publish=print)
    assert (Guarding.of(workflow) is not None) == presses


def test_closed_sensing_with_a_driver_without_force_places_open():
    workflow = SimpleNamespace(settings=WorkflowSettings(sensing=Sensing.CLOSED),
                               driver=object(), planner=None, twin=None, publish=print)
    assert Guarding.of(workflow) is None
