"""What the Grasshopper components in ``grasshopper/`` compute, as plain functions.

Each ``grasshopper/<Name>/code.py`` is a thin ``RunScript`` calling one function here with its
inputs (buttons are booleans that are true for the one solution in which they are pressed)
and converting frames to Rhino planes. The session lives in ``sticky`` like the commands'.
Frames come out in the document's units (the wire is in metres), as the highlight is drawn.
"""

from typing import TYPE_CHECKING, Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from hrcc.errors import HrccError
from hrcc.frames import frame_from_matrix, matrix_from_frame_data
from hrcc.wire import Choice

from .client import CONNECT_TIMEOUT
from .rhino_commands import OWNER_KEY, STICKY_KEY, close_session
from .session import Session

if TYPE_CHECKING:
    from compas.geometry import Frame

Message = Dict[str, Any]


def guarded(component: Any, function: Any, *args: Any, fallback: Any = None) -> Any:
    """``function(*args)``; a user error becomes the component's red message, not a crash."""
    try:
        return function(*args)
    except HrccError as exc:
        if component is not None:
            component.AddRuntimeMessage(_error_level(), exc.message)
        return fallback


def _error_level() -> Any:
    try:
        from Grasshopper.Kernel import GH_RuntimeMessageLevel
    except ImportError:  # outside Grasshopper (tests): the level's name will do
        return "Error"
    return GH_RuntimeMessageLevel.Error


def connect(sticky: Dict[str, Any], url: str, connect: bool, document_factory: Any,
            owner: str = "grasshopper", timeout: float = CONNECT_TIMEOUT
            ) -> Tuple[Optional[Session], bool, str]:
    """(session, connected, status line) for a latched Toggle ``connect``.

    True opens a session to ``url``, or keeps the open one (shared with the other components
    and the Hrcc* commands). False closes the session only when this component (``owner``)
    opened it: a Button, false again on release, must not end a session others use."""
    session = sticky.get(STICKY_KEY)
    mine = session is not None and sticky.get(OWNER_KEY) == owner
    if session is not None and not session.client.connected:  # lost: of use to no one
        close_session(sticky)
        session = None
    if not connect:
        if mine and session is not None:
            close_session(sticky)
        return None, False, "disconnected"
    if session is not None and session.client.url != url:
        if not mine:
            raise HrccError(f"a session to {session.client.url} is open (HrccConnect or another "
                            "Connect component): disconnect it there, or connect to that URL")
        close_session(sticky)
        session = None
    if session is None:
        session = Session.connect(url, document_factory(), timeout=timeout)
        sticky[STICKY_KEY], sticky[OWNER_KEY] = session, owner
    return session, session.client.connected, session.describe()


def _require(session: Optional[Session]) -> Session:
    if session is None:
        raise HrccError("no session: connect the Connect component's output")
    return session


def push(session: Optional[Session], push: bool, chunk_vertices: Optional[int] = None,
         start: bool = False) -> str:
    """Push the document (button ``push``) and/or start the task (button ``start``)."""
    if not push and not start:
        return "press push to send the model, then start to run the task"
    lines = []
    if push:
        options = {"max_vertices": int(chunk_vertices)} if chunk_vertices else {}
        result = _require(session).push(**options)
        lines.append(f"{result.components} components pushed in {result.chunks} chunk(s)")
    if start:
        lines.append(_require(session).start())
    return "\n".join(lines)


# The HrccPrompt component's buttons, named as its inputs: a choice each, and "accept" (yes
# to a suggestion, in the paper's word).
ACCEPT = "accept"
BUTTONS = (Choice.YES, Choice.PICK, ACCEPT, Choice.ADJUST, Choice.MANUAL, Choice.PREVIEW,
           Choice.APPROVE, Choice.REPLAN, Choice.SKIP, Choice.RESUME, Choice.RETRY, Choice.ABORT)


