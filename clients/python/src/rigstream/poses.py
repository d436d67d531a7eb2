"""Pose arrays from decoded streams: local transforms, model matrices (forward kinematics),
skinning palettes, morph weights — numpy, float32.

A transform row is 10 floats: translation xyz, rotation quaternion xyzw, scale xyz, applied as
scale, then rotation, then translation (glTF order).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rigstream.v1 import skeleton_pb2


def trs_matrices(rows: np.ndarray) -> np.ndarray:
    """4x4 matrices (column vectors, ``M @ p``) of transform rows ``(..., 10)``."""
    rows = np.asarray(rows, dtype=np.float64)
    t, q, s = rows[..., 0:3], rows[..., 3:7], rows[..., 7:10]
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    q = q / np.where(n == 0.0, 1.0, n)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty((*rows.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    m = np.zeros((*rows.shape[:-1], 4, 4))
    m[..., :3, :3] = r * s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def transform_row(t: object) -> np.ndarray:
    """A wire ``Transform`` message as a row of 10 floats (unset parts: identity)."""
    row = np.array([0, 0, 0, 0, 0, 0, 1, 1, 1, 1], dtype=np.float32)
    if t.HasField("translation"):
        row[0:3] = (t.translation.x, t.translation.y, t.translation.z)
    if t.HasField("rotation"):
        row[3:7] = (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
    if t.HasField("scale"):
        row[7:10] = (t.scale.x, t.scale.y, t.scale.z)
    return row


@dataclass
class Skeleton:
    """A character's skeleton, skins and morph sets, from its ``SkeletonDescription``."""

    asset_hash: str
    names: list[str]
    parents: np.ndarray  # (joints,) int, -1 for a root
    rest: np.ndarray  # (joints, 10)
    skins: list[tuple[np.ndarray, np.ndarray]]  # (joint indices, inverse binds (n, 4, 4))
    morph_names: list[str]

    @staticmethod
    def from_description(d: skeleton_pb2.SkeletonDescription) -> Skeleton:
        """Reads a wire description."""
        skins = []
        for s in d.skins:
            ib = np.array(s.inverse_bind_matrices, dtype=np.float64).reshape(-1, 4, 4)
            # glTF order is column-major: transpose each to row-major numpy.
            skins.append((np.array(s.joints, dtype=np.int64), np.transpose(ib, (0, 2, 1))))
        return Skeleton(
            asset_hash=d.asset_hash,
            names=[j.name for j in d.joints],
            parents=np.array([j.parent for j in d.joints], dtype=np.int64),
            rest=np.array([transform_row(j.rest) for j in d.joints], dtype=np.float32),
            skins=skins,
            morph_names=[n for m in d.morph_sets for n in m.target_names],
        )


def model_matrices(parents: np.ndarray, local: np.ndarray, world: np.ndarray) -> np.ndarray:
    """Model→world matrices of every joint: ``world · parent chain · local`` (float64)."""
    lm = trs_matrices(local)
    out = np.empty_like(lm)
    w = trs_matrices(world)
    for j, p in enumerate(parents):
        out[j] = (w if p < 0 else out[p]) @ lm[j]
    return out


@dataclass
class CharacterPose:
    """One character's pose at a frame."""

    character_id: int
    skeleton: Skeleton
    world: np.ndarray  # (10,)
    local: np.ndarray  # (joints, 10), every joint (uncoded ones at rest)
    morph: np.ndarray  # (morph weights,)
    _model: np.ndarray | None = field(default=None, repr=False)

    @property
    def model(self) -> np.ndarray:
        """World-space joint matrices ``(joints, 4, 4)``, float32."""
        if self._model is None:
            self._model = model_matrices(self.skeleton.parents, self.local, self.world)
        return self._model.astype(np.float32)

    def palette(self, skin: int = 0) -> np.ndarray:
        """A skin's palette: ``model[joint] · inverse_bind``, ``(n, 4, 4)`` float32."""
        if self._model is None:
            _ = self.model
        joints, ib = self.skeleton.skins[skin]
        return (self._model[joints] @ ib).astype(np.float32)


def skin_cpu(
    positions: np.ndarray, joints: np.ndarray, weights: np.ndarray, palette: np.ndarray
) -> np.ndarray:
    """Linear-blend skinning on the CPU: ``Σ wᵢ · palette[jᵢ] · p`` for each vertex.

    ``positions`` (v, 3), ``joints`` (v, k) ints into ``palette`` (n, 4, 4), ``weights`` (v, k).
    Returns (v, 3) float32.
    """
    p = np.concatenate(
        [np.asarray(positions, np.float32), np.ones((len(positions), 1), np.float32)], 1
    )
    m = np.einsum("vk,vkij->vij", np.asarray(weights, np.float32), palette[np.asarray(joints)])
    return np.einsum("vij,vj->vi", m, p)[:, :3].astype(np.float32)
