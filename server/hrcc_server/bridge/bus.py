"""The in-process bus: topics, services and actions with rosbridge semantics, without ROS.

The server's own modules (twin, workflow, drivers, perception) publish and serve here, and every
WebSocket client is just another participant of the same bus, so an in-process subscriber and a
rosbridge client see exactly the same messages in the same order.

Everything runs on one asyncio loop (bound with :meth:`Bus.bind_loop`). :meth:`Bus.publish` may
also be called from any other thread (the RSI driver's real-time thread publishes
``/joint_states``): the message is handed to the loop without blocking the caller.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import inspect
import itertools
import logging
import threading
from collections import deque
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import orjson

from . import encoding
from .names import canonical_type, graph_name, same_type

LOG = logging.getLogger("hrcc.bridge.bus")

Message = dict[str, Any]
MessageCallback = Callable[[Message], "Awaitable[None] | None"]
ServiceHandler = Callable[[Message], "Awaitable[Message] | Message"]

IN_PROCESS = "in-process"  # the owner of everything the server's own modules offer


class BusError(Exception):
    """A request the bus cannot honour (unknown topic, type clash, duplicate service...)."""


class ServiceError(BusError):
    """A service call failed; the message is what a rosbridge client receives as ``values``."""


class GoalStatus(IntEnum):
    """action_msgs/msg/GoalStatus, as rosbridge reports it in ``action_result``."""

    UNKNOWN = 0
    ACCEPTED = 1
    EXECUTING = 2
    CANCELING = 3
    SUCCEEDED = 4
    CANCELED = 5
    ABORTED = 6


class GoalCanceled(Exception):
    """Raised by an action handler that stops because its goal was canceled."""

    def __init__(self, result: Message | None = None) -> None:
        super().__init__("goal canceled")
        self.result = result or {}


class PublishedMessage:
    """One message on one topic; its JSON text is computed once, for every client that needs it."""

    __slots__ = ("topic", "msg", "_json", "_frame")

    def __init__(self, topic: str, msg: Message, encoded: bytes | None = None) -> None:
        self.topic = topic
        self.msg = msg
        self._json = encoded
        self._frame: bytes | None = None

    @property
    def json(self) -> bytes:
        if self._json is None:
            self._json = encoding.dumps(self.msg)
        return self._json

    @property
    def frame(self) -> bytes:
        """The rosbridge ``publish`` frame, shared by every client that takes it uncompressed."""
        if self._frame is None:
            self._frame = (
                b'{"op":"publish","topic":' + orjson.dumps(self.topic)
                + b',"msg":' + self.json + b"}"
            )
        return self._frame


# --------------------------------------------------------------------------------------- topics


class Subscription:
    """A handle on one subscription; :meth:`unsubscribe` ends it (idempotent)."""

    def __init__(self, bus: Bus, topic: str, deliver: Callable[[PublishedMessage], None]) -> None:
        self.bus = bus
        self.topic = topic
        self.deliver = deliver
        self.active = True

    def unsubscribe(self) -> None:
        if self.active:
            self.active = False
            self.bus._remove_subscription(self)


@dataclass
class TopicState:
    name: str
    msg_type: str | None = None
    latched: bool = False
    publishers: dict[str, int] = field(default_factory=dict)  # owner -> advertise count
    subscriptions: list[Subscription] = field(default_factory=list)
    last: PublishedMessage | None = None  # kept for latched topics only

    def is_empty(self) -> bool:
        return not self.publishers and not self.subscriptions and self.last is None


class Advertisement:
    """A publisher's handle: :meth:`publish` on its topic, :meth:`unadvertise` when done."""

    def __init__(self, bus: Bus, topic: str, owner: str) -> None:
        self.bus = bus
        self.topic = topic
        self.owner = owner
        self.active = True

    def publish(self, msg: Message) -> None:
        self.bus.publish(self.topic, msg)

    def unadvertise(self) -> None:
        if self.active:
            self.active = False
            self.bus._drop_publisher(self.topic, self.owner)


class _AsyncDelivery:
    """Feeds an async callback in order from a bounded queue (the oldest message drops first)."""

    def __init__(self, callback: MessageCallback, queue_length: int, topic: str) -> None:
        self.callback = callback
        self.queue: deque[Message] = deque(maxlen=queue_length)
        self.topic = topic
        self.task: asyncio.Task | None = None

    def __call__(self, published: PublishedMessage) -> None:
        self.queue.append(published.msg)
        if self.task is None or self.task.done():
            self.task = asyncio.get_running_loop().create_task(self._drain())

    async def _drain(self) -> None:
        while self.queue:
            msg = self.queue.popleft()
            try:
                await self.callback(msg)
            except Exception:
                LOG.exception("subscriber of %s raised; the message is skipped", self.topic)


