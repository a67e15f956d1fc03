"""An independent reading of a glTF skinned animation, in a few lines of numpy (no pygltflib,
no animrecon): the node hierarchy, TRS, inverse bind matrices and weights, per the glTF 2.0
specification. Used to check what animrecon's exporter writes."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np

_DTYPES = {5126: np.float32, 5121: np.uint8, 5123: np.uint16, 5125: np.uint32}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def load(path: Path) -> tuple[dict, bytes]:
    raw = Path(path).read_bytes()
    if raw[:4] == b"glTF":
        n = struct.unpack_from("<I", raw, 12)[0]
        doc = json.loads(raw[20:20 + n])
        return doc, raw[20 + n + 8:]
    doc = json.loads(raw)
    return doc, base64.b64decode(doc["buffers"][0]["uri"].split(",", 1)[1])


def read(doc: dict, blob: bytes, index: int) -> np.ndarray:
    a = doc["accessors"][index]
    view = doc["bufferViews"][a["bufferView"]]
    dtype, width = _DTYPES[a["componentType"]], _WIDTH[a["type"]]
    start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
    return np.frombuffer(blob, dtype, a["count"] * width, start).reshape(a["count"], width).astype(np.float64)


def trs(node: dict) -> np.ndarray:
    x, y, z, w = node.get("rotation", [0, 0, 0, 1])
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    M = np.eye(4)
    M[:3, :3] = R * np.array(node.get("scale", [1, 1, 1]))
    M[:3, 3] = node.get("translation", [0, 0, 0])
    return M


def posed_vertices(path: Path, frame: int | None) -> np.ndarray:
    """The skinned mesh's vertices (N, 3) at keyframe ``frame`` of the first animation (None:
    the nodes as they stand)."""
    doc, blob = load(path)
    nodes = [dict(n) for n in doc["nodes"]]
    if frame is not None:
        anim = doc["animations"][0]
        for ch in anim["channels"]:
            sampler = anim["samplers"][ch["sampler"]]
            nodes[ch["target"]["node"]][ch["target"]["path"]] = read(doc, blob, sampler["output"])[frame].tolist()
    world = [None] * len(nodes)

    def visit(i: int, parent: np.ndarray) -> None:
        world[i] = parent @ trs(nodes[i])
        for c in nodes[i].get("children", []):
            visit(c, world[i])

    for root in doc["scenes"][doc.get("scene", 0)]["nodes"]:
        visit(root, np.eye(4))
    mesh_node = next(n for n in nodes if "skin" in n)
    skin = doc["skins"][mesh_node["skin"]]
    ibm = read(doc, blob, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    joint_mats = np.stack([world[j] for j in skin["joints"]]) @ ibm
    attrs = doc["meshes"][mesh_node["mesh"]]["primitives"][0]["attributes"]
    v = read(doc, blob, attrs["POSITION"])
    vh = np.concatenate([v, np.ones((len(v), 1))], 1)
    out = np.zeros((len(v), 4))
    s = 0
    while f"JOINTS_{s}" in attrs:
        J = read(doc, blob, attrs[f"JOINTS_{s}"]).astype(int)
        W = read(doc, blob, attrs[f"WEIGHTS_{s}"])
        for k in range(4):
            out += W[:, k, None] * np.einsum("nij,nj->ni", joint_mats[J[:, k]], vh)
        s += 1
    return out[:, :3]


def node_positions(path: Path, names: list[str], frame: int) -> np.ndarray:
    """World positions (K, 3) of the named nodes at keyframe ``frame`` of their own tracks."""
    doc, blob = load(path)
    nodes = doc["nodes"]
    anim = doc["animations"][0]
    moved = {ch["target"]["node"]: read(doc, blob, anim["samplers"][ch["sampler"]]["output"])[frame]
             for ch in anim["channels"] if ch["target"]["path"] == "translation"}
    index = {n.get("name"): i for i, n in enumerate(nodes)}
    return np.stack([moved[index[n]] for n in names])
