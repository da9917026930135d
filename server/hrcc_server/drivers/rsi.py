"""The KUKA RSI driver: a UDP endpoint that answers every controller cycle.

The controller (the UDP client) sends ``<Rob>`` every 4 ms (``#IPO_FAST``) or 12 ms (``#IPO``)
from an ephemeral port; the driver answers that sender with ``<Sen>`` absolute corrections
(``RSI_ON(#ABSOLUTE)``: offsets from where RSI started) before the next cycle.

Sessions. A session is one ``RSI_ON ... RSI_MOVECORR()`` on the controller: the first datagram's
actual position is its reference. Between motions the driver holds the last correction
(standing still). Each motion ends with the final correction held for ``settle_cycles`` and
then ``<Stop>1</Stop>``, which ends ``RSI_MOVECORR()``; the KRL program then does ``RSI_OFF``
and (looping) ``RSI_ON`` again, so datagrams that come after a silence of
``new_session_gap_s`` start a new session with a new reference.

Time. The path is sampled on the controller's cycle count (one step per datagram), never on
the PC clock, so a late reply cannot make the robot skip ahead.

Guarded moves. :meth:`RsiDriver.guarded_place` runs a ``drivers.guarded.GuardedPlace`` in
the RSI thread: one ``step`` per datagram on that datagram's ``<FT>`` wrench, its joint command
the cycle's correction (within the axes' ranges, correction limits and speeds, else it stops
with ``guard_limit``). A force loop that waited on the workflow (a ~120 ms round trip) would
press on for 30 cycles before it heard of a contact; here the next reply already answers it.

Threads. One thread owns the socket and all session/motion state; callers talk to it through
a command queue it drains between datagrams. It runs SCHED_FIFO (where allowed) and allocates
little; joint states and events leave it through a snapshot read by a publisher thread.
"""

from __future__ import annotations

import gc
import logging
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Deque, List, Optional, Tuple, Union

import numpy as np
from hrcc.errors import HrccError
from hrcc.wire import DriverEvent
from hrcc.wire_messages import event_msg

from .common import (
    ApprovalLedger,
    DriverBase,
    EventSink,
    JointStatePublisher,
    PublishJointState,
    Snapshot,
    as_kuka_trajectory,
    log,
    refused_result,
)
from .config import DriverConfig
from .guarded import FAULTED, GuardedPlace, GuardLimits, GuardResult
from .mapping import JointMapping
from .motion import PathFollower
from .realtime import (
    TIMESTAMP_SPACE,
    arrival_time,
    enable_receive_timestamps,
    make_current_thread_realtime,
)
from .results import ABORTED, COMM_LOST, COMPLETED, PLANNING_JOINTS, REFUSED, ExecutionResult
from .rsi_protocol import MalformedDatagram, RobParser, SenTemplate
from .safety import check_trajectory

LOG = logging.getLogger("hrcc.drivers")

POLL_S = 0.02  # how often the RSI thread looks at the clock when no datagram comes
LATENCY_WINDOW = 1 << 16  # reply latencies kept for statistics (a ring)
GUARD_EVENT_EVERY = 10  # cycles between a guarded place's "guard" events (25 Hz at 4 ms)
GUARD_LIMIT = "guard_limit"  # a guard's command beyond an axis' range, correction or speed


@dataclass(frozen=True)
class GuardSpec:
    """A guarded place as it crosses into the driver's process: what its ``GuardedPlace`` is
    built of there (the robot model is loaded on that side)."""

    q_start: Tuple[float, ...]  # planning order
    direction: Tuple[float, ...]
    standoff_m: float
    limits: GuardLimits
    cycle_s: float

    @classmethod
    def of(cls, guard: GuardedPlace) -> "GuardSpec":
        return cls(tuple(float(v) for v in guard.q_start),
                   tuple(float(v) for v in guard.direction), float(guard.standoff_m),
                   guard.limits, float(guard.cycle_s))


