"""Names on the graph: ROS type names in both spellings, topic/service names, glob allow-lists."""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Iterable

# ROS 2 interface kinds that may appear as the middle segment of a type name.
_INTERFACE_KINDS = ("msg", "srv", "action")


def canonical_type(type_name: str | None, kind: str = "msg") -> str | None:
    """Return the ROS 2 spelling ``pkg/kind/Type`` of ``pkg/Type`` or ``pkg/kind/Type``.

    Both spellings name the same type on the wire; storing one lets ``std_msgs/String`` and
    ``std_msgs/msg/String`` meet on the same topic.
    """
    if not type_name:
        return None
    parts = type_name.strip("/").split("/")
    if len(parts) == 2:
        return f"{parts[0]}/{kind}/{parts[1]}"
    if len(parts) == 3 and parts[1] in _INTERFACE_KINDS:
        return "/".join(parts)
    return type_name


def same_type(a: str | None, b: str | None, kind: str = "msg") -> bool:
    """True when two type names denote the same type (or either is unknown)."""
    if not a or not b:
        return True
    return canonical_type(a, kind) == canonical_type(b, kind)


def graph_name(name: str) -> str:
    """A topic, service or action name with its leading slash (``chatter`` -> ``/chatter``)."""
    return name if name.startswith("/") else "/" + name


class Globs:
    """Glob patterns (``fnmatch`` syntax, case-sensitive) matched as one compiled expression,
    with the verdicts of recent names kept: the access rules ask about the same few names for
    every message a client sends."""

    MAX_CACHED = 1024  # names are the clients' to choose: the memory of verdicts is bounded

    def __init__(self, patterns: Iterable[str] | None = None) -> None:
        self.patterns = tuple(patterns or ())
        self._regex = re.compile("|".join(fnmatch.translate(p) for p in self.patterns)) \
            if self.patterns else None
        self._verdicts: dict[str, bool] = {}

    def matches(self, name: str) -> bool:
        verdict = self._verdicts.get(name)
        if verdict is None:
            verdict = self._regex is not None and self._regex.match(name) is not None
            if len(self._verdicts) >= self.MAX_CACHED:
                self._verdicts.clear()
            self._verdicts[name] = verdict
        return verdict

    def __bool__(self) -> bool:
        return bool(self.patterns)


class GlobFilter(Globs):
    """An allow-list of glob patterns, like rosbridge's ``topics_glob``; empty allows everything."""

    def allows(self, name: str) -> bool:
        return not self.patterns or self.matches(name)