# ------------------------------------------------------------------------------------- services


@dataclass
class ServiceState:
    name: str
    srv_type: str | None
    handler: ServiceHandler
    owner: str
    request_fields: tuple[str, ...] | None = None
    blocking: bool = False
    is_async: bool = False  # a coroutine function: its answer is always awaited


class ServiceHandle:
    def __init__(self, bus: Bus, state: ServiceState) -> None:
        self.bus = bus
        self.state = state

    def unadvertise(self) -> None:
        self.bus._drop_service(self.state)


# -------------------------------------------------------------------------------------- actions


class GoalHandle:
    """What an action handler gets besides the goal: feedback out, cancellation in."""

    def __init__(
        self,
        action: str,
        goal_id: str,
        goal: Message,
        feedback: Callable[[Message], None] | None,
    ) -> None:
        self.action = action
        self.goal_id = goal_id
        self.goal = goal
        self._feedback = feedback
        self._canceled = asyncio.Event()

    @property
    def cancel_requested(self) -> bool:
        return self._canceled.is_set()

    def publish_feedback(self, values: Message) -> None:
        if self._feedback is not None:
            self._feedback(values)

    def request_cancel(self) -> None:
        self._canceled.set()

    async def wait_for_cancel(self, timeout: float | None = None) -> bool:
        """Wait until the goal is canceled (True) or ``timeout`` passes (False)."""
        try:
            await asyncio.wait_for(self._canceled.wait(), timeout)
        except asyncio.TimeoutError:
            return False
        return True


ActionHandler = Callable[[Message, GoalHandle], "Awaitable[Message] | Message"]


@dataclass
class ActionResult:
    status: GoalStatus
    values: Message | str

    @property
    def succeeded(self) -> bool:
        return self.status == GoalStatus.SUCCEEDED

    @classmethod
    def aborted(cls, reason: str) -> ActionResult:
        return cls(GoalStatus.ABORTED, reason)


@dataclass
class ActionState:
    name: str
    action_type: str | None
    handler: ActionHandler
    owner: str
    goals: dict[str, GoalHandle] = field(default_factory=dict)


class ActionHandle:
    def __init__(self, bus: Bus, state: ActionState) -> None:
        self.bus = bus
        self.state = state

    def unadvertise(self) -> None:
        self.bus._drop_action(self.state)


# ------------------------------------------------------------------------------------------ bus


