"""Just enough glTF to skin a mesh: a GLB's skinned primitives (positions, joints, weights)
and which skin each uses. Sizes are checked against the buffers."""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass

import numpy as np

_TYPES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
_COMPONENTS = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}


class GltfError(ValueError):
    """The file is not a GLB this reader handles."""


@dataclass
class SkinnedPrimitive:
    """One skinned mesh primitive, in its mesh's model space."""

    skin: int  # index of the glTF skin (= the SkeletonDescription skin)
    positions: np.ndarray  # (v, 3) float32
    joints: np.ndarray  # (v, 4) int64, indices into the skin's joints
    weights: np.ndarray  # (v, 4) float32


def _accessor(doc: dict, binary: bytes, index: int) -> np.ndarray:
    a = doc["accessors"][index]
    if "bufferView" not in a:
        raise GltfError(f"accessor {index} has no bufferView (sparse-only is not handled)")
    view = doc["bufferViews"][a["bufferView"]]
    if view.get("buffer", 0) != 0:
        raise GltfError("only the GLB binary chunk is read")
    dtype = np.dtype(_COMPONENTS[a["componentType"]])
    n, count = _TYPES[a["type"]], a["count"]
    elem = dtype.itemsize * n
    stride = view.get("byteStride", elem)
    start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
    end = start + stride * (count - 1) + elem if count else start
    if end > len(binary) or stride < elem:
        raise GltfError(f"accessor {index} runs past its buffer")
    raw = np.lib.stride_tricks.as_strided(
        np.frombuffer(binary, dtype=np.uint8, count=end - start, offset=start),
        shape=(count, elem),
        strides=(stride, 1),
    )
    out = np.ascontiguousarray(raw).view(dtype).reshape(count, n)
    if a.get("normalized"):
        out = out.astype(np.float32) / np.float32(np.iinfo(dtype).max)
    return out


def skinned_primitives(glb: bytes) -> list[SkinnedPrimitive]:
    """Every skinned primitive of a GLB (nodes with both a mesh and a skin)."""
    if len(glb) < 20 or glb[:4] != b"glTF":
        raise GltfError("not a GLB (magic glTF)")
    _, _, length = struct.unpack_from("<4sII", glb, 0)
    if length > len(glb):
        raise GltfError("GLB length is past the end of the file")
    jlen, jtype = struct.unpack_from("<II", glb, 12)
    if jtype != 0x4E4F534A or 20 + jlen > length:
        raise GltfError("the first GLB chunk must be JSON")
    doc = json.loads(glb[20 : 20 + jlen])
    binary = b""
    off = 20 + jlen
    if off + 8 <= length:
        blen, btype = struct.unpack_from("<II", glb, off)
        if btype == 0x004E4942 and off + 8 + blen <= length:
            binary = glb[off + 8 : off + 8 + blen]
    out = []
    for node in doc.get("nodes", []):
        if "mesh" not in node or "skin" not in node:
            continue
        for prim in doc["meshes"][node["mesh"]]["primitives"]:
            attrs = prim["attributes"]
            if not {"POSITION", "JOINTS_0", "WEIGHTS_0"} <= attrs.keys():
                continue
            out.append(
                SkinnedPrimitive(
                    skin=node["skin"],
                    positions=_accessor(doc, binary, attrs["POSITION"]).astype(np.float32),
                    joints=_accessor(doc, binary, attrs["JOINTS_0"]).astype(np.int64),
                    weights=_accessor(doc, binary, attrs["WEIGHTS_0"]).astype(np.float32),
                )
            )
    return out
