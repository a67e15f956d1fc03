import numpy as np
import pytest
import torch

from animrecon.core.cameras import Cameras
from animrecon.render.mesh import soft_silhouette
from tests.core.test_metrics import ring_cameras


def views(c, size):
    """The cameras of a dict of K, dist, R, t arrays, at a square image ``size``."""
    f = lambda k: torch.as_tensor(c[k])  # noqa: E731
    n = len(c["K"])
    return Cameras(f("K"), f("dist"), f("R"), f("t"), torch.tensor([[size, size]] * n), [f"cam{i}" for i in range(n)])


def cams(n=3, size=64, f=120.0):
    c = ring_cameras(n, radius=3.0)
    c["K"][:, 0, 0] = c["K"][:, 1, 1] = f
    c["K"][:, 0, 2] = c["K"][:, 1, 2] = (size - 1) / 2
    return {k: torch.as_tensor(v) for k, v in c.items()}


def box(scale=1.0):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=2, radius=0.5 * scale)
    return torch.as_tensor(m.vertices), torch.as_tensor(m.faces, dtype=torch.long)


def test_small_sigma_matches_the_hard_ray_cast_silhouette():
    from animrecon.synth.bee import build_bee
    from animrecon.synth.render import RayRenderer
    from animrecon.synth.rig import ring_rig

    t = build_bee()
    c = ring_rig(6, (128, 128), np.random.default_rng(0), target=(0.0, 0.0, -2.0))
    hard = RayRenderer(c, t.faces.numpy(), t.vertex_colors.numpy(), t.part_labels.numpy()).render(t.vertices.numpy()).mask
    soft = soft_silhouette(t.vertices, t.faces, views(c, 128), sigma=1e-3)
    S = soft.numpy() > 0.5
    assert (S & hard).sum() / (S | hard).sum() >= 0.99


def test_soft_silhouette_outline_does_not_grow_on_a_fine_mesh():
    """A mesh of faces much smaller than a pixel (a sphere of 20,480 faces at 40 px across):
    the soft silhouette's one-half level stays at the outline (the face buffer's pixels, the
    ray caster's), where SoftRas's OR over every face near a pixel grows it by about a pixel
    at sigma 0.5 px^2 (reconstructed beside it from the same faces)."""
    import trimesh

    from animrecon.render.mesh import render_mesh

    m = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    V, F = torch.as_tensor(m.vertices), torch.as_tensor(m.faces, dtype=torch.long)
    c = cams(1, size=64, f=120.0)
    r = render_mesh(V, F, views(c, 64), sigma=0.5)
    hard = r.face_index[0] >= 0
    soft = r.silhouette[0] > 0.5
    assert (soft ^ hard).sum() <= 0.01 * hard.sum()
    # the radius of the disc both see: 0.5 / 3 * 120 = 20 px
    assert abs(float(hard.sum()) - np.pi * 20 ** 2) < 0.03 * np.pi * 20 ** 2
    # SoftRas's OR of every face within the blur radius, from the same probabilities
    from animrecon.render.mesh import _signed_d2, near_pairs, project

    cam = views(c, 64)
    uv = project(V, cam.K[0], cam.dist[0], cam.R[0], cam.t[0])
    tri = uv[F]
    area = (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1]) - (tri[:, 1, 1] - tri[:, 0, 1]) * (tri[:, 2, 0] - tri[:, 0, 0])
    face, px, py, edge, param, inside = near_pairs(tri, area < 0, float(np.sqrt(0.5 * np.log(1e4))), 64, 64)
    prob = torch.sigmoid(-_signed_d2(tri, face, torch.stack([px, py], -1).double(), edge, param, inside) / 0.5)
    acc = torch.zeros(64 * 64, dtype=torch.float64).index_add(0, py * 64 + px, torch.log1p(-prob.clamp(max=1 - 1e-7)))
    softras = (1 - torch.exp(acc)).reshape(64, 64) > 0.5
    assert (softras & ~hard).sum() > 0.08 * hard.sum()


def test_views_batched_equal_single_views():
    V, F = box()
    c = cams(3)
    all_views = soft_silhouette(V, F, views(c, 64), sigma=2.0)
    for i in range(3):
        one = soft_silhouette(V, F, views(c, 64).select([i]), sigma=2.0)
        torch.testing.assert_close(one[0], all_views[i])
    assert all_views.max() > 0.99 and all_views.min() < 1e-3