class Bus:
    """Topics, services, actions and parameters shared by in-process code and bridge clients."""

    def __init__(self) -> None:
        self.topics: dict[str, TopicState] = {}
        self.services: dict[str, ServiceState] = {}
        self.actions: dict[str, ActionState] = {}
        self.params: dict[str, str] = {}  # name -> JSON text, as rosapi stores them
        self.nodes: set[str] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self._goal_ids = itertools.count(1)
        self.dropped_after_close = 0  # messages published once the bus (or its loop) closed
        self._closed = False
        self._unknown_drops: dict[str, int] = {}  # topic -> messages dropped: not advertised

    # ---- loop

    def bind_loop(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        """Attach the bus to the loop it runs on (call from inside that loop)."""
        self._loop = loop or asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()
        self._closed = False

    @property
    def loop(self) -> asyncio.AbstractEventLoop | None:
        return self._loop

    def close(self) -> None:
        """The server has stopped: later publishes (a thread that outlived its node) are
        counted in ``dropped_after_close`` and dropped without a word."""
        self._closed = True

    @property
    def closed(self) -> bool:
        return self._closed

    def _on_loop_thread(self) -> bool:
        return self._loop is None or threading.get_ident() == self._loop_thread

    # ---- topics

    def advertise(
        self, topic: str, msg_type: str, latch: bool = False, *, owner: str = IN_PROCESS
    ) -> Advertisement:
        """Declare a publisher of ``msg_type`` on ``topic``; a latched topic replays its last
        message to every new subscriber (ROS 2 transient local)."""
        topic = graph_name(topic)
        state = self.topics.get(topic)
        if state is None:
            state = self.topics[topic] = TopicState(topic)
        if state.msg_type and msg_type and not same_type(state.msg_type, msg_type):
            raise BusError(
                f"topic {topic} already carries {state.msg_type}; cannot advertise it as {msg_type}"
            )
        state.msg_type = state.msg_type or canonical_type(msg_type)
        state.latched = state.latched or latch
        state.publishers[owner] = state.publishers.get(owner, 0) + 1
        return Advertisement(self, topic, owner)

    def publish(self, topic: str, msg: Message) -> None:
        """Deliver ``msg`` to every subscriber of ``topic``; callable from any thread.

        The topic must be known (advertised, or subscribed with a type). Treat a published dict
        as read-only afterwards: every subscriber receives the same object.
        """
        if not isinstance(msg, dict):
            raise BusError(f"a message on {topic} must be a dict, got {type(msg).__name__}")
        if self._closed:
            self.dropped_after_close += 1
            return
        if self._on_loop_thread():
            self.publish_message(PublishedMessage(graph_name(topic), msg))
            return
        try:
            self._loop.call_soon_threadsafe(
                self._publish_logged, PublishedMessage(graph_name(topic), msg)
            )
        except RuntimeError:  # the loop has closed: a thread outlived the server; no one listens
            self.dropped_after_close += 1

    def _publish_logged(self, published: PublishedMessage) -> None:
        if self._closed:
            self.dropped_after_close += 1
            return
        try:
            self.publish_message(published)
        except BusError as exc:
            # Said once per topic: a thread still publishing after its node withdrew the
            # topic would otherwise fill the log with one line per message.
            drops = self._unknown_drops[published.topic] = \
                self._unknown_drops.get(published.topic, 0) + 1
            if drops == 1:
                LOG.error("publish from another thread dropped: %s (later ones on this topic "
                          "are dropped without a word)", exc)

    def publish_message(self, published: PublishedMessage) -> None:
        """Deliver an already built message (the bridge passes the JSON text it received)."""
        state = self.topics.get(published.topic)
        if state is None or state.msg_type is None:
            raise BusError(
                f"cannot publish on {published.topic}: the topic is not advertised, so its "
                "type is unknown"
            )
        if state.latched:
            state.last = published
        for subscription in tuple(state.subscriptions):
            try:
                subscription.deliver(published)
            except Exception:
                LOG.exception("subscriber of %s raised; the others still get it", state.name)

    def subscribe(
        self,
        topic: str,
        callback: MessageCallback,
        msg_type: str | None = None,
        *,
        queue_length: int = 100,
    ) -> Subscription:
        """Call ``callback(msg)`` for each message on ``topic``.

        A plain function runs on the bus's loop as the message is published; a coroutine
        function is fed in order from a queue of ``queue_length`` (the oldest drops when full).
        """
        if inspect.iscoroutinefunction(callback):
            deliver: Callable[[PublishedMessage], None] = _AsyncDelivery(
                callback, max(1, queue_length), graph_name(topic)
            )
        else:

            def deliver(published: PublishedMessage) -> None:
                callback(published.msg)

        return self.subscribe_raw(topic, deliver, msg_type)

    def subscribe_raw(
        self, topic: str, deliver: Callable[[PublishedMessage], None], msg_type: str | None = None
    ) -> Subscription:
        """Subscribe with a callback that receives :class:`PublishedMessage` (bridge clients)."""
        topic = graph_name(topic)
        state = self.topics.get(topic)
        if state is None:
            state = self.topics[topic] = TopicState(topic)
        if msg_type and state.msg_type and not same_type(msg_type, state.msg_type):
            raise BusError(f"topic {topic} carries {state.msg_type}, not {msg_type}")
        state.msg_type = state.msg_type or canonical_type(msg_type)
        subscription = Subscription(self, topic, deliver)
        state.subscriptions.append(subscription)
        if state.last is not None:
            deliver(state.last)
        return subscription

    def check_type(self, topic: str, msg_type: str | None) -> None:
        """Raise :class:`BusError` when ``topic`` is known to carry another type."""
        state = self.topics.get(graph_name(topic))
        if state and msg_type and state.msg_type and not same_type(msg_type, state.msg_type):
            raise BusError(f"topic {state.name} carries {state.msg_type}, not {msg_type}")

    def topic_type(self, topic: str) -> str | None:
        state = self.topics.get(graph_name(topic))
        return state.msg_type if state else None

    def _remove_subscription(self, subscription: Subscription) -> None:
        state = self.topics.get(subscription.topic)
        if state and subscription in state.subscriptions:
            state.subscriptions.remove(subscription)
            self._forget_if_empty(state)

    def _drop_publisher(self, topic: str, owner: str) -> None:
        state = self.topics.get(topic)
        if state is None or owner not in state.publishers:
            return
        state.publishers[owner] -= 1
        if state.publishers[owner] <= 0:
            del state.publishers[owner]
        if not state.publishers:
            state.last = None  # a latched message lives as long as a publisher does
        self._forget_if_empty(state)

    def _forget_if_empty(self, state: TopicState) -> None:
        if state.is_empty():
            self.topics.pop(state.name, None)

    # ---- services

    def advertise_service(
        self,
        name: str,
        srv_type: str | None,
        handler: ServiceHandler,
        *,
        request_fields: Sequence[str] | None = None,
        blocking: bool = False,
        owner: str = IN_PROCESS,
    ) -> ServiceHandle:
        """Offer a service: ``handler(request) -> response`` (sync or async); raising fails the
        call with the exception's text. ``request_fields`` lets callers pass args as a list;
        ``blocking=True`` runs a sync handler in a worker thread instead of on the loop."""
        name = graph_name(name)
        existing = self.services.get(name)
        if existing is not None and existing.owner != owner:
            if existing.owner == IN_PROCESS:
                raise BusError(f"service {name} is already offered by the server")
            LOG.warning("service %s re-advertised by %s; %s no longer serves it", name, owner,
                        existing.owner)
        state = ServiceState(
            name,
            canonical_type(srv_type, "srv"),
            handler,
            owner,
            tuple(request_fields) if request_fields is not None else None,
            blocking,
            inspect.iscoroutinefunction(handler),
        )
        self.services[name] = state
        return ServiceHandle(self, state)

    def _drop_service(self, state: ServiceState) -> None:
        if self.services.get(state.name) is state:
            del self.services[state.name]

    async def call_service(
        self, name: str, args: Message | list | None = None, timeout: float | None = None
    ) -> Message:
        """Call a service and return its response dict; raises :class:`ServiceError` when the
        service is missing, refuses, fails or does not answer within ``timeout`` seconds."""
        answer = self.start_call(name, args, timeout)
        return answer if isinstance(answer, dict) else await answer

    def start_call(
        self, name: str, args: Message | list | None = None, timeout: float | None = None
    ) -> Message | Awaitable[Message]:
        """:meth:`call_service` without a task where it can: a plain handler's response is
        returned at once (a bridge call then costs no task and no loop turn); otherwise an
        awaitable of it. Raises :class:`ServiceError` as :meth:`call_service` does."""
        name = graph_name(name)
        state = self.services.get(name)
        if state is None:
            raise ServiceError(f"Service {name} does not exist")
        request = self._request_dict(state, args)
        if state.blocking or state.is_async:
            return self._finish(state, self._run_service(state, request), timeout)
        try:
            response = state.handler(request)
        except ServiceError:
            raise
        except Exception as exc:
            raise ServiceError(f"Service {name} failed: {exc}") from exc
        if inspect.isawaitable(response):  # a plain function that handed back a coroutine
            return self._finish(state, response, timeout)
        return self._checked(state, response)

    async def _finish(self, state: ServiceState, answer: Awaitable[Any],
                      timeout: float | None) -> Message:
        try:
            if hasattr(asyncio, "timeout"):  # 3.11+: no task per call, as wait_for makes
                async with asyncio.timeout(timeout):
                    response = await answer
            else:
                response = await asyncio.wait_for(answer, timeout)
        except asyncio.TimeoutError:
            raise ServiceError(f"Service {state.name} did not answer within {timeout:g} s") \
                from None
        except ServiceError:
            raise
        except Exception as exc:
            raise ServiceError(f"Service {state.name} failed: {exc}") from exc
        return self._checked(state, response)

    def call_service_from_thread(
        self, name: str, args: Message | list | None = None, timeout: float | None = None
    ) -> Message:
        """Blocking :meth:`call_service` for code running outside the bus's loop.

        Raises :class:`ServiceError` as :meth:`call_service` does, and :class:`BusError` when
        the loop is gone (the server stopped) or stops before answering.
        """
        if self._loop is None or self._on_loop_thread():
            raise BusError("call_service_from_thread must be called from another thread")
        coroutine = self.call_service(name, args, timeout)
        try:
            future = asyncio.run_coroutine_threadsafe(coroutine, self._loop)
        except RuntimeError:  # the loop has closed
            coroutine.close()
            raise BusError(f"cannot call {name}: the server has stopped") from None
        try:
            return future.result()
        except concurrent.futures.CancelledError:
            raise BusError(f"call to {name} abandoned: the server stopped") from None

    @staticmethod
    def _request_dict(state: ServiceState, args: Message | list | None) -> Message:
        if args is None:
            return {}
        if isinstance(args, dict):
            return args
        if isinstance(args, list):
            if not args:
                return {}
            if state.request_fields is None:
                raise ServiceError(
                    f"Service {state.name} takes its arguments by name; send args as an object"
                )
            if len(args) > len(state.request_fields):
                raise ServiceError(
                    f"Service {state.name} takes {len(state.request_fields)} arguments "
                    f"({', '.join(state.request_fields)}), got {len(args)}"
                )
            return dict(zip(state.request_fields, args))
        raise ServiceError(
            f"Service {state.name}: args must be an object or a list, got {type(args).__name__}"
        )

    async def _run_service(self, state: ServiceState, request: Message) -> Any:
        if state.blocking:
            return await asyncio.to_thread(state.handler, request)
        response = state.handler(request)
        return await response if inspect.isawaitable(response) else response

    @staticmethod
    def _checked(state: ServiceState, response: Any) -> Message:
        if response is None:
            return {}
        if not isinstance(response, dict):
            raise ServiceError(
                f"Service {state.name} answered a {type(response).__name__}, not an object"
            )
        return response

    # ---- actions

    def advertise_action(
        self,
        name: str,
        action_type: str | None,
        handler: ActionHandler,
        *,
        owner: str = IN_PROCESS,
    ) -> ActionHandle:
        """Offer a ROS 2 action: ``handler(goal, goal_handle) -> result`` (sync or async).

        The handler sends feedback with ``goal_handle.publish_feedback(values)``, checks
        ``goal_handle.cancel_requested`` (or awaits ``wait_for_cancel``) and raises
        :class:`GoalCanceled` to end as CANCELED; any other exception ends the goal ABORTED.
        """
        name = graph_name(name)
        existing = self.actions.get(name)
        if existing is not None and existing.owner != owner and existing.owner == IN_PROCESS:
            raise BusError(f"action {name} is already offered by the server")
        state = ActionState(name, canonical_type(action_type, "action"), handler, owner)
        self.actions[name] = state
        return ActionHandle(self, state)

    def _drop_action(self, state: ActionState) -> None:
        if self.actions.get(state.name) is state:
            del self.actions[state.name]
        for goal in state.goals.values():
            goal.request_cancel()

    def new_goal_id(self, action: str) -> str:
        return f"goal:{graph_name(action)}:{next(self._goal_ids)}"

    async def send_action_goal(
        self,
        name: str,
        goal: Message,
        *,
        feedback: Callable[[Message], None] | None = None,
        goal_id: str | None = None,
    ) -> ActionResult:
        """Run a goal to completion and return its status and result values.

        A missing action, or a handler that fails, gives an ABORTED result whose values are the
        error text; :meth:`cancel_action_goal` with the same ``goal_id`` asks it to stop.
        """
        name = graph_name(name)
        state = self.actions.get(name)
        if state is None:
            return ActionResult(GoalStatus.ABORTED, f"Action {name} does not exist")
        goal_id = goal_id or self.new_goal_id(name)
        handle = GoalHandle(name, goal_id, goal, feedback)
        state.goals[goal_id] = handle
        try:
            values = state.handler(goal, handle)
            if inspect.isawaitable(values):
                values = await values
        except GoalCanceled as canceled:
            return ActionResult(GoalStatus.CANCELED, canceled.result)
        except ActionAborted as aborted:
            return ActionResult(GoalStatus.ABORTED, aborted.values)
        except Exception as exc:
            LOG.warning("action %s goal %s aborted: %s", name, goal_id, exc)
            return ActionResult(GoalStatus.ABORTED, f"Action {name} failed: {exc}")
        finally:
            state.goals.pop(goal_id, None)
        if isinstance(values, ActionResult):
            return values
        return ActionResult(GoalStatus.SUCCEEDED, values or {})

    def cancel_action_goal(self, name: str, goal_id: str) -> bool:
        """Ask a running goal to stop; False when no such goal runs."""
        state = self.actions.get(graph_name(name))
        handle = state.goals.get(goal_id) if state else None
        if handle is None:
            return False
        handle.request_cancel()
        return True

    # ---- parameters (JSON text values, as rosapi keeps them)

    def set_param(self, name: str, value: Any) -> None:
        self.params[graph_name(name)] = orjson.dumps(value).decode()

    def get_param(self, name: str, default: Any = None) -> Any:
        text = self.params.get(graph_name(name))
        return default if text is None else orjson.loads(text)


class ActionAborted(Exception):
    """Raised by an action handler to end its goal ABORTED with given result values."""

    def __init__(self, values: Message | str) -> None:
        super().__init__(str(values))
        self.values = values
