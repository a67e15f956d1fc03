"""glTF 2.0 of a skinned, animated template (Blender, three.js, any glTF viewer), and back.

Conventions. glTF is right-handed, y-up, in metres. animrecon's world (its ``units``, its up
axis: ``z`` for every shipped model and synth scene) is carried over by one similarity
``C = sigma P`` (sigma: metres per unit; P: the signed axis permutation that takes the up axis
to +y; for z-up, x stays, z -> y, y -> -z) applied to every transform as ``C M C^-1``: a
rotation stays a rotation and an axis-aligned scale an axis-aligned scale, so each node keeps
glTF's translation / rotation / scale form, and the skinned vertices are C times animrecon's.

Scene, for a template of B bones (:mod:`animrecon.core.kinematics` for the maths):

- node ``<name>`` (the armature): the global similarity, translation gamma and rotation phi
  animated, the global scale s static; its child is the root bone;
- one node per bone, named as the bone, holding its rigid frame in its parent's
  (:func:`~animrecon.core.kinematics.joint_locals`): rotation animated per frame, translation
  static (the parent's scale times the rest offset);
- with per-bone scales beta (a fit), a leaf ``<bone>.scale`` under each bone holding beta_b:
  glTF compounds a node's scale into its children, animrecon's bone scales do not, so the
  skin's joints are these leaves; without, the bone nodes are the joints;
- the mesh node (at the scene's root: glTF ignores a skinned mesh node's transform): POSITION
  (the individual's rest surface, fitted offsets included), NORMAL, COLOR_0, JOINTS_n /
  WEIGHTS_n (all influences, four per set, or the strongest ``max_influences`` renormalised),
  and animrecon's parts and mirror vertices as ``_PART`` and ``_MIRROR`` (float);
- a node ``keypoints`` with one empty child per keypoint, its translation animated (frames
  where it is missing are left out of its track);
- one animation, the frames at their recorded times (frame number / fps), LINEAR.

The skin's extras (``animrecon``) keep what glTF has no place for (joint limits, locked axes,
bone pairs, part names, the keypoint map, units and up axis), so that
:func:`read_gltf_template` gives back the template exactly; a glTF from elsewhere (Blender,
one armature) imports with defaults for those (see docs/export.md).
"""

from __future__ import annotations

import base64
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from animrecon.errors import AnimreconError
from animrecon.io.registry import TEMPLATE_FORMATS

METRES = {"m": 1.0, "cm": 0.01, "mm": 0.001}  # metres per unit
UPS = ("z", "y", "x", "-z", "-y", "-x")
FLOAT, UBYTE, USHORT, UINT = 5126, 5121, 5123, 5125
DTYPES = {FLOAT: np.float32, UBYTE: np.uint8, USHORT: np.uint16, UINT: np.uint32, 5120: np.int8, 5122: np.int16}
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963


@dataclass
class Motion:
    """A posed template over T frames: times (T,) s, theta (T, B, 3), rotation (T, 3),
    translation (T, 3) (world units), beta (B, 3), scale (3,)."""

    times: np.ndarray
    theta: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    beta: np.ndarray
    scale: np.ndarray


@dataclass
class Keypoints:
    """Named points over time: times (T,) s, points (T, K, 3) world units, NaN where missing."""

    names: list[str]
    times: np.ndarray
    points: np.ndarray


