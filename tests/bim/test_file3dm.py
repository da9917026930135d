import os
import uuid

import numpy as np
import pytest
import rhino3dm
from hrcc.errors import HrccError, UnreadableFileError
from hrcc.examples import drywall_model
from hrcc.meshes import box
from hrcc_rhino import file3dm


def _write_example(tmp_path):
    path = str(tmp_path / "drywall.3dm")
    model = drywall_model()
    file3dm.write_model(model, path)
    return model, path


def test_round_trip_keeps_ids_layers_names_user_text_and_geometry(tmp_path):
    model, path = _write_example(tmp_path)
    again, issues = file3dm.read_model(path)
    assert issues == []
    assert set(model.layers) <= set(again.layers)
    before = {c.object_id: c for c in model}
    assert set(before) == {c.object_id for c in again}
    for c in again:
        original = before[c.object_id]
        assert (c.name, c.layer, c.role) == (original.name, original.layer, original.role)
        assert c.attributes == original.attributes
        assert np.array_equal(c.mesh.vertices, original.mesh.vertices)  # double precision
        assert np.array_equal(c.mesh.faces, original.mesh.faces)


def test_writing_again_what_was_read_changes_nothing(tmp_path):
    _, path = _write_example(tmp_path)
    first, _ = file3dm.read_model(path)
    second_path = str(tmp_path / "again.3dm")
    file3dm.write_model(first, second_path)
    second, _ = file3dm.read_model(second_path)
    assert [c.__data__() for c in first] == [c.__data__() for c in second]


def _file_with(geometry_adder, layer="Target"):
    f3dm = rhino3dm.File3dm()
    f3dm.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Meters
    table = file3dm.LayerTable(f3dm)
    attributes = rhino3dm.ObjectAttributes()
    attributes.LayerIndex = table.index(layer)
    attributes.Name = "Solid"
    attributes.SetUserString("Id", "solid-1")
    geometry_adder(f3dm, attributes)
    return f3dm


def test_a_brep_without_render_meshes_is_reported_by_name_and_id(tmp_path):
    brep = rhino3dm.Brep.CreateFromBox(rhino3dm.Box(rhino3dm.BoundingBox(0, 0, 0, 1, 1, 1)))
    f3dm = _file_with(lambda f, a: f.Objects.AddBrep(brep, a))
    model, issues = file3dm.model_from_3dm(f3dm)
    assert model.components[0].mesh is None
    (issue,) = issues
    assert issue.kind == "no-mesh"
    assert "Brep geometry has no mesh" in issue.message and "render meshes" in issue.message
    assert issue.component.label == "Id 'solid-1', name 'Solid'"


def test_extrusion_without_mesh_is_reported_and_a_curve_is_ignored():
    circle = rhino3dm.Circle(0.5).ToNurbsCurve()
    extrusion = rhino3dm.Extrusion.Create(circle, 1.0, True)
    f3dm = _file_with(lambda f, a: f.Objects.AddExtrusion(extrusion, a))
    f3dm.Objects.AddCurve(circle, f3dm.Objects[0].Attributes)
    _, issues = file3dm.model_from_3dm(f3dm)
    assert [i.kind for i in issues] == ["no-mesh", "ignored-geometry"]


def test_millimetre_models_are_converted_to_metres():
    def add(f, a):
        f.Objects.AddMesh(file3dm.rhino_mesh(box([0, 0, 0], [1000, 500, 100])), a)
        a.SetUserString("GripFrame", '{"point":[500,250,50],"xaxis":[1,0,0],"yaxis":[0,1,0]}')

    f3dm = _file_with(add)
    f3dm.Settings.ModelUnitSystem = rhino3dm.UnitSystem.Millimeters
    model, _ = file3dm.model_from_3dm(f3dm)
    (c,) = model.components
    assert np.allclose(c.mesh.bounds()[1], [1.0, 0.5, 0.1])


def test_quads_are_split_into_triangles():
    mesh = rhino3dm.Mesh()
    for x, y in [(0, 0), (1, 0), (1, 1), (0, 1)]:
        mesh.Vertices.Add(x, y, 0)
    mesh.Faces.AddFace(0, 1, 2, 3)
    mesh.Faces.AddFace(0, 1, 2)
    vertices, faces = file3dm.geometry_mesh(mesh)
    assert vertices.shape == (4, 3)
    assert sorted(map(tuple, faces.tolist())) == [(0, 1, 2), (0, 1, 2), (0, 2, 3)]