def test_gradcheck_float64():
    V = torch.tensor([[0.0, 0, 0], [0.4, 0.05, 0], [0.1, 0.45, 0.05], [0.15, 0.1, 0.4]], dtype=torch.float64)
    F = torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    c = cams(1, size=16, f=30.0)

    def f(v):
        return soft_silhouette(v, F, views(c, 16), sigma=4.0)

    assert torch.autograd.gradcheck(f, (V.clone().requires_grad_(),), eps=1e-6, atol=1e-5)


def test_gradient_descent_pulls_the_mesh_onto_a_target_mask():
    V, F = box()
    c = cams(3)
    target = soft_silhouette(V + torch.tensor([0.25, -0.15, 0.1], dtype=torch.float64), F, views(c, 64), sigma=1e-3).detach() > 0.5
    shift = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([shift], lr=0.02)

    def iou():
        s = soft_silhouette(V + shift, F, views(c, 64), sigma=1e-3) > 0.5
        return float((s & target).sum() / (s | target).sum())

    before = iou()
    for _ in range(60):
        opt.zero_grad()
        s = soft_silhouette(V + shift, F, views(c, 64), sigma=2.0)
        ((s - target.double()) ** 2).mean().backward()
        opt.step()
    after = iou()
    assert after > before + 0.1 and after > 0.9


def test_nothing_in_view_is_empty():
    V, F = box()
    c = cams(1)
    far = V + torch.tensor([0.0, 0.0, 100.0], dtype=torch.float64)  # behind camera 0? far away: tiny
    s = soft_silhouette(V * 0 + torch.tensor([50.0, 50.0, 50.0], dtype=torch.float64), F, views(c, 64))
    assert s.shape == (1, 64, 64) and float(s.max()) < 1e-3
    assert torch.isfinite(soft_silhouette(far, F, views(c, 64))).all()


def test_flat_colour_inside_the_silhouette_and_background_outside():
    from animrecon.render.mesh import render_mesh

    V, F = box()
    c = cams(2)
    colors = torch.tensor([0.2, 0.6, 0.9], dtype=torch.float64).expand(len(V), 3)
    out = render_mesh(V, F, views(c, 64), colors=colors, sigma=0.1,
                      background=(1.0, 0.0, 0.0))
    inside = out.silhouette > 0.99
    outside = out.silhouette < 1e-4
    assert inside.sum() > 100 and outside.sum() > 100
    torch.testing.assert_close(out.rgb[inside], colors[0].expand(int(inside.sum()), 3), atol=1e-6, rtol=0)
    torch.testing.assert_close(out.rgb[outside], torch.tensor([1.0, 0, 0], dtype=torch.float64).expand(int(outside.sum()), 3),
                               atol=1e-3, rtol=0)


def test_hard_colours_are_the_ray_casters_pixels():
    """hard_colours: the ray caster's mask exactly (every pixel), vertex colours interpolated
    inside (a colour linear in x comes back linear), the background outside."""
    from animrecon.render.mesh import hard_colours, hard_silhouettes
    from animrecon.synth.bee import build_bee
    from animrecon.synth.render import RayRenderer
    from animrecon.synth.rig import ring_rig

    t = build_bee()
    c = ring_rig(2, (96, 96), np.random.default_rng(1), target=(0.0, 0.0, -2.0))
    hard = RayRenderer(c, t.faces.numpy(), t.vertex_colors.numpy(), t.part_labels.numpy()).render(t.vertices.numpy()).mask
    x = t.vertices[:, 0]
    colors = torch.stack([(x - x.min()) / (x.max() - x.min()), torch.full_like(x, 0.5), torch.zeros_like(x)], 1)
    rgb = hard_colours(t.vertices, t.faces, colors, views(c, 96), background=(0.0, 0.0, 1.0))
    mine = ~(rgb == torch.tensor([0.0, 0.0, 1.0], dtype=rgb.dtype)).all(-1)
    assert np.array_equal(mine.numpy(), hard)
    assert np.array_equal(hard_silhouettes(t.vertices[None], t.faces, views(c, 96))[:, 0].astype(bool), hard)
    assert torch.allclose(rgb[mine][:, 1], torch.tensor(0.5, dtype=rgb.dtype)) and float(rgb[mine][:, 0].std()) > 0.1