def axes(up: str, units: str) -> tuple[np.ndarray, float]:
    """(P (3, 3), sigma) of the similarity from animrecon's world to glTF's (module docstring)."""
    if up not in UPS:
        raise AnimreconError(f"up axis {up!r}: expected one of {', '.join(UPS)}")
    if units not in METRES:
        raise AnimreconError(f"units {units!r}: glTF is in metres, and only {', '.join(METRES)} convert")
    u = np.zeros(3)
    u["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
    x = np.eye(3)[1] if up[-1] == "x" else np.eye(3)[0]
    return np.stack([x, u, np.cross(x, u)]), METRES[units]


def matrix_to_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) x, y, z, w (glTF's order) of rotation matrices (..., 3, 3),
    each track's signs made continuous along its first axis (so interpolation takes the short way)."""
    import torch

    from animrecon.core.rotations import matrix_to_quat_wxyz

    q = matrix_to_quat_wxyz(torch.as_tensor(np.asarray(R, np.float64))).numpy()
    q = np.concatenate([q[..., 1:], q[..., :1]], -1)
    if q.ndim > 1 and len(q) > 1:
        flip = np.cumprod(np.where(np.sum(q[1:] * q[:-1], -1) < 0, -1.0, 1.0), axis=0)
        q[1:] *= flip[..., None]
    return q


class _Buffers:
    """The one binary buffer of a glTF and its accessors."""

    def __init__(self, gltf):
        self.gltf, self.data = gltf, bytearray()

    def add(self, array: np.ndarray, component: int = FLOAT, target: int | None = None, bounds: bool = False,
            normalized: bool = False) -> int:
        from pygltflib import Accessor, BufferView

        dtype = DTYPES[component]
        a = np.ascontiguousarray(np.asarray(array).astype(dtype))
        width = int(np.prod(a.shape[1:])) if a.ndim > 1 else 1
        self.data.extend(b"\0" * (-len(self.data) % 4))
        self.gltf.bufferViews.append(BufferView(buffer=0, byteOffset=len(self.data), byteLength=a.nbytes, target=target))
        self.data.extend(a.tobytes())
        flat = a.reshape(len(a), -1)
        acc = Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=component, count=len(a),
                       type=TYPES[width], normalized=normalized or None,
                       min=flat.min(0).tolist() if bounds else None, max=flat.max(0).tolist() if bounds else None)
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def influences(weights, max_influences: int | None) -> tuple[np.ndarray, np.ndarray, int]:
    """Joints and weights (N, 4 n) of sparse skinning weights (N, B), strongest first, padded
    with zero weights, n sets of four; with ``max_influences``, only the strongest that many per
    vertex, renormalised. Returns (joints, weights, vertices pruned)."""
    W = weights.coalesce()
    v, b = W.indices().numpy()
    w = W.values().double().numpy()
    keep = w > 0
    v, b, w = v[keep], b[keep], w[keep]
    order = np.lexsort((-w, v))
    v, b, w = v[order], b[order], w[order]
    N = W.shape[0]
    counts = np.bincount(v, minlength=N)
    rank = np.arange(len(v)) - np.repeat(np.cumsum(counts) - counts, counts)
    most = int(counts.max(initial=1))
    n = most if max_influences is None else min(most, int(max_influences))
    pruned = int((counts > n).sum())
    sel = rank < n
    J = np.zeros((N, 4 * -(-n // 4)), np.int64)
    Wt = np.zeros(J.shape)
    J[v[sel], rank[sel]], Wt[v[sel], rank[sel]] = b[sel], w[sel]
    Wt /= np.maximum(Wt.sum(1, keepdims=True), 1e-300)
    return J, Wt, pruned


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """:func:`animrecon.render.mesh.vertex_normals`, with +y where a vertex has none (glTF wants
    unit normals)."""
    import torch

    from animrecon.render.mesh import vertex_normals

    n = vertex_normals(torch.as_tensor(vertices), torch.as_tensor(faces, dtype=torch.long)).numpy()
    return np.where(np.linalg.norm(n, axis=1, keepdims=True) > 0.5, n, np.array([0.0, 1.0, 0.0], n.dtype))


def _metadata(template, up: str) -> dict:
    """What the skin's extras keep (module docstring)."""
    M = template.keypoint_map.coalesce()
    k, v = M.indices().tolist()
    return {"units": template.units, "up": up, "joint_limits": template.joint_limits.double().tolist(),
            "locked_axes": template.locked_axes.bool().tolist(), "bone_pairs": template.bone_pairs.tolist(),
            "part_names": list(template.part_names),
            "keypoints": {"names": list(template.keypoint_names), "keypoint": k, "vertex": v,
                          "weight": M.values().double().tolist()}}


class _Scene:
    """Builds the glTF of a template (and motion, keypoints) in glTF space."""

    def __init__(self, up: str, units: str, name: str):
        from pygltflib import GLTF2, Asset, Scene

        self.P, self.sigma = axes(up, units)
        self.up, self.name = up, name
        self.gltf = GLTF2(asset=Asset(generator="animrecon", version="2.0"), scenes=[Scene(nodes=[])], scene=0)
        self.buf = _Buffers(self.gltf)
        self.channels: list[tuple[int, str, np.ndarray, np.ndarray]] = []  # node, path, times, values

    def point(self, x: np.ndarray) -> np.ndarray:
        return self.sigma * np.asarray(x, np.float64) @ self.P.T

    def rotation(self, R: np.ndarray) -> np.ndarray:
        return self.P @ np.asarray(R, np.float64) @ self.P.T

    def node(self, name: str, parent: int | None = None, **trs) -> int:
        from pygltflib import Node

        clean = {k: [float(x) for x in v] for k, v in trs.items() if v is not None}
        self.gltf.nodes.append(Node(name=name, **clean))
        i = len(self.gltf.nodes) - 1
        (self.gltf.scenes[0].nodes if parent is None else self.gltf.nodes[parent].children).append(i)
        return i

    def skeleton(self, template, motion: Motion | None) -> tuple[int, list[int]]:
        """The armature and bone nodes (and scale leaves); returns (armature, skin joints)."""
        import torch

        from animrecon.core.kinematics import joint_locals

        B = template.num_bones
        if motion is None:
            motion = Motion(np.zeros(1), np.zeros((1, B, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.ones((B, 3)), np.ones(3))
        f64 = lambda x: torch.as_tensor(np.asarray(x, np.float64))  # noqa: E731
        R, off = (x.numpy() for x in joint_locals(f64(motion.theta), f64(template.rest_transforms.double()),
                                                     template.parents, f64(motion.beta)))
        off = np.broadcast_to(off, R.shape[:-1])
        Rg = self.rotation(R)  # (T, B, 3, 3)
        q = matrix_to_xyzw(Rg)
        arm_q = matrix_to_xyzw(self.rotation(_rotvec_matrix(motion.rotation)))
        arm = self.node(self.name, translation=self.point(motion.translation[0]), rotation=arm_q[0],
                        scale=np.abs(self.P) @ motion.scale)
        nodes, joints, scaled = [], [], not np.allclose(motion.beta, 1.0)
        for b in range(B):
            parent = arm if template.parents[b] < 0 else nodes[int(template.parents[b])]
            nodes.append(self.node(template.bone_names[b], parent, translation=self.point(off[0, b]), rotation=q[0, b]))
            joints.append(self.node(f"{template.bone_names[b]}.scale", nodes[b], scale=np.abs(self.P) @ motion.beta[b])
                          if scaled else nodes[b])
            if scaled:
                self.gltf.nodes[joints[b]].extras = {"animrecon": {"scale_of": template.bone_names[b]}}
            if len(motion.times) > 1:
                self.channels.append((nodes[b], "rotation", motion.times, q[:, b]))
        if len(motion.times) > 1:
            self.channels += [(arm, "translation", motion.times, self.point(motion.translation)),
                              (arm, "rotation", motion.times, arm_q)]
        return arm, joints

    def mesh(self, template, joints: list[int], arm: int, colors: np.ndarray | None,
             max_influences: int | None) -> tuple[int, int]:
        """The skinned mesh and its skin; returns (vertices whose weights were pruned, weights per vertex)."""
        from pygltflib import Attributes, Mesh, Primitive, Skin

        V = self.point(template.vertices.double().numpy())
        F = template.faces.numpy()
        rgb = np.clip(np.asarray(template.vertex_colors.double().numpy() if colors is None else colors), 0, 1)
        J, W, pruned = influences(template.weights, max_influences)
        attrs = Attributes(POSITION=self.buf.add(V, target=ARRAY_BUFFER, bounds=True),
                           NORMAL=self.buf.add(_vertex_normals(V, F), target=ARRAY_BUFFER),
                           COLOR_0=self.buf.add(rgb, target=ARRAY_BUFFER))
        comp = UBYTE if template.num_bones < 256 else USHORT
        for s in range(J.shape[1] // 4):
            setattr(attrs, f"JOINTS_{s}", self.buf.add(J[:, 4 * s:4 * s + 4], comp, ARRAY_BUFFER))
            setattr(attrs, f"WEIGHTS_{s}", self.buf.add(W[:, 4 * s:4 * s + 4], target=ARRAY_BUFFER))
        attrs._PART = self.buf.add(template.part_labels.numpy(), target=ARRAY_BUFFER)
        attrs._MIRROR = self.buf.add(template.mirror.numpy(), target=ARRAY_BUFFER)
        indices = self.buf.add(F.reshape(-1), UINT, ELEMENT_ARRAY_BUFFER)
        self.gltf.meshes.append(Mesh(name=self.name, primitives=[Primitive(attributes=attrs, indices=indices, mode=4)]))
        A = template.rest_transforms.double().numpy()
        bind = np.tile(np.eye(4), (len(A), 1, 1))
        bind[:, :3, :3], bind[:, :3, 3] = self.rotation(A[:, :3, :3]), self.point(A[:, :3, 3])
        ibm = np.linalg.inv(bind).transpose(0, 2, 1).reshape(-1, 16)  # column-major
        self.gltf.skins.append(Skin(name=self.name, joints=joints, skeleton=arm, inverseBindMatrices=self.buf.add(ibm),
                                    extras={"animrecon": _metadata(template, self.up)}))
        from pygltflib import Node

        self.gltf.nodes.append(Node(name=f"{self.name} mesh", mesh=0, skin=0))
        self.gltf.scenes[0].nodes.append(len(self.gltf.nodes) - 1)
        return pruned, J.shape[1]

    def keypoints(self, kp: Keypoints) -> None:
        group = self.node("keypoints")
        for k, name in enumerate(kp.names):
            seen = np.isfinite(kp.points[:, k]).all(-1)
            first = kp.points[np.argmax(seen), k] if seen.any() else np.zeros(3)
            node = self.node(name, group, translation=self.point(first))
            self.gltf.nodes[node].extras = {"animrecon": {"keypoint": name}}
            if seen.sum() > 1:
                self.channels.append((node, "translation", kp.times[seen], self.point(kp.points[seen, k])))

    def animation(self, name: str) -> None:
        from pygltflib import Animation, AnimationChannel, AnimationChannelTarget, AnimationSampler

        if not self.channels:
            return
        anim, inputs = Animation(name=name, channels=[], samplers=[]), {}
        for node, path, times, values in self.channels:
            key = times.tobytes()
            if key not in inputs:
                inputs[key] = self.buf.add(times[:, None], bounds=True)
            anim.samplers.append(AnimationSampler(input=inputs[key], output=self.buf.add(values), interpolation="LINEAR"))
            anim.channels.append(AnimationChannel(sampler=len(anim.samplers) - 1,
                                                  target=AnimationChannelTarget(node=node, path=path)))
        self.gltf.animations.append(anim)

    def save(self, path: Path, binary: bool) -> None:
        from pygltflib import Buffer

        from animrecon.io.artifact import atomic_path

        data = bytes(self.buf.data) + b"\0" * (-len(self.buf.data) % 4)
        if binary:
            self.gltf.buffers = [Buffer(byteLength=len(data))]
            self.gltf.set_binary_blob(data)
            content = b"".join(self.gltf.save_to_bytes())
        else:
            uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
            self.gltf.buffers = [Buffer(byteLength=len(data), uri=uri)]
            content = self.gltf.to_json().encode()
        with atomic_path(Path(path)) as tmp:
            tmp.write_bytes(content)


def _rotvec_matrix(rotvec: np.ndarray) -> np.ndarray:
    import torch

    from animrecon.core.rotations import rotvec_to_matrix

    return rotvec_to_matrix(torch.as_tensor(np.asarray(rotvec, np.float64))).numpy()


def write_gltf(path: Path, template=None, motion: Motion | None = None, keypoints: Keypoints | None = None, *,
               binary: bool = True, up: str = "z", units: str = "m", max_influences: int | None = None,
               colors: np.ndarray | None = None, name: str = "animrecon", animation: str = "animrecon") -> dict:
    """Write the glTF (``binary``: .glb) of ``template`` (rest mesh as given: the individual's,
    offsets included), posed by ``motion`` and with ``keypoints``; either may be None, and the
    template too (keypoints only). Returns a summary (nodes, influences, vertices pruned)."""
    scene = _Scene(up, template.units if template is not None else units, name)
    summary = {"pruned": 0, "influences": 0}
    if template is not None:
        arm, joints = scene.skeleton(template, motion)
        summary["pruned"], summary["influences"] = scene.mesh(template, joints, arm, colors, max_influences)
    if keypoints is not None:
        scene.keypoints(keypoints)
    scene.animation(animation)
    scene.save(path, binary)
    summary["nodes"] = len(scene.gltf.nodes)
    return summary


# -- reading ------------------------------------------------------------------------------


def _load(path: Path):
    from pygltflib import GLTF2, BufferFormat

    head = path.read_bytes()[:12]
    binary = head[:4] == b"glTF"
    if binary and (len(head) < 12 or struct.unpack("<I", head[4:8])[0] != 2):
        raise AnimreconError(f"{path}: a binary glTF header, but not of version 2 (or cut short)")
    try:
        gltf = GLTF2().load_binary(str(path)) if binary else GLTF2().load_json(str(path))
    except (ValueError, KeyError, TypeError, IndexError, AttributeError, struct.error, UnicodeDecodeError) as exc:
        raise AnimreconError(f"{path}: not a readable glTF file ({type(exc).__name__}: {exc})") from None
    if gltf is None or not gltf.nodes:
        raise AnimreconError(f"{path}: not a readable glTF file (no nodes)")
    if any(b.uri and not b.uri.startswith("data:") for b in gltf.buffers):
        gltf.convert_buffers(BufferFormat.DATAURI)  # external .bin files beside it, read as pygltflib finds them
    if any(b.uri for b in gltf.buffers):
        gltf.convert_buffers(BufferFormat.BINARYBLOB)
    return gltf


def accessor(gltf, index: int, path: Path) -> np.ndarray:
    """The values (count, width) of accessor ``index`` as float64 (normalized integers scaled to 0..1)."""
    widths = {v: k for k, v in TYPES.items()}
    if not isinstance(index, int) or not 0 <= index < len(gltf.accessors):
        raise AnimreconError(f"{path}: accessor {index} does not exist (the file has {len(gltf.accessors)})")
    a = gltf.accessors[index]
    if a.componentType not in DTYPES or a.type not in widths or a.bufferView is None \
            or not 0 <= a.bufferView < len(gltf.bufferViews) or not a.count:
        raise AnimreconError(f"{path}: accessors[{index}] has no data animrecon reads (componentType "
                             f"{a.componentType}, type {a.type}, bufferView {a.bufferView}, count {a.count})")
    dtype, width = DTYPES[a.componentType], widths[a.type]
    view = gltf.bufferViews[a.bufferView]
    blob = gltf.binary_blob()
    item = np.dtype(dtype).itemsize * width
    stride = view.byteStride or item
    start = (view.byteOffset or 0) + (a.byteOffset or 0)
    if blob is None or start + stride * (a.count - 1) + item > len(blob):
        raise AnimreconError(f"{path}: accessor {index} runs past the end of its buffer")
    raw = np.lib.stride_tricks.as_strided(np.frombuffer(blob, np.uint8, offset=start), (a.count, item), (stride, 1))
    out = np.ascontiguousarray(raw).view(dtype).reshape(a.count, width).astype(np.float64)
    if a.normalized:
        out /= np.iinfo(dtype).max
    return out


def _skinned_primitives(gltf, path: Path):
    """(mesh node, skin, primitives) of the file's one skinned mesh."""
    if not gltf.skins:
        raise AnimreconError(f"{path}: no skin (a template needs a mesh skinned to an armature)")
    if len(gltf.skins) > 1:
        raise AnimreconError(f"{path}: {len(gltf.skins)} skins; a template is one armature (export one from Blender)")
    users = [n for n in gltf.nodes if n.skin == 0 and n.mesh is not None]
    if not users:
        raise AnimreconError(f"{path}: no mesh node uses the skin")
    prims = gltf.meshes[users[0].mesh].primitives
    for k, p in enumerate(prims):
        if (p.mode if p.mode is not None else 4) != 4:
            raise AnimreconError(f"{path}: meshes[{users[0].mesh}].primitives[{k}]: mode {p.mode}; only triangles (4) import")
        for key in ("POSITION", "JOINTS_0", "WEIGHTS_0"):
            if getattr(p.attributes, key, None) is None:
                raise AnimreconError(f"{path}: meshes[{users[0].mesh}].primitives[{k}] has no {key} attribute")
    return users[0], gltf.skins[0], prims


def _mesh_arrays(gltf, prims, path: Path, color) -> dict:
    """Vertices, faces, colours, weights (sparse entries) and custom attributes, primitives joined."""
    out = {k: [] for k in ("V", "F", "rgb", "wv", "wj", "ww", "_PART", "_MIRROR")}
    base = 0
    for p in prims:
        a = p.attributes
        V = accessor(gltf, a.POSITION, path)
        F = accessor(gltf, p.indices, path).reshape(-1, 3) if p.indices is not None else np.arange(len(V)).reshape(-1, 3)
        out["V"].append(V)
        out["F"].append(F.astype(np.int64) + base)
        out["rgb"].append(accessor(gltf, a.COLOR_0, path)[:, :3] if a.COLOR_0 is not None else np.tile(np.asarray(color, np.float64), (len(V), 1)))
        s = 0
        while getattr(a, f"JOINTS_{s}", None) is not None:
            if getattr(a, f"WEIGHTS_{s}", None) is None:
                raise AnimreconError(f"{path}: JOINTS_{s} without WEIGHTS_{s}")
            J, W = accessor(gltf, getattr(a, f"JOINTS_{s}"), path), accessor(gltf, getattr(a, f"WEIGHTS_{s}"), path)
            out["wv"].append(np.repeat(np.arange(len(V)) + base, 4))
            out["wj"].append(J.astype(np.int64).ravel())
            out["ww"].append(W.ravel())
            s += 1
        for key in ("_PART", "_MIRROR"):
            idx = getattr(a, key, None)
            out[key].append(None if idx is None else accessor(gltf, idx, path)[:, 0].round().astype(np.int64) + (base if key == "_MIRROR" else 0))
        base += len(V)
    return {k: (np.concatenate(v) if v and all(x is not None for x in v) else None) for k, v in out.items()}


def _bones(gltf, skin, path: Path) -> tuple[list[int], list[int], list[str], np.ndarray]:
    """The armature's bones in topological order: for each, its skin joint, its parent bone
    (-1: root), its name and its bind transform (inverse of the inverse bind matrix), in glTF space."""
    parent_of = {c: i for i, n in enumerate(gltf.nodes) for c in (n.children or [])}
    ibm = (accessor(gltf, skin.inverseBindMatrices, path).reshape(-1, 4, 4).transpose(0, 2, 1)
           if skin.inverseBindMatrices is not None else np.tile(np.eye(4), (len(skin.joints), 1, 1)))
    if len(ibm) != len(skin.joints):
        raise AnimreconError(f"{path}: skins[0]: {len(ibm)} inverse bind matrices for {len(skin.joints)} joints")
    if any(not 0 <= j < len(gltf.nodes) for j in skin.joints):
        raise AnimreconError(f"{path}: skins[0].joints names a node the file does not have ({len(gltf.nodes)} nodes)")
    bone_node = []  # a joint that only holds its bone's scale (our fits' '.scale' leaves) stands for its parent
    for j in skin.joints:
        extra = (gltf.nodes[j].extras or {}).get("animrecon", {})
        bone_node.append(parent_of[j] if "scale_of" in extra else j)
    index = {n: k for k, n in enumerate(bone_node)}

    def parent_bone(k: int) -> int:
        n = parent_of.get(bone_node[k])
        while n is not None and n not in index:
            n = parent_of.get(n)
        return -1 if n is None else index[n]

    parents = [parent_bone(k) for k in range(len(bone_node))]
    roots = [k for k, p in enumerate(parents) if p < 0]
    if len(roots) != 1:
        raise AnimreconError(f"{path}: the skin's joints form {len(roots)} trees; a template has one root bone")
    order, todo = [], roots
    while todo:  # breadth first: parents before children
        order += todo
        todo = [k for k in range(len(parents)) if parents[k] in todo]
    if all(p < k for k, p in enumerate(parents)):
        order = list(range(len(parents)))  # already in topological order: keep the file's
    new = {k: i for i, k in enumerate(order)}
    names = [gltf.nodes[bone_node[k]].name or f"bone{k}" for k in order]
    return order, [new[parents[k]] if parents[k] >= 0 else -1 for k in order], names, np.linalg.inv(ibm[order])


def _pruned(W: np.ndarray, max_influences: int | None, min_weight: float) -> np.ndarray:
    """Dense weights (N, B) with entries below ``min_weight`` of their row's total dropped and
    all but the strongest ``max_influences`` per row."""
    W = np.where(W >= min_weight * W.sum(1, keepdims=True), W, 0.0)
    if max_influences is not None and max_influences < W.shape[1]:
        kth = -np.sort(-W, axis=1)[:, max_influences - 1:max_influences]
        W = np.where(W >= kth, W, 0.0)
    return W


@TEMPLATE_FORMATS.register("gltf", "glTF 2.0 (.glb / .gltf) with one skinned mesh (Blender, or animrecon export)",
                           lambda p: p.is_file() and p.suffix.lower() in (".glb", ".gltf"))
def read_gltf_template(path: Path, up: str = "z", units: str = "m", max_influences: int | None = None,
                       min_weight: float = 0.0, joint_limit_deg: float = 180.0, color=(0.7, 0.7, 0.7)):
    """A :class:`~animrecon.models.template.Template` from a skinned glTF (.glb or .gltf):
    ours gives back what it was written from (the skin's extras say its units and up axis);
    another (one armature, e.g. from Blender) is read as y-up metres into ``up`` and ``units``,
    with joint limits of +-``joint_limit_deg``, no keypoints, bone pairs from L/R names, one part,
    no mirror map, ``color`` where it has no COLOR_0. Weights below ``min_weight`` are dropped and at most ``max_influences`` kept
    per vertex (import-template's settings), then renormalised."""
    import torch

    from animrecon.io.pig import pair_bones_by_name
    from animrecon.models.template import Template, sparse_from_coo

    path = Path(path)
    gltf = _load(path)
    _, skin, prims = _skinned_primitives(gltf, path)
    meta = (skin.extras or {}).get("animrecon", {})
    up, units = meta.get("up", up), meta.get("units", units)
    P, sigma = axes(up, units)
    m = _mesh_arrays(gltf, prims, path, color)
    order, parents, names, bind = _bones(gltf, skin, path)
    N, B = len(m["V"]), len(order)
    R = P.T @ bind[:, :3, :3] @ P
    U, _, Vt = np.linalg.svd(R)
    if np.abs(R - U @ Vt).max() > 1e-4:
        raise AnimreconError(f"{path}: skins[0]: a bind pose scales or shears a bone (apply the armature's scale "
                             "in Blender: Ctrl+A, All Transforms)")
    rest = np.tile(np.eye(4), (B, 1, 1))
    rest[:, :3, :3], rest[:, :3, 3] = U @ Vt, bind[:, :3, 3] @ P / sigma
    joint = {old: new for new, old in enumerate(order)}
    keep = m["ww"] > 0
    if keep.any() and m["wj"][keep].max() >= B:
        raise AnimreconError(f"{path}: JOINTS_n name joint {m['wj'][keep].max()}; the skin has {B}")
    W = np.zeros((N, B))
    np.add.at(W, (m["wv"][keep], np.array([joint[j] for j in m["wj"][keep]], dtype=np.int64)), m["ww"][keep])
    W = _pruned(W, max_influences, min_weight)
    total = W.sum(1)
    if (total <= 0).any():
        raise AnimreconError(f"{path}: {(total <= 0).sum()} vertices have no skin weight")
    W /= total[:, None]
    v, b = np.nonzero(W)
    kp = meta.get("keypoints", {"names": [], "keypoint": [], "vertex": [], "weight": []})
    f = lambda x, dt=torch.float64: torch.as_tensor(np.asarray(x), dtype=dt)  # noqa: E731
    lim = np.radians(joint_limit_deg)
    limits = meta.get("joint_limits", np.tile([-lim, lim], (B, 3, 1)))
    part_names = meta.get("part_names", ["body"])
    pairs = meta.get("bone_pairs", pair_bones_by_name(names))
    return Template(
        vertices=f(m["V"] @ P / sigma), faces=f(m["F"], torch.long), bone_names=names, parents=f(parents, torch.long),
        rest_transforms=f(rest), weights=sparse_from_coo(v, b, W[v, b], (N, B), torch.float64),
        keypoint_names=list(kp["names"]),
        keypoint_map=sparse_from_coo(np.asarray(kp["keypoint"], np.int64), np.asarray(kp["vertex"], np.int64),
                                     np.asarray(kp["weight"], np.float64), (len(kp["names"]), N), torch.float64),
        joint_limits=f(limits), locked_axes=f(meta.get("locked_axes", np.zeros((B, 3), bool)), torch.bool),
        bone_pairs=f(np.asarray(pairs, np.int64).reshape(-1, 2), torch.long),
        mirror=f(m["_MIRROR"] if m["_MIRROR"] is not None else np.arange(N), torch.long),
        part_labels=f(m["_PART"] if m["_PART"] is not None else np.zeros(N), torch.long), part_names=list(part_names),
        vertex_colors=f(m["rgb"]), units=units)