def prompt(
    session: Optional[Session],
    pressed: Dict[str, bool],
    target: Optional[str] = None,
    translation: Sequence[float] = (0.0, 0.0, 0.0),
    rotation_deg: Sequence[float] = (0.0, 0.0, 0.0),
) -> Tuple[Message, Optional["Frame"], Optional[Message]]:
    """(the open prompt, its suggested frame, the decision sent by a pressed button or None)."""
    session = _require(session)
    sent = None
    buttons = [name for name in BUTTONS if pressed.get(name)]
    if len(buttons) > 1:
        raise HrccError("press one decision button at a time (got {})".format(", ".join(buttons)))
    if buttons:
        sent = _press(session, buttons[0], target, translation, rotation_deg)
    current = session.prompt or {}
    return current, suggested_frame(current, _per_metre(session)), sent


def _press(session: Session, button: str, target, translation, rotation_deg) -> Message:
    if button == Choice.YES:
        return session.confirm()
    if button == Choice.PICK:
        if not target:
            raise HrccError("pick: give the Id of the component to install next in 'target'")
        return session.confirm(target)
    if button == ACCEPT:
        return session.accept()
    if button == Choice.ADJUST:
        return session.adjust(list(translation or (0.0, 0.0, 0.0)),
                              list(rotation_deg or (0.0, 0.0, 0.0)))
    return getattr(session, str(button))()


def follow(session: Optional[Session], component: Any, expire: Any = None) -> None:
    """Re-solve ``component`` whenever a new prompt arrives (once per component)."""
    if session is None or component is None:
        return
    expire = expire or _expire_later
    session.follow(lambda prompt: expire(component), key=id(component))


def _expire_later(component: Any) -> None:
    import Grasshopper

    document = component.OnPingDocument()
    if document is not None:  # not while a solution runs: schedule the next one
        document.ScheduleSolution(
            5, Grasshopper.Kernel.GH_Document.GH_ScheduleDelegate(
                lambda _: component.ExpireSolution(False))
        )


def preview_joints(session: Optional[Session]) -> Tuple[List[str], List[float]]:
    """(joint names, values) of the preview robot, for a robot visualisation component."""
    joints = session.preview_joints if session is not None else {}
    return list(joints), list(joints.values())


def _per_metre(session: Session) -> float:
    """Document units per metre (1000 in a millimetre document); 1 without a Rhino document."""
    per_metre = getattr(session.document, "per_metre", None)
    return float(per_metre) if per_metre is not None else 1.0


def document_frame(matrix: Any, per_metre: float) -> "Frame":
    """A pose in metres as a compas Frame in document units (the axes stay unit vectors)."""
    scaled = np.array(matrix, dtype=float)
    scaled[:3, 3] *= per_metre
    return frame_from_matrix(scaled)


def suggested_frame(prompt_msg: Optional[Message], per_metre: float = 1.0) -> Optional["Frame"]:
    frame = ((prompt_msg or {}).get("suggestion") or {}).get("frame")
    if not frame:
        return None
    return document_frame(matrix_from_frame_data(frame, "suggestion"), per_metre)


def as_built_records(session: Optional[Session], refresh: bool
                     ) -> Tuple[List[str], List["Frame"], List[str]]:
    """(design Ids, as-built frames in document units, sources) of the server's records."""
    if not refresh:
        return [], [], []
    session = _require(session)
    records = session.client.as_built()
    per_metre = _per_metre(session)
    return ([r.design_id for r in records.records],
            [document_frame(r.frame, per_metre) for r in records.records],
            [r.source.value for r in records.records])  # plain text for Grasshopper


def update_model(session: Optional[Session], update: bool) -> str:
    if not update:
        return "press update to write the as-built records into the document"
    summary = _require(session).update()
    return (f"{len(summary.added)} as-built instance(s) added, {len(summary.already_present)} "
            f"already present, {len(summary.moved_targets)} Target(s) moved to As-Designed, "
            f"{len(summary.stacks)} stack(s) written")