@pytest.mark.parametrize(
    "content, fragment",
    [
        (b"", "empty"),
        (b"hello, this is text\n" * 10, "not a Rhino .3dm file"),
        (os.urandom(4096), "not a Rhino .3dm file"),
        (file3dm.MAGIC + b"      80" + os.urandom(200), "damaged or truncated"),
    ],
)
def test_unreadable_files_raise_with_the_reason(tmp_path, content, fragment):
    path = tmp_path / "broken.3dm"
    path.write_bytes(content)
    with pytest.raises(UnreadableFileError, match=fragment) as info:
        file3dm.open_3dm(str(path))
    assert info.value.exit_code == 2


def test_truncated_file_is_unreadable(tmp_path):
    _, path = _write_example(tmp_path)
    data = open(path, "rb").read()
    cut = tmp_path / "cut.3dm"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(UnreadableFileError, match="truncated"):
        file3dm.open_3dm(str(cut))
    with pytest.raises(UnreadableFileError, match="no such file"):
        file3dm.open_3dm(str(tmp_path / "missing.3dm"))


def test_atomic_write_keeps_the_original_when_writing_fails(tmp_path, monkeypatch):
    model, path = _write_example(tmp_path)
    original = open(path, "rb").read()
    f3dm = file3dm.file_from_model(model)
    monkeypatch.setattr(rhino3dm.File3dm, "Write", lambda self, p, v: False)
    with pytest.raises(HrccError, match="nothing was changed"):
        file3dm.write_3dm_atomic(f3dm, path)
    assert open(path, "rb").read() == original
    assert [p for p in os.listdir(tmp_path) if p.endswith(".tmp")] == []


def test_backup_and_read_only_target(tmp_path):
    model, path = _write_example(tmp_path)
    original = open(path, "rb").read()
    f3dm = file3dm.file_from_model(model)
    f3dm.Objects.AddPoint(rhino3dm.Point3d(0, 0, 0))
    file3dm.write_3dm_atomic(f3dm, path, backup=True)
    assert open(path + ".bak", "rb").read() == original
    with pytest.raises(HrccError, match="does not exist"):
        file3dm.write_3dm_atomic(f3dm, str(tmp_path / "nowhere" / "x.3dm"))
    occupied = tmp_path / "occupied.3dm"
    occupied.mkdir()  # a folder where the file should go: the rename must fail cleanly
    with pytest.raises(HrccError, match="cannot write"):
        file3dm.write_3dm_atomic(f3dm, str(occupied))
    assert [p for p in os.listdir(tmp_path) if p.endswith(".tmp")] == []


def test_object_ids_survive_and_are_uuids(tmp_path):
    model, path = _write_example(tmp_path)
    again, _ = file3dm.read_model(path)
    for c in again:
        uuid.UUID(c.object_id)


def test_a_read_only_file_is_never_overwritten_even_by_root(tmp_path):
    import os
    import stat

    import rhino3dm
    from hrcc.errors import HrccError
    from hrcc_rhino.file3dm import write_3dm_atomic

    target = tmp_path / "locked.3dm"
    target.write_bytes(b"original")
    os.chmod(target, stat.S_IRUSR | stat.S_IRGRP)
    with pytest.raises(HrccError, match="read-only; nothing was written"):
        write_3dm_atomic(rhino3dm.File3dm(), str(target))
    assert target.read_bytes() == b"original"


def test_an_updated_model_keeps_its_permissions_and_a_new_one_gets_a_plain_files(tmp_path):
    """A model shared in a project folder (group-writable) stays so after an in-place update,
    and a new file gets what a plain write gives (0666 less the umask), not a temporary
    file's owner-only 0600."""
    model, path = _write_example(tmp_path)
    os.chmod(path, 0o664)
    file3dm.write_3dm_atomic(file3dm.file_from_model(model), path, backup=True)
    assert os.stat(path).st_mode & 0o777 == 0o664
    assert os.stat(path + ".bak").st_mode & 0o777 == 0o664
    umask = os.umask(0o022)
    try:
        fresh = str(tmp_path / "fresh.3dm")
        file3dm.write_3dm_atomic(file3dm.file_from_model(model), fresh)
    finally:
        os.umask(umask)
    assert os.stat(fresh).st_mode & 0o777 == 0o644
