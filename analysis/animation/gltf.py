"""glTF 2.0 binary (``.glb``) export of the animated face, and a numpy evaluator of it.

The file reproduces :func:`analysis.animation.deform.deform` exactly (to float32):

- the mesh is the face at rest in metres (glTF's unit; its axes are the head frame's:
  +y up, the face looking along +z, +x the speaker's left), with a skin of two joints,
  ``head`` (fixed) and its child ``jaw`` placed at the TMJ centre; each vertex's skin
  weights are ``(1 - w, w)`` for its jaw weight w (one joint at weight 1 where w is 0 or 1);
- 18 morph targets, one per component (x, y, z) of the displacements of P1, P2, P2b
  (upper region) and of P3, P2, P2b relative to the jaw (lower region); target k holds
  the Eq. 9 coefficient of its source times the unit vector of its component, and its
  animated weight is that displacement component in mm
  (:func:`analysis.animation.deform.source_displacements`);
- vertex colours (``COLOR_0``: skin, the lips redder) when the lip contour is known;
- one animation with, per output frame, the morph weights and the jaw's rotation
  (about x, the TMJ angle from rest) and translation (the centre moved by (0, ty, tz)).

glTF applies the morph targets first and the skin after, which is the order of
:mod:`analysis.animation.deform`. :func:`evaluate_glb` computes the vertices of a
``.glb`` frame by the glTF rules, for tests and checks.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from analysis.animation.deform import jaw_motion, source_displacements, _as_frames
from analysis.animation.face_mesh import FaceMesh, vertex_normals
from analysis.animation.regions import LOWER_SOURCES, UPPER_SOURCES, FaceWeights
from analysis.errors import WorkbenchError
from analysis.session.files import atomic_binary

MM = 1e-3
"""Metres per millimetre."""
_FLOAT, _UINT, _USHORT, _UBYTE = 5126, 5125, 5123, 5121
_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_DTYPES = {_FLOAT: np.float32, _UINT: np.uint32, _USHORT: np.uint16, _UBYTE: np.uint8}


def target_names() -> list[str]:
    """Names of the 18 morph targets, e.g. ``"upper P1 x"``, in their order."""
    return [f"{region} {m} {c}" for region, sources in (("upper", UPPER_SOURCES),
                                                      ("lower", LOWER_SOURCES))
            for m in sources for c in "xyz"]


class _Builder:
    """Accumulates the binary buffer, buffer views and accessors."""

    def __init__(self):
        self.chunks: list[bytes] = []
        self.length = 0
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, array: np.ndarray, kind: str, *, target: int | None = None,
            bounds: bool = False) -> int:
        a = np.ascontiguousarray(array)
        ctype = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint32): _UINT,
                 np.dtype(np.uint16): _USHORT, np.dtype(np.uint8): _UBYTE}[a.dtype]
        data = a.tobytes()
        view = {"buffer": 0, "byteOffset": self.length, "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        pad = (-len(data)) % 4
        self.chunks.append(data + b"\0" * pad)
        self.length += len(data) + pad
        n = _SIZES[kind]
        acc = {"bufferView": len(self.views) - 1, "componentType": ctype,
               "count": int(a.size // n), "type": kind}
        if bounds:
            flat = a.reshape(-1, n)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def glb_document(weights: FaceWeights, times: np.ndarray, displacements: np.ndarray,
                 tmj, *, lip_outline: np.ndarray | None = None) -> tuple[dict, bytes]:
    """The glTF JSON and binary buffer of an animated face.

    Parameters
    ----------
    weights : FaceWeights
    times : (n,) ndarray
        Frame instants, s (strictly increasing).
    displacements : (n, 4, 3) ndarray
        P1..P4 from rest, mm.
    tmj : TMJMotion or (n, 3) ndarray
        As for :func:`analysis.animation.deform.deform`.
    lip_outline : (k,) int ndarray, optional
        The mesh's outer lip contour (``FaceMesh.lip_outline``): vertex colours
        (``COLOR_0``, lips redder than the skin) are written when given.

    Returns
    -------
    document : dict
    binary : bytes
    """
    d, _ = _as_frames(displacements)
    times = np.asarray(times, dtype=float)
    if times.shape != (len(d),) or len(d) == 0 or np.any(np.diff(times) <= 0):
        raise WorkbenchError("the animation's frame times must be strictly increasing, one per frame")
    R, T = jaw_motion(tmj, len(d))
    upper, lower = source_displacements(weights, d, R, T)
    angle = np.arctan2(R[:, 2, 1], R[:, 1, 1])
    n = weights.n_vertices
    b = _Builder()
    rest = (weights.rest * MM).astype(np.float32)
    pos = b.add(rest, "VEC3", target=34962, bounds=True)
    nrm = b.add(vertex_normals(weights.rest, weights.faces).astype(np.float32), "VEC3", target=34962)
    colours = None
    if lip_outline is not None:
        from analysis.animation.render import albedo
        shell = FaceMesh(vertices=weights.rest, faces=weights.faces, uv=np.zeros((n, 2)),
                         lip_outline=np.asarray(lip_outline))
        linear = np.power(albedo(shell), 2.2).astype(np.float32)     # sRGB-ish to linear
        colours = b.add(linear, "VEC3", target=34962)
    w = weights.jaw.astype(np.float32)
    joints = np.zeros((n, 4), dtype=np.uint8)          # slot 0: head, slot 1: jaw (when shared)
    skin_w = np.zeros((n, 4), dtype=np.float32)
    skin_w[:, 0], skin_w[:, 1] = np.float32(1.0) - w, w
    both = (w > 0) & (w < 1)
    joints[both, 1] = 1
    jaw_only = w == 1                                   # a weight-0 slot names no joint in use
    joints[jaw_only, 0], skin_w[jaw_only, 0], skin_w[jaw_only, 1] = 1, 1.0, 0.0
    jnt = b.add(joints, "VEC4", target=34962)
    wgt = b.add(skin_w, "VEC4", target=34962)
    faces = np.asarray(weights.faces)
    idx_dtype = np.uint16 if n < 65535 else np.uint32
    ind = b.add(faces.astype(idx_dtype).ravel(), "SCALAR", target=34963, bounds=False)
    targets = []
    for coef in (weights.lips_upper, weights.lips_lower):
        for m in range(3):
            for c in range(3):
                delta = np.zeros((n, 3), dtype=np.float32)
                delta[:, c] = coef[:, m] * MM
                targets.append({"POSITION": b.add(delta, "VEC3", target=34962, bounds=True)})
    centre = weights.centre * MM
    ibm = np.stack([np.eye(4), np.eye(4)])
    ibm[1, :3, 3] = -centre
    ibm_acc = b.add(np.transpose(ibm, (0, 2, 1)).astype(np.float32).ravel(), "MAT4")  # column-major
    t_acc = b.add(times.astype(np.float32), "SCALAR", bounds=True)
    morph = np.concatenate([upper.reshape(len(d), 9), lower.reshape(len(d), 9)], axis=1)
    w_acc = b.add(morph.astype(np.float32).ravel(), "SCALAR")
    quat = np.zeros((len(d), 4))
    quat[:, 0], quat[:, 3] = np.sin(angle / 2), np.cos(angle / 2)
    r_acc = b.add(quat.astype(np.float32), "VEC4")
    tr_acc = b.add(((weights.centre + T) * MM).astype(np.float32), "VEC3")
    doc = {
        "asset": {"version": "2.0", "generator": "visemes-workbench (analysis.animation.gltf)"},
        "scene": 0,
        "scenes": [{"name": "face", "nodes": [0, 1]}],
        "nodes": [
            {"name": "face", "mesh": 0, "skin": 0},
            {"name": "head", "children": [2]},
            {"name": "jaw", "translation": [float(x) for x in centre]},
        ],
        "skins": [{"name": "head and jaw", "joints": [1, 2], "skeleton": 1,
                   "inverseBindMatrices": ibm_acc}],
        "meshes": [{"name": "face", "weights": [0.0] * len(targets),
                    "extras": {"targetNames": target_names()},
                    "primitives": [{"attributes": {"POSITION": pos, "NORMAL": nrm,
                                                   "JOINTS_0": jnt, "WEIGHTS_0": wgt,
                                                   **({"COLOR_0": colours} if colours is not None
                                                      else {})},
                                    "indices": ind, "mode": 4, "material": 0,
                                    "targets": targets}]}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {
            "baseColorFactor": [1.0, 1.0, 1.0, 1.0] if colours is not None
            else [0.74, 0.42, 0.28, 1.0], "metallicFactor": 0.0,
            "roughnessFactor": 0.8}, "doubleSided": True}],
        "animations": [{"name": "speech",
                        "samplers": [{"input": t_acc, "output": w_acc, "interpolation": "LINEAR"},
                                     {"input": t_acc, "output": r_acc, "interpolation": "LINEAR"},
                                     {"input": t_acc, "output": tr_acc, "interpolation": "LINEAR"}],
                        "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}},
                                     {"sampler": 1, "target": {"node": 2, "path": "rotation"}},
                                     {"sampler": 2, "target": {"node": 2, "path": "translation"}}]}],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": b.length}],
    }
    return doc, b"".join(b.chunks)


def glb_bytes(document: dict, binary: bytes) -> bytes:
    """The GLB container: 12-byte header, a JSON chunk and a BIN chunk."""
    js = json.dumps(document, separators=(",", ":")).encode("utf-8")
    js += b" " * ((-len(js)) % 4)
    binary = binary + b"\0" * ((-len(binary)) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    return (struct.pack("<III", 0x46546C67, 2, total)
            + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(binary), 0x004E4942) + binary)


def write_glb(path: str | Path, document: dict, binary: bytes) -> Path:
    """Write a ``.glb`` whole or not at all (:func:`analysis.session.files.atomic_binary`)."""
    path = Path(path)
    try:
        with atomic_binary(path) as fh:
            fh.write(glb_bytes(document, binary))
    except OSError as exc:
        raise WorkbenchError(f"cannot write the glTF file: {exc.strerror}", path=path) from None
    return path


def export_glb(animation, path: str | Path, mesh: FaceMesh | None = None, *,
               levels: int = 2) -> Path:
    """Write the face animated by `animation` as glTF 2.0 binary.

    Parameters
    ----------
    animation : Animation
        From the synthesis (:mod:`analysis.animation.synthesis`).
    path : str or Path
        The ``.glb`` file (replaced whole, or not at all on an error).
    mesh : FaceMesh, optional
        An opened face mesh to use instead of the canonical one (fitted to the
        animation's rest markers).
    levels : int
        Subdivision levels around the mouth of the canonical mesh.

    Returns
    -------
    Path
    """
    from analysis.animation.face import face_for, rest_markers

    fitted, weights = face_for(rest_markers(animation), animation.tmj.centre, mesh=mesh,
                               levels=levels)
    doc, binary = glb_document(weights, animation.times, animation.displacements(), animation.tmj,
                               lip_outline=fitted.lip_outline)
    return write_glb(path, doc, binary)


def read_glb(path: str | Path) -> tuple[dict, bytes]:
    """The JSON document and BIN chunk of a ``.glb`` file."""
    data = Path(path).read_bytes()
    magic, version, total = struct.unpack_from("<III", data, 0)
    if magic != 0x46546C67 or version != 2 or total != len(data):
        raise WorkbenchError("not a glTF 2.0 binary file", path=path)
    jlen, jtype = struct.unpack_from("<II", data, 12)
    doc = json.loads(data[20:20 + jlen].decode("utf-8"))
    off = 20 + jlen
    blen, _ = struct.unpack_from("<II", data, off)
    return doc, data[off + 8:off + 8 + blen]


def accessor(doc: dict, binary: bytes, index: int) -> np.ndarray:
    """An accessor's data as ``(count, components)`` (tightly packed views only)."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    n = _SIZES[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    a = np.frombuffer(binary, dtype=_DTYPES[acc["componentType"]], count=acc["count"] * n,
                      offset=start)
    return a.reshape(acc["count"], n)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _node_matrix(node: dict, rotation=None, translation=None) -> np.ndarray:
    m = np.eye(4)
    if "matrix" in node:
        return np.array(node["matrix"], dtype=float).reshape(4, 4).T
    q = np.array(rotation if rotation is not None else node.get("rotation", [0, 0, 0, 1]), float)
    s = np.array(node.get("scale", [1, 1, 1]), float)
    m[:3, :3] = _quat_matrix(q) * s[None, :]
    m[:3, 3] = translation if translation is not None else node.get("translation", [0, 0, 0])
    return m


