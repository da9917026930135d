"""Which sensing presses the item on: only ``guarded`` (opt-in); ``closed`` (the default) looks
but places as planned; ``open`` neither looks nor presses."""

from types import SimpleNamespace

import pytest
from hrcc_server.workflow.engine import Sensing, WorkflowSettings
from hrcc_server.workflow.guarding import Guarding


class ForceDriver:
    """A driver with a force/torque path (what ``Guarding`` asks of one)."""

    def guarded_place(self, guard, approval):  # pragma: no cover - never called here
        raise AssertionError("not reached")


@pytest.mark.parametrize("sensing, looks, presses", [
    (Sensing.OPEN, False, False), (Sensing.CLOSED, True, False),
    (Sensing.GUARDED, True, True)])
def test_only_guarded_presses_and_only_open_neither_looks_nor_presses(sensing, looks, presses):
    assert (sensing.looks, sensing.presses) == (looks, presses)
    workflow = SimpleNamespace(settings=WorkflowSettings(sensing=sensing), driver=ForceDriver(),
                               planner=None, twin=None, publish=print)
    assert (Guarding.of(workflow) is not None) == presses


def test_guarded_sensing_with_a_driver_without_force_places_open():
    workflow = SimpleNamespace(settings=WorkflowSettings(sensing=Sensing.GUARDED),
                               driver=object(), planner=None, twin=None, publish=print)
    assert Guarding.of(workflow) is None


@pytest.mark.parametrize("config, wired, presses", [
    ({"controller": "sim"}, False, False),  # the kinematic demo's simulated KRC: no sensor
    ({"controller": "sim"}, True, True),  # the served physics' sensor wired in
    ({"controller": "rsi", "listen": "127.0.0.1:0", "controller_address": "127.0.0.1"},
     False, False),  # a real KRC not said to send <FT>
    ({"controller": "rsi", "listen": "127.0.0.1:0", "controller_address": "127.0.0.1",
      "force_torque": True}, False, True)])
def test_only_a_controller_that_sends_a_wrench_gets_the_guarded_place(config, wired, presses):
    """A served cell whose controller sends no <FT> places panels as planned rather than
    starting a guard that could only end ``guard_no_sensor`` (``make demo``'s kinematic cell)."""
    from hrcc_server.drivers.node import DriverNode
    from hrcc_server.drivers.sim import SensorWire

    node = DriverNode(config, sensor_wire=SensorWire() if wired else None)
    assert node.has_force_torque == presses
    workflow = SimpleNamespace(settings=WorkflowSettings(sensing=Sensing.GUARDED), driver=node,
                               planner=None, twin=None, publish=print)
    assert (Guarding.of(workflow) is not None) == presses
