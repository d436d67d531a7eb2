"""Skin CesiumMan of a streamed frame on the CPU (numpy) and on the GPU (wgpu), and compare.
    python clients/python/examples/skin_on_gpu.py \
        127.0.0.1:50051 127.0.0.1:8080 "$(cat data/admin-token)"
"""

from __future__ import annotations

import argparse

import numpy as np

import rigstream
from rigstream.gltf import skinned_primitives
from rigstream.gpu import GpuSkinner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("grpc")
    ap.add_argument("http")
    ap.add_argument("token")
    args = ap.parse_args()
    with rigstream.Client(args.grpc, args.token, http=args.http) as c:
        scene = c.list_scenes()[0]
        sub = c.subscribe(scene.id, profile="exact")
        frame = next(iter(sub))
        sub.close()
        for cid, pose in frame.characters.items():
            glb = c.download_asset(pose.skeleton.asset_hash)
            prims = skinned_primitives(glb) if glb[:4] == b"glTF" else []
            if not prims:
                continue
            p = prims[0]
            palette = pose.palette(p.skin)
            cpu = rigstream.skin_cpu(p.positions, p.joints, p.weights, palette)
            gpu = GpuSkinner(p.positions, p.joints, p.weights)
            out = gpu.skin(palette)
            print(
                f"character {cid}: {len(p.positions)} vertices on {gpu.adapter_info['device']}, "
                f"max |gpu - cpu| = {np.abs(out - cpu).max():.2e}"
            )


if __name__ == "__main__":
    main()