def test_depth_and_face_index_match_the_ray_caster():
    import open3d as o3d

    from animrecon.render.mesh import render_mesh
    from animrecon.synth.render import camera_rays, ray_array

    V, F = box()
    c = cams(2)
    out = render_mesh(V, F, views(c, 64), sigma=1e-3)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(V.numpy().astype(np.float32)), o3d.core.Tensor(F.numpy().astype(np.uint32)))
    cn = {k: v.numpy() for k, v in c.items()} | {"image_size": np.tile([64, 64], (2, 1))}
    for i, (origin, dirs) in enumerate(camera_rays(cn)):
        rays = ray_array(origin, dirs)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t_hit = hit["t_hit"].numpy()
        zc = (dirs @ cn["R"][i].T)[..., 2]
        ref = np.where(np.isfinite(t_hit), t_hit * zc, np.inf)
        ours = out.depth[i].numpy()
        both = np.isfinite(ref) & np.isfinite(ours)
        assert (np.isfinite(ref) != np.isfinite(ours)).mean() < 0.01  # coverage agrees up to edge pixels
        np.testing.assert_allclose(ours[both], ref[both], rtol=1e-4)
        same_face = out.face_index[i].numpy()[both] == hit["primitive_ids"].numpy()[both]
        assert same_face.mean() > 0.97
        b = out.barycentrics[i][torch.as_tensor(both)]
        torch.testing.assert_close(b.sum(-1), torch.ones(len(b), dtype=torch.float64))


def test_rgb_gradients_reach_the_colours():
    from animrecon.render.mesh import render_mesh

    V, F = box()
    c = cams(1)
    colors = torch.full((len(V), 3), 0.5, dtype=torch.float64, requires_grad=True)
    out = render_mesh(V, F, views(c, 32), colors=colors, sigma=1.0)
    out.rgb[..., 0].sum().backward()
    assert colors.grad[:, 0].abs().sum() > 0 and colors.grad[:, 1:].abs().sum() == 0


def test_near_pairs_match_a_brute_force_loop_and_do_not_depend_on_the_chunk():
    from animrecon.render.mesh import near_pairs

    rng = np.random.default_rng(3)
    W, H, radius = 23, 17, 1.7
    tri = torch.as_tensor(rng.uniform(-4, 26, (12, 3, 2)))
    keep = torch.as_tensor(rng.random(12) < 0.8)

    def seg(p, a, b):
        e = b - a
        s = np.clip(np.dot(p - a, e) / max(np.dot(e, e), 1e-12), 0, 1)
        return np.linalg.norm(a + s * e - p)

    expect = set()
    for f in np.flatnonzero(keep.numpy()):
        a, b, c = tri[f].numpy()
        for y in range(H):
            for x in range(W):
                p = np.array([x, y], float)
                cr = [(v - u)[0] * (p - u)[1] - (v - u)[1] * (p - u)[0] for u, v in ((a, b), (b, c), (c, a))]
                inside = all(v >= 0 for v in cr) or all(v <= 0 for v in cr)
                if inside or min(seg(p, a, b), seg(p, b, c), seg(p, c, a)) < radius:
                    expect.add((int(f), x, y))
    for chunk in (1 << 22, 50, 1):
        face, px, py, edge, param, inside = near_pairs(tri, keep, radius, W, H, chunk=chunk)
        assert set(zip(face.tolist(), px.tolist(), py.tolist())) == expect
        assert len(face) == len(expect)  # no pair twice
    with pytest.raises(MemoryError, match="blur radius"):
        near_pairs(tri, keep, radius, W, H, chunk=50, max_pairs=10)


def test_visible_vertices_are_the_front_half_of_a_sphere():
    """The face buffer's vertices against geometry: on a convex sphere a vertex is seen when
    its normal faces the camera (well inside the rim) and hidden when it faces away."""
    from animrecon.core.cameras import camera_centers
    from animrecon.render.mesh import render_mesh, visible_vertices

    V, F = box()
    c = cams(3, size=96)
    seen = visible_vertices(render_mesh(V, F, views(c, 96)).face_index, F, len(V))
    centres = camera_centers(c["R"], c["t"])
    for k in range(3):
        toward = ((V / V.norm(dim=1, keepdim=True)) * (centres[k] - V) / (centres[k] - V).norm(dim=1, keepdim=True)).sum(1)
        assert seen[k][toward > 0.3].all() and not seen[k][toward < -0.3].any()