@dataclass
class _Motion:
    follower: PathFollower
    session: int
    settle_left: int
    done: threading.Event = field(default_factory=threading.Event)
    result: Optional[ExecutionResult] = None
    cycles: int = 0
    max_reply_s: float = 0.0
    delay_at_start: Optional[int] = None
    delay_now: Optional[int] = None
    aborting: bool = False
    abort_reason: str = "the driver was stopped; the robot stopped on its path"
    abort_kind: Optional[str] = None
    guard: Optional[GuardedPlace] = None  # a guarded place (no follower)
    guard_result: Optional[GuardResult] = None
    last_command: Optional[np.ndarray] = None  # the guard's last joint command (KUKA units)


class RsiDriver(DriverBase):
    """Streams trajectories to a KUKA controller over RSI.

    ``execute`` blocks until the motion has ended (completed, refused, lost communication or
    aborted) and returns an :class:`ExecutionResult`; call it from a worker thread (or
    ``asyncio.to_thread``) when the caller runs an event loop. ``safety_stop`` and ``resume``
    may be called from any thread while ``execute`` is waiting.
    """

    def __init__(
        self,
        config: Optional[DriverConfig] = None,
        publish_joint_state: Optional[PublishJointState] = None,
        on_event: Optional[EventSink] = None,
    ) -> None:
        self.config = config or DriverConfig()
        self.mapping = JointMapping(self.config)
        self._parser = RobParser(self.config.kuka_names)
        self._template = SenTemplate(self.config.sentype, self.config.kuka_names)
        self._approvals = ApprovalLedger()
        self._executing = threading.Lock()  # one execution at a time, race-free
        self._commands: Deque[Callable[[], None]] = deque()
        self._publisher = JointStatePublisher(
            self.mapping,
            lambda: self._snapshot,
            publish_joint_state,
            on_event,
            self.config.joint_state_rate_hz,
        )
        self._sock: Optional[socket.socket] = None
        self._thread: Optional[threading.Thread] = None
        self._closing = False
        self._session_live = threading.Event()
        zero = [0.0] * len(self.config.axes)
        # State below is written by the RSI thread only.
        self._session = 0
        self._reference: Optional[List[float]] = None
        self._session_ended = False
        self._controller: Any = None  # the address the session's first datagram came from
        self._last_ipoc = -1
        self._lost = False  # the session lost its controller before it was ended with a Stop
        self._held: List[float] = zero
        self._last_receive = 0.0  # the last datagram that stepped the session
        self._last_heard = 0.0  # the last from the session's controller, stepping or not
        self._motion: Optional[_Motion] = None
        self._fault: Optional[str] = None
        self._safety_latched = False
        self._delay_seen: Optional[int] = None
        self._snapshot: Optional[Snapshot] = None
        self._latencies = [0.0] * LATENCY_WINDOW
        self.replies = 0
        self.garbage = 0
        self.foreign = 0  # datagrams from other addresses than controller_host, ignored
        self.realtime_note = ""
        # The controller's F/T sensor (<FT> of the latest <Rob>; None: none configured): the
        # one place the robot side reads force from (drivers.guarded).
        self.wrench: Optional[List[float]] = None
        self._kinematics: Any = None  # the robot model a guard sent as a GuardSpec solves on
        self._to_config = [PLANNING_JOINTS.index(n) for n in self.config.joint_names]

    # -- lifecycle -------------------------------------------------------------------------

    @property
    def address(self) -> Tuple[str, int]:
        if self._sock is None:
            raise HrccError("the RSI driver is not started")
        return self._sock.getsockname()[:2]

    def start(self, wait: bool = True, timeout: Optional[float] = None) -> Tuple[str, int]:
        """Bind the UDP port and start answering; with ``wait``, until the controller speaks."""
        if self._sock is not None:
            return self.address
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.config.host, self.config.port))
        except OSError as exc:
            sock.close()
            raise HrccError(
                "cannot listen for RSI on {}:{}: {}".format(
                    self.config.host, self.config.port, exc.strerror or exc
                )
            ) from None
        sock.settimeout(POLL_S)
        self._sock = sock
        if self.config.switch_interval_s is not None:
            sys.setswitchinterval(self.config.switch_interval_s)
        gc.collect()
        gc.freeze()  # what exists now is never scanned again by the collector
        self._thread = threading.Thread(target=self._run, name="hrcc-rsi", daemon=True)
        self._thread.start()
        self._publisher.start()
        if wait:
            self.wait_for_controller(timeout)
        return self.address

    def wait_for_controller(self, timeout: Optional[float] = None) -> None:
        timeout = self.config.connect_timeout_s if timeout is None else timeout
        if not self._session_live.wait(timeout):
            host, port = self.address
            raise HrccError(
                "no RSI datagram from the controller within {:.1f} s on {}:{}: check the "
                "controller's Ethernet config (IP_NUMBER, PORT) and that RSI_ON ran".format(
                    timeout, host, port
                ),
                exit_code=4,
            )

    def stop(self) -> None:
        """Stop any motion along its path, end the session with ``<Stop>1</Stop>``, close."""
        if self._sock is None:
            return
        motion = self._motion
        if motion is not None and self._thread is not None and self._thread.is_alive():
            self._commands.append(self._abort_motion)
            motion.done.wait(timeout=10.0)
        self._closing = True
        if self._thread is not None:
            self._thread.join(timeout=2)
        self._publisher.stop()
        self._sock.close()
        self._sock = None


    # -- the caller's side -----------------------------------------------------------------

    def current_axes(self) -> dict:
        """The robot's actual axes in KUKA units (degrees, mm)."""
        return self.mapping.kuka_dict(self._latest_axes())

    def execute(
        self, trajectory: Any, approval: str, timeout: Optional[float] = None
    ) -> ExecutionResult:
        """Check, then stream ``trajectory`` (JointTrajectory dict in model units, or a
        KukaTrajectory); block until it ends. ``approval`` is a supervisor's token, good for
        one execution. ``timeout`` bounds the wait for the controller's session, not the
        motion. A malformed trajectory is refused (kind ``bad_trajectory``), never raised."""
        if self._sock is None:
            raise HrccError("start the RSI driver before executing a trajectory")
        if not self._executing.acquire(blocking=False):
            return self._refused("busy", "another trajectory is still executing")
        try:
            return self._execute(trajectory, approval, timeout)
        finally:
            self._executing.release()

    def _execute(self, trajectory: Any, approval: str, timeout: Optional[float]) -> ExecutionResult:
        refusal = self._approvals.spend(approval)
        if refusal:
            return self._refused("approval", refusal)
        if self._safety_latched:
            return self._refused(
                "safety_stop", "the safety stop is active: call resume() once the cell is clear"
            )
        try:
            kuka = as_kuka_trajectory(trajectory, self.mapping)
        except HrccError as exc:
            return self._refused("bad_trajectory", exc.message)
        grid = kuka.sample(self.config.cycle_s)
        self._fault = None  # a fresh approval acknowledges an earlier fault
        wait = self.config.connect_timeout_s if timeout is None else timeout
        if not self._session_live.wait(wait):
            return self._refused(
                "no_session",
                "the controller did not start an RSI session within {:.1f} s".format(wait),
            )
        session, reference, actual = self._session, self._reference, self._snapshot
        if reference is None or actual is None:
            return self._refused("no_session", "the controller's RSI session ended")
        refusal = check_trajectory(kuka, grid, actual[0], reference, self.config)
        if refusal is not None:
            log.warning("trajectory refused: %s", refusal.reason)
            return self._refused(refusal.kind, refusal.reason)
        motion = _Motion(
            follower=PathFollower(
                grid,
                self.config.cycle_s,
                [a.max_acceleration for a in self.config.axes],
                self.config.stop_acceleration_fraction,
            ),
            session=session,
            settle_left=self.config.settle_cycles,
        )
        gc_was_enabled = gc.isenabled()
        if self.config.disable_gc_while_moving:
            gc.disable()
        try:
            self._commands.append(lambda: self._begin_motion(motion))
            while not motion.done.wait(0.1):
                if self._thread is None or not self._thread.is_alive():
                    raise HrccError("the RSI thread died; see the log")
        finally:
            if gc_was_enabled:
                gc.enable()
        assert motion.result is not None
        return motion.result

    def guarded_place(self, guard: Union[GuardedPlace, GuardSpec], approval: str,
                      timeout: Optional[float] = None) -> GuardResult:
        """Run a guarded place from where the robot stands, one ``guard.step`` per datagram on
        its ``<FT>``; block until it is seated or stopped. Every fault (the guard's own, a
        command beyond the limits, a safety stop, an abort, lost communication) holds the robot
        where it is and ends the RSI session; the result names it (``fault``)."""
        if self._sock is None:
            raise HrccError("start the RSI driver before a guarded place")
        if not self._executing.acquire(blocking=False):
            return _guard_refused("busy", "another trajectory is still executing")
        try:
            return self._guarded(guard, approval, timeout)
        finally:
            self._executing.release()

    def _guarded(self, guard: Union[GuardedPlace, GuardSpec], approval: str,
                 timeout: Optional[float]) -> GuardResult:
        refusal = self._approvals.spend(approval)
        if refusal:
            return _guard_refused("approval", refusal)
        if self._safety_latched:
            return _guard_refused("safety_stop", "the safety stop is active: call resume() "
                                  "once the cell is clear")
        if isinstance(guard, GuardSpec):
            guard = self._guard_of(guard)
        self._fault = None
        wait = self.config.connect_timeout_s if timeout is None else timeout
        if not self._session_live.wait(wait):
            return _guard_refused("no_session", "the controller did not start an RSI session "
                                  "within {:.1f} s".format(wait))
        session, actual = self._session, self._snapshot
        if self._reference is None or actual is None:
            return _guard_refused("no_session", "the controller's RSI session ended")
        start = self.mapping.to_kuka(np.asarray(guard.q_start, float)[self._to_config])
        for axis, want, have in zip(self.config.axes, start, actual[0]):
            if abs(want - have) > self.config.start_tolerance(axis):
                return _guard_refused("start_mismatch", "the guarded place starts at {} = {:.4f}"
                                      " {} but the robot is at {:.4f}".format(
                                          axis.kuka_name, want, axis.unit, have))
        motion = _Motion(follower=None, session=session,  # type: ignore[arg-type]
                         settle_left=self.config.settle_cycles, guard=guard,
                         last_command=np.asarray(actual[0], float))
        self._commands.append(lambda: self._begin_motion(motion))
        while not motion.done.wait(0.1):
            if self._thread is None or not self._thread.is_alive():
                raise HrccError("the RSI thread died; see the log")
        assert motion.guard_result is not None
        return motion.guard_result

    def _guard_of(self, spec: GuardSpec) -> GuardedPlace:
        if self._kinematics is None:  # loaded once, outside the RSI thread
            from ..planning.robot import RobotModel

            self._kinematics = RobotModel.load()
        return GuardedPlace(self._kinematics, np.array(spec.q_start), np.array(spec.direction),
                            spec.standoff_m, spec.limits, spec.cycle_s)

    def safety_stop(self, reason: str = "safety signal") -> None:
        """Decelerate along the path to a standstill within the axes' limits, and hold.

        Latches: a new motion is refused until :meth:`resume`."""
        self._safety_latched = True
        self._publisher.events.append(event_msg(DriverEvent.SAFETY_STOP, reason=reason))
        self._commands.append(self._stop_motion)

    def abort(self, reason: str, kind: str) -> None:
        """End the running motion: stop along the path within the axes' limits, end the RSI
        session and return ``aborted`` with ``reason`` (``kind`` names the cause). What a
        controller's collision detection does to the motion; nothing latches (the next
        motion needs a new approval anyway). No motion running: nothing happens."""
        self._publisher.events.append(event_msg(DriverEvent.ABORT, reason=reason, kind=kind))
        self._commands.append(lambda: self._abort_motion(reason, kind))

    def resume(self, approval: str) -> None:
        """Continue after a safety stop (accelerating along the path within limits).

        ``approval`` is the supervisor's token for resuming, good once; a missing or reused
        token, or an active communication fault, raises :class:`HrccError` and nothing moves."""
        if self._fault is not None:
            raise HrccError(
                "cannot resume: {}; a new approval is required (execute again with a fresh "
                "approval token from the robot's actual position)".format(self._fault)
            )
        refusal = self._approvals.spend(approval)
        if refusal:
            raise HrccError("cannot resume: " + refusal)
        self._safety_latched = False
        self._publisher.events.append(event_msg(DriverEvent.RESUME))
        self._commands.append(self._resume_motion)

    def latency_ms(self) -> List[float]:
        """Arrival-to-send times of the most recent replies (up to 65,536), in ms."""
        count = min(self.replies, LATENCY_WINDOW)
        return [x * 1000.0 for x in self._latencies[:count]]

    def _refused(self, kind: str, reason: str) -> ExecutionResult:
        return refused_result(self.mapping, self._snapshot, kind, reason)

    # -- commands run on the RSI thread ---------------------------------------------------------

    def _begin_motion(self, motion: _Motion) -> None:
        if self._session != motion.session or self._reference is None or self._session_ended:
            self._finish(motion, REFUSED, "the controller's RSI session changed before the start",
                         kind="no_session")
            return
        if self._safety_latched:
            motion.follower.rate = motion.follower.target_rate = 0.0
        motion.delay_at_start = motion.delay_now = self._delay_seen
        self._motion = motion

    def _stop_motion(self) -> None:
        motion = self._motion
        if motion is not None and motion.guard is not None:  # a guard holds and ends, stopped
            self._abort_motion("safety stop: the guarded place was stopped where it stood",
                               "safety_stop")
        elif motion is not None:
            motion.follower.stop()

    def _resume_motion(self) -> None:
        if self._motion is not None and self._motion.guard is None:
            self._motion.follower.resume()

    def _abort_motion(self, reason: str = "", kind: Optional[str] = None) -> None:
        motion = self._motion
        if motion is not None and not motion.aborting:
            motion.aborting = True
            motion.abort_reason, motion.abort_kind = reason or motion.abort_reason, kind
            if motion.guard is None:
                motion.follower.stop()

    # -- the RSI thread ----------------------------------------------------------------------

    def _run(self) -> None:
        self.realtime_note = make_current_thread_realtime(
            self.config.realtime_priority, self.config.cpu
        )
        self._publisher.events.append(event_msg(DriverEvent.RSI_THREAD,
                                                scheduling=self.realtime_note))
        sock = self._sock
        assert sock is not None
        buffer = bytearray(8192)
        view, buffers = memoryview(buffer), [buffer]
        parse, build, perf, wall = (self._parser.parse, self._template.build, time.perf_counter,
                                    time.time)
        # Kernel arrival stamps: the reply time and the controller's silence are measured from
        # when a datagram arrived, so this thread's own wake-up delay is counted, not hidden.
        stamped = enable_receive_timestamps(sock)
        commands = self._commands
        controller_host = self.config.controller_host
        latencies, ring = self._latencies, LATENCY_WINDOW - 1
        while not self._closing:
            try:
                if stamped:
                    size, ancillary, _, sender = sock.recvmsg_into(buffers, TIMESTAMP_SPACE)
                    received = arrival_time(ancillary, wall() - perf())
                else:
                    size, sender = sock.recvfrom_into(buffer)
                    received = perf()
            except socket.timeout:
                self._run_commands()
                self._check_silence(perf())
                continue
            except OSError:
                if self._closing:
                    break
                raise
            if controller_host is not None and sender[0] != controller_host:
                self._on_foreign(sender)  # not the configured KRC: never a session, no reply
                continue
            try:
                packet = parse(bytes(view[:size]))
            except MalformedDatagram as exc:
                self._on_garbage(exc, sender)
                self._check_silence(received)
                continue
            ipoc = int(packet.ipoc)
            self.wrench = packet.wrench
            refusal = self._not_the_next_cycle(sender, ipoc, received)
            if refusal is not None:  # no reply: it must not step the path
                if sender == self._controller:  # alive, only out of order
                    self._last_heard = received
                self._on_garbage(MalformedDatagram(refusal), sender)
                self._check_silence(received)
                continue
            if commands:
                self._run_commands()
            stop, corrections = self._cycle(packet.actual, packet.delay, received, sender, ipoc)
            sock.sendto(build(stop, corrections, packet.ipoc), sender)
            elapsed = perf() - received
            latencies[self.replies & ring] = elapsed
            self.replies += 1
            motion = self._motion
            if motion is not None:
                if elapsed > motion.max_reply_s:
                    motion.max_reply_s = elapsed
                if motion.result is not None:
                    self._motion = None
        self._run_commands()
        if self._motion is not None:  # closing mid-motion (the controller went quiet)
            self._finish(self._motion, ABORTED, "the driver was stopped during the motion")
            self._motion = None

    def _run_commands(self) -> None:
        commands = self._commands
        while commands:
            commands.popleft()()

    def _opens_session(self, received: float) -> bool:
        """Whether a datagram arriving now starts a new session: after a Stop and a silence
        (RSI_OFF, RSI_ON), or after a silence the controller's own RSI Timeout ended its
        session in. Sooner, the controller still applies corrections from the old reference:
        a new one would send the robot back to where RSI started."""
        if self._reference is None:
            return True
        gap = received - self._last_heard
        if self._session_ended:
            return gap >= self.config.new_session_gap_s
        return gap >= max(self.config.comm_timeout_s,
                          self.config.controller_timeout_packets * self.config.cycle_s)

    def _not_the_next_cycle(self, sender: Any, ipoc: int, received: float) -> Optional[str]:
        """Why a well-formed datagram is not the session controller's next cycle, or None.

        Within a session only its controller steps the path, once per IPOC: a copy of a
        datagram (a duplicate or a replay) or one from another sender would otherwise hand out
        a step the robot never gets, and the next reply would jump two."""
        if self._opens_session(received):
            return None
        if sender != self._controller:
            return "a datagram from {}:{} while the RSI session is with {}:{} (a second " \
                "controller or a spoofed sender?)".format(*sender[:2], *self._controller[:2])
        if ipoc <= self._last_ipoc:
            return "IPOC {} repeats or precedes {} (a duplicated, replayed or reordered " \
                "datagram)".format(ipoc, self._last_ipoc)
        return None

    def _cycle(
        self, actual: List[float], delay: Optional[int], received: float, sender: Any, ipoc: int
    ) -> Tuple[int, List[float]]:
        """Session bookkeeping and this cycle's (stop, corrections)."""
        gap = received - self._last_receive
        if self._motion is not None and gap >= self.config.comm_timeout_s:
            self._lose_motion(gap)  # silence the poll did not see (thread starved)
        if self._opens_session(received):
            self._snapshot = (tuple(actual), received, time.time())  # before it goes live
            self._controller = sender
            self._start_session(actual, delay)
        elif self._lost:  # back within its own timeout: end RSI_MOVECORR where the robot is
            self._end_session()
        self._last_receive = self._last_heard = received
        self._last_ipoc = ipoc
        self._snapshot = (tuple(actual), received, time.time())
        motion = self._motion
        if delay is not None and self._delay_seen is not None and delay > self._delay_seen:
            missed = delay - self._delay_seen
            self._publisher.events.append(event_msg(DriverEvent.LATE_PACKETS, delay=delay,
                                                    new=missed))
            if motion is not None and motion.result is None and motion.guard is None:
                motion.follower.rewind(missed)  # those corrections never moved the robot
        if delay is not None:
            self._delay_seen = delay
        if self._session_ended:
            return 1, self._held
        if motion is None or motion.result is not None:
            return 0, self._held
        motion.delay_now = delay
        return self._motion_step(motion, actual)

    def _motion_step(self, motion: _Motion, actual: List[float]) -> Tuple[int, List[float]]:
        if motion.guard is not None:
            return self._guard_step(motion, actual)
        follower = motion.follower
        if motion.aborting and follower.rate == 0.0:
            self._held = self._corrections(follower.position())
            self._end_session()
            self._finish(motion, ABORTED, motion.abort_reason, kind=motion.abort_kind)
            return 1, self._held
        if not follower.finished:
            self._held = self._corrections(follower.next())
            motion.cycles += 1
            return 0, self._held
        return self._settle_or_complete(motion, actual)

    def _settle_or_complete(self, motion: _Motion,
                            actual: List[float]) -> Tuple[int, List[float]]:
        """After the last command: hold it for the settle cycles, then end completed."""
        if motion.settle_left > 0:
            motion.settle_left -= 1
            return 0, self._held
        self._end_session()
        self._finish(motion, COMPLETED, "", actual=actual)
        return 1, self._held

    def _guard_step(self, motion: _Motion, actual: List[float]) -> Tuple[int, List[float]]:
        """One cycle of a guarded place: its step on this datagram's wrench; held once done.
        (A late packet needs no rewind: each correction is the absolute command.)"""
        guard = motion.guard
        assert guard is not None
        if motion.aborting:  # a collision stop, a safety stop, the driver closing: hold here
            self._end_session()
            self._finish(motion, ABORTED, motion.abort_reason, kind=motion.abort_kind)
            return 1, self._held
        if not guard.done:
            command = self.mapping.to_kuka(guard.step(self.wrench)[self._to_config])
            problem = self._beyond_limits(command, motion.last_command)
            if problem is not None:
                self._end_session()
                self._finish(motion, ABORTED, problem, kind=GUARD_LIMIT)
                return 1, self._held
            motion.last_command = command
            self._held = self._corrections(command)
            motion.cycles += 1
            if guard.done or motion.cycles % GUARD_EVENT_EVERY == 0:
                self._publisher.events.append(event_msg(
                    DriverEvent.GUARD, state=guard.state, cycles=guard.cycles,
                    gap_m=guard.gap_m, press_n=guard.press,
                    wrench=list(self.wrench) if self.wrench is not None else None))
            return 0, self._held
        return self._settle_or_complete(motion, actual)

    def _beyond_limits(self, command: np.ndarray, last: Optional[np.ndarray]) -> Optional[str]:
        """Why a guard's joint command may not go out (an axis' range, correction limit or
        speed), or None."""
        for i, axis in enumerate(self.config.axes):
            value, correction = float(command[i]), float(command[i]) - self._reference[i]
            speed = abs(value - last[i]) / self.config.cycle_s if last is not None else 0.0
            if not axis.minimum <= value <= axis.maximum:
                return "guarded place: {} = {:.3f} {} is outside its range".format(
                    axis.kuka_name, value, axis.unit)
            if not axis.correction_min <= correction <= axis.correction_max:
                return "guarded place: {}'s correction {:.3f} {} is beyond its limit".format(
                    axis.kuka_name, correction, axis.unit)
            if speed > axis.max_speed * self.config.override:
                return "guarded place: {} would move at {:.1f} {}/s, above its {:.1f}".format(
                    axis.kuka_name, speed, axis.unit, axis.max_speed * self.config.override)
        return None

    def _corrections(self, position: List[float]) -> List[float]:
        return [p - r for p, r in zip(position, self._reference)]

    def _start_session(self, actual: List[float], delay: Optional[int]) -> None:
        self._session += 1
        self._reference = list(actual)
        self._held = [0.0] * len(actual)
        self._session_ended = self._lost = False
        self._delay_seen = delay
        self._session_live.set()
        self._publisher.events.append(event_msg(
            DriverEvent.SESSION_STARTED, session=self._session,
            reference=self.mapping.kuka_dict(actual)))

    def _end_session(self) -> None:
        self._session_ended, self._lost = True, False
        self._session_live.clear()

    def _check_silence(self, now: float) -> None:
        if self._reference is None or self._last_receive == 0.0 or self._lost:
            return
        gap = now - self._last_receive
        if gap < self.config.comm_timeout_s:
            return
        if self._motion is not None:
            self._lose_motion(gap)
        elif not self._session_ended:
            self._publisher.events.append(event_msg(DriverEvent.CONTROLLER_SILENT,
                                                    after_s=round(gap, 3)))
        if self._session_ended:
            self._reference = None  # its next datagram is a new RSI_ON
        else:
            self._lost = True
        self._session_live.clear()

    def _lose_motion(self, gap: float) -> None:
        heard = self._last_heard > self._last_receive  # it spoke, out of order (see garbage)
        reason = "no datagram {}from the controller for {:.3f} s (limit {:.3f} s)".format(
            "in order " if heard else "", gap, self.config.comm_timeout_s
        )
        self._fault = "communication lost: " + reason
        self._publisher.events.append(event_msg(DriverEvent.FAULT, reason=self._fault))
        motion = self._motion
        self._motion = None
        self._lost = True
        self._session_live.clear()
        if motion is not None:
            self._finish(motion, COMM_LOST, self._fault, kind=COMM_LOST)

    def _on_foreign(self, sender: Any) -> None:
        """A datagram from an address other than the configured controller's: counted, and
        logged (the first and every 1000th), since on a cell network it is a spoofer or a
        misconfigured second controller."""
        self.foreign += 1
        if self.foreign == 1 or self.foreign % 1000 == 0:
            where = "{}:{}".format(*sender[:2])
            LOG.warning("RSI: ignored %d datagram(s) from %s: only the controller at %s is "
                        "answered ([driver] controller_address)", self.foreign, where,
                        self.config.controller_host)
            self._publisher.events.append(event_msg(DriverEvent.FOREIGN_SENDER,
                                                    count=self.foreign, sender=where))

    def _on_garbage(self, exc: MalformedDatagram, sender: Any) -> None:
        self.garbage += 1
        if self.garbage == 1 or self.garbage % 1000 == 0:
            self._publisher.events.append(event_msg(
                DriverEvent.GARBAGE, count=self.garbage, reason=str(exc),
                sender="{}:{}".format(*sender[:2])))

    def _finish(
        self,
        motion: _Motion,
        status: str,
        reason: str,
        kind: Optional[str] = None,
        actual: Optional[List[float]] = None,
    ) -> None:
        snapshot = self._snapshot
        axes = actual if actual is not None else (snapshot[0] if snapshot else None)
        late = 0
        if motion.delay_at_start is not None and motion.delay_now is not None:
            late = motion.delay_now - motion.delay_at_start
        motion.result = ExecutionResult(
            status,
            reason,
            kind,
            cycles=motion.cycles,
            late=late,
            max_reply_ms=motion.max_reply_s * 1000.0,
            final=self.mapping.kuka_dict(axes) if axes is not None else {},
            final_positions=self.mapping.model_dict(axes) if axes is not None else {},
        )
        if motion.guard is not None:
            motion.guard_result = _guard_ended(motion.guard, status, reason, kind)
        motion.done.set()


def _guard_ended(guard: GuardedPlace, status: str, reason: str,
                 kind: Optional[str]) -> GuardResult:
    """The guard's result: its own (seated, or its fault) when it ended by itself; stopped
    from outside (an abort, lost communication), faulted with that cause."""
    result = guard.result()
    if status == COMPLETED and guard.done:
        return result
    return replace(result, state=FAULTED, fault=kind or status, reason=reason)


def _guard_refused(kind: str, reason: str) -> GuardResult:
    """A guarded place that never started: nothing moved."""
    return GuardResult(FAULTED, kind, "refused: " + reason)
