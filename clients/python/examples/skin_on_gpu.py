"""Skin every skinned character of a streamed frame on the CPU (numpy) and on the GPU (wgpu),
and compare.

    python clients/python/examples/skin_on_gpu.py \
        127.0.0.1:50051 127.0.0.1:8080 "$(cat data/admin-token)"

(the demo scene of ./run.sh; ``--scene NAME`` picks another). It needs the package's ``gpu``
extra: ``pip install 'rigstream[gpu]'``, from a checkout ``pip install './clients/python[gpu]'``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import rigstream
from rigstream.gltf import skinned_primitives
from rigstream.gpu import GpuSkinner, require_wgpu


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("grpc", help="gRPC address, host:port")
    ap.add_argument("http", help="HTTP address, host:port (asset downloads)")
    ap.add_argument("token", help="bearer token (a local server's data/admin-token)")
    ap.add_argument("--scene", default="demo", help="the scene's name (default: demo)")
    args = ap.parse_args()
    try:
        require_wgpu()
    except ImportError as e:
        sys.exit(f"skin_on_gpu: {e}")
    with rigstream.Client(args.grpc, args.token, http=args.http) as c:
        try:
            scene = c.find_scene(args.scene)
        except rigstream.NotFoundError as e:
            sys.exit(f"skin_on_gpu: {e.message}")
        with c.subscribe(scene.id, profile="exact") as sub:
            frame = next(iter(sub))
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
