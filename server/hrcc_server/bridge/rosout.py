"""``/rosout``: the server's log as rcl_interfaces/msg/Log, as every ROS 2 graph carries it.

A :class:`RosoutHandler` on the ``hrcc`` logger publishes each record that passes the logger's
level on the bus, so a GUI (rqt_console, a ROS# panel, roslibpy) sees what the server logs:
refused clients, bad input, driver faults. Python's level numbers are ROS 2's (DEBUG 10, INFO
20, WARN 30, ERROR 40, FATAL 50).
"""

from __future__ import annotations

import logging
import threading

from hrcc.ros_messages import ros_time

from ..logs import OneLine
from .bus import Bus

ROSOUT_TOPIC = "/rosout"
ROSOUT_TYPE = "rcl_interfaces/msg/Log"


class RosoutHandler(logging.Handler):
    """Publishes log records on ``/rosout``; callable from any thread, as logging is."""

    def __init__(self, bus: Bus, level: int = logging.NOTSET) -> None:
        super().__init__(level)
        self.addFilter(OneLine())  # what a client wrote stays inside its own record
        self.bus = bus
        self._inside = threading.local()  # a record logged while publishing one is not sent
        self._advertisement = bus.advertise(ROSOUT_TOPIC, ROSOUT_TYPE)

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(self._inside, "active", False):
            return
        self._inside.active = True
        try:
            self.bus.publish(ROSOUT_TOPIC, {
                "stamp": ros_time(record.created),
                "level": min(50, max(10, record.levelno)),
                "name": record.name,
                "msg": record.getMessage(),
                "file": record.pathname,
                "function": record.funcName,
                "line": record.lineno,
            })
        except Exception:  # logging must never raise into the code that logs
            self.handleError(record)
        finally:
            self._inside.active = False

    def close(self) -> None:
        self._advertisement.unadvertise()
        super().close()


def install_rosout(bus: Bus, logger_name: str = "hrcc") -> RosoutHandler:
    """Attach a :class:`RosoutHandler` to ``logger_name``; ``remove_rosout`` undoes it."""
    handler = RosoutHandler(bus)
    logging.getLogger(logger_name).addHandler(handler)
    return handler


def remove_rosout(handler: RosoutHandler, logger_name: str = "hrcc") -> None:
    logging.getLogger(logger_name).removeHandler(handler)
    handler.close()
