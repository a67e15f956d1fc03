"""models.surface: hole filling and outward winding."""

import numpy as np


def test_fill_holes_on_open_and_closed_meshes():
    import trimesh

    from animrecon.models.surface import fill_holes

    closed = trimesh.creation.icosphere(2)
    again = fill_holes(closed)  # open3d returns garbage indices for a closed mesh: not called then
    assert again.is_watertight and len(again.faces) == len(closed.faces)
    opened = trimesh.Trimesh(closed.vertices, closed.faces[5:], process=False)
    filled = fill_holes(opened)
    assert filled.is_watertight and filled.faces.max() < len(closed.vertices) and filled.volume > 0


def test_outward_winding_against_trimesh():
    """Two closed bodies, some faces flipped, one body inside out: outward() gives the faces
    trimesh's fix_normals gives (the independent reference), each face's vertices in its order."""
    import trimesh

    from animrecon.models.surface import outward

    a, b = trimesh.creation.icosphere(2), trimesh.creation.icosphere(1)
    b.apply_translation([3.0, 0, 0])
    b.invert()
    F = np.vstack([a.faces, b.faces + len(a.vertices)])
    flip = np.random.default_rng(0).random(len(F)) < 0.1
    F[flip] = F[flip][:, ::-1]
    V = np.vstack([a.vertices, b.vertices])
    ours, reference = trimesh.Trimesh(V, F, process=False), trimesh.Trimesh(V, F, process=False)
    outward(ours)
    trimesh.repair.fix_normals(reference)
    assert ours.is_winding_consistent and ours.volume > 0
    np.testing.assert_array_equal(ours.faces, reference.faces)
