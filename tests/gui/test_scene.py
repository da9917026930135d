"""The browser twin's scene: MovingUrdf sends only what moves, and sends it right; a big site is
merged in chunks that a change re-sends alone."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import viser
from hrcc.meshes import box
from hrcc.twin_view import Display, Drawable
from hrcc_server.description import robot_description
from hrcc_server.gui.scene import MovingUrdf, SceneRenderer, _urdf
from viser.extras import ViserUrdf


@pytest.fixture(scope="module")
def server():
    server = viser.ViserServer("127.0.0.1", 0, verbose=False)
    yield server
    server.stop()


def frame_poses(robot: ViserUrdf) -> list[np.ndarray]:
    return [np.concatenate([frame.wxyz, frame.position]) for frame in robot._joint_frames]


def test_moving_urdf_places_every_frame_as_viser_does(server) -> None:
    text = robot_description()
    reference = ViserUrdf(server, _urdf(text), root_node_name="/reference")
    moving = MovingUrdf(server, _urdf(text), root_node_name="/moving")
    rng = np.random.default_rng(7)
    for _ in range(5):  # the first update is viser's own; later ones only the movable joints
        q = np.concatenate([[rng.uniform(0, 3)], rng.uniform(-1, 1, 6)])
        reference.update_cfg(q)
        moving.update_cfg(q)
        for ours, theirs in zip(frame_poses(moving), frame_poses(reference)):
            np.testing.assert_allclose(ours, theirs, atol=1e-9)


def test_moving_urdf_leaves_fixed_joints_alone(server) -> None:
    moving = MovingUrdf(server, _urdf(robot_description()), root_node_name="/alone")
    moving.update_cfg(np.zeros(7))
    assert moving._moving is not None
    names = [joint.name for joint, _ in moving._moving]
    assert names == ["joint_e1", *(f"joint_a{i}" for i in range(1, 7))]


BOXES = [box((0.2 * i, 0, 0), (0.2 * i + 0.1, 0.1, 0.1)) for i in range(1000)]


def _site(n: int, detected: set[int] = frozenset()) -> SimpleNamespace:
    """A view of n As-Designed boxes, those in ``detected`` found by perception (red); the
    meshes are the same objects from view to view, as the GUI keeps them per model."""
    drawables = []
    for i in range(n):
        display = Display.DETECTED if i in detected else Display.AS_DESIGNED
        color, opacity = ((200, 30, 30), 1.0) if i in detected else ((230, 200, 0), 0.6)
        drawables.append(Drawable(
            key=f"{display}/c{i}", component=f"c{i}", role="As-Designed", display=display,
            mesh=BOXES[i], pose=np.eye(4),
            color=color, opacity=opacity))
    return SimpleNamespace(drawables=drawables)


def test_a_big_site_is_a_few_merged_nodes_and_a_change_resends_its_chunks_only(server) -> None:
    renderer = SceneRenderer(server)
    renderer.draw(_site(1000))
    nodes = dict(renderer._groups)
    assert 2 <= len(nodes) <= 8, "1,000 components in a few chunks, not one node each"
    assert len(renderer.drawn_keys()) == 1000
    renderer.draw(_site(1000, detected={17}))  # perception found one: it turns red
    replaced = [k for k, (handle, *_) in renderer._groups.items()
                if k not in nodes or nodes[k][0] is not handle]
    assert len(replaced) == 2, "the component's old chunk and its new one, nothing else"
    red = [members for handle, _, members in renderer._groups.values()
           if "as-designed/c17" not in members and "detected/c17" in members]
    assert len(red) == 1 and red[0] == ["detected/c17"]
    assert sum(len(m) for _, _, m in renderer._groups.values()) == 1000