def test_vertex_normals_of_a_regular_tetrahedron_point_out_from_its_centre_and_match_trimesh():
    """Each corner of a regular tetrahedron meets three equal faces: its normal is its own
    direction from the centre; on a stretched icosphere, the sum of trimesh's face normals
    weighted by its face areas (a loop over the faces) agrees."""
    import trimesh

    from animrecon.render.mesh import vertex_normals

    v = torch.tensor([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=torch.float64)
    f = torch.tensor([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    assert trimesh.Trimesh(v.numpy(), f.numpy()).is_winding_consistent
    n = vertex_normals(v, f)
    assert torch.allclose(n, v / v.norm(dim=1, keepdim=True), atol=1e-12)
    ico = trimesh.creation.icosphere(2)
    ico.apply_scale([1.0, 1.3, 0.8])  # faces of different sizes
    ours = vertex_normals(torch.as_tensor(ico.vertices), torch.as_tensor(ico.faces)).numpy()
    theirs = np.zeros_like(ico.vertices)
    for face, normal, area in zip(ico.faces, ico.face_normals, ico.area_faces):
        theirs[face] += normal * area
    assert np.allclose(ours, theirs / np.linalg.norm(theirs, axis=1, keepdims=True), atol=1e-9)
    assert torch.autograd.gradcheck(lambda x: vertex_normals(x, f), v.clone().requires_grad_())


def test_lambert_keeps_a_lit_surface_and_dims_the_rest_by_the_directional_share():
    from animrecon.render.mesh import lambert

    colors = torch.tensor([[0.8, 0.4, 0.2], [0.8, 0.4, 0.2], [0.5, 0.5, 0.5]], dtype=torch.float64)
    normals = torch.tensor([[0.0, 0, 1], [0, 0, -1], [0, 0.6, 0.8]], dtype=torch.float64)  # facing, away, at 36.9 deg
    light, share = torch.tensor([0.0, 0, 1], dtype=torch.float64), torch.tensor(0.5, dtype=torch.float64)
    out = lambert(colors, normals, light, share)
    assert torch.allclose(out[0], colors[0])  # full light: the albedo
    assert torch.allclose(out[1], colors[1] * 0.5)  # ambient only
    assert torch.allclose(out[2], colors[2] * (0.5 + 0.5 * 0.8))
    assert torch.equal(lambert(colors, normals, light, torch.tensor(0.0, dtype=torch.float64)), colors)  # unlit
    args = (colors.clone().requires_grad_(), normals, light.clone().requires_grad_(), share.clone().requires_grad_())
    assert torch.autograd.gradcheck(lambert, args)


def test_outline_target_is_one_inside_and_the_nearest_faces_sigmoid_outside():
    from animrecon.render.mesh import outline_target

    m = torch.zeros(2, 6, 8)
    m[0, :, :3] = 1.0  # a binary mask: the outline half a pixel right of column 2's centres
    m[1, :, :3], m[1, :, 3] = 1.0, 0.3  # area-averaged: column 3 is 0.3 covered, its centre 0.2 px out
    t = outline_target(m, sigma=0.5)
    sig = lambda d: 1 / (1 + np.exp(d * d / 0.5))  # noqa: E731
    assert t.shape == m.shape and t.dtype == m.dtype
    np.testing.assert_allclose(t[0, :, :3], 1.0)
    np.testing.assert_allclose(t[0, :, 3:], np.broadcast_to(sig(np.arange(5) + 0.5), (6, 5)), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(t[1, :, 3], sig(0.2), rtol=1e-6)
    np.testing.assert_allclose(t[1, :, 4], sig(1.5), rtol=1e-6)  # the distance to column 2's centres
    assert float(outline_target(torch.zeros(5, 5), 0.5).abs().sum()) == 0.0


def test_a_soft_silhouette_fitted_to_the_outline_target_keeps_its_size():
    """The soft silhouette's L2 against the binary mask is least for a sphere drawn smaller
    than the one that made the mask (the pixels just outside the outline are up to 0.38, those
    inside about 1); against :func:`outline_target` it is least at the sphere's own size."""
    import trimesh

    from animrecon.render.mesh import outline_target, render_mesh

    m = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    V, F = torch.as_tensor(m.vertices), torch.as_tensor(m.faces, dtype=torch.long)
    cam = views(cams(1, size=64, f=120.0), 64)
    mask = (render_mesh(V, F, cam, sigma=0.5).face_index[0] >= 0).double()
    target = outline_target(mask, 0.5)
    ks = np.linspace(0.95, 1.05, 21)
    sil = [render_mesh(V * k, F, cam, sigma=0.5, buffers=False).silhouette[0] for k in ks]
    best = lambda t: ks[int(np.argmin([float(((s - t) ** 2).sum()) for s in sil]))]  # noqa: E731
    assert abs(best(target) - 1.0) <= 0.005
    assert best(mask) <= 0.99