def evaluate_glb(path: str | Path, frame: int) -> np.ndarray:
    """The skinned, morphed vertices of keyframe `frame` of a ``.glb`` written here.

    Follows glTF 2.0: morph targets (``POSITION + sum w_k T_k``), then linear blend
    skinning with joint matrices ``global(joint) @ inverseBindMatrix``; the animation's
    keyframe values replace the nodes' rotation/translation and the mesh's weights.

    Returns
    -------
    (n, 3) ndarray
        Head frame, mm.
    """
    doc, binary = read_glb(path)
    prim = doc["meshes"][0]["primitives"][0]
    pos = accessor(doc, binary, prim["attributes"]["POSITION"]).astype(float)
    morph_w = np.array(doc["meshes"][0].get("weights", [0.0] * len(prim["targets"])), float)
    anim_rot: dict[int, np.ndarray] = {}
    anim_tr: dict[int, np.ndarray] = {}
    for ch in doc["animations"][0]["channels"]:
        out = accessor(doc, binary, doc["animations"][0]["samplers"][ch["sampler"]]["output"])
        node, kind = ch["target"]["node"], ch["target"]["path"]
        if kind == "weights":
            morph_w = out.reshape(-1, len(prim["targets"]))[frame].astype(float)
        elif kind == "rotation":
            anim_rot[node] = out[frame].astype(float)
        elif kind == "translation":
            anim_tr[node] = out[frame].astype(float)
    for k, t in enumerate(prim["targets"]):
        pos = pos + morph_w[k] * accessor(doc, binary, t["POSITION"])
    nodes = doc["nodes"]
    parent = {c: i for i, nd in enumerate(nodes) for c in nd.get("children", [])}

    def world(i: int) -> np.ndarray:
        m = _node_matrix(nodes[i], anim_rot.get(i), anim_tr.get(i))
        return world(parent[i]) @ m if i in parent else m

    skin = doc["skins"][nodes[0]["skin"]]
    ibm = accessor(doc, binary, skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
    jm = np.stack([world(j) @ ibm[k] for k, j in enumerate(skin["joints"])])
    joints = accessor(doc, binary, prim["attributes"]["JOINTS_0"]).astype(int)
    wts = accessor(doc, binary, prim["attributes"]["WEIGHTS_0"]).astype(float)
    homog = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    out = np.zeros((len(pos), 3))
    for k in range(4):
        mats = jm[joints[:, k]]                                  # (n, 4, 4)
        out += wts[:, k, None] * np.einsum("nij,nj->ni", mats, homog)[:, :3]
    return out / MM
