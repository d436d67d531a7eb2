"""Collect a scene's poses for a number of frames into frames-by-joints arrays and save them
as an ``.npz`` file (numpy): ``ticks``, and per character id ``local_<id>``
``(frames, joints, 10)``, ``world_<id>`` ``(frames, 10)`` and ``present_<id>`` ``(frames,)``.

    python clients/python/examples/collect_npz.py 127.0.0.1:50051 "$(cat data/admin-token)" \
        --frames 240 --out demo.npz

(the demo scene of ./run.sh; ``--scene NAME`` picks another).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import rigstream


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("grpc", help="gRPC address, host:port")
    ap.add_argument("token", help="bearer token (a local server's data/admin-token)")
    ap.add_argument("--scene", default="demo", help="the scene's name (default: demo)")
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--profile", default="exact", choices=["exact", "preview", "raw"])
    ap.add_argument("--out", default="poses.npz")
    args = ap.parse_args()
    if args.frames < 1:
        ap.error("--frames must be at least 1")
    with rigstream.Client(args.grpc, args.token) as c:
        try:
            scene = c.find_scene(args.scene)
        except rigstream.NotFoundError as e:
            sys.exit(f"collect_npz: {e.message}")
        with c.subscribe(scene.id, profile=args.profile) as sub:
            arrays = rigstream.collect(sub, args.frames)
    saved = {"ticks": arrays.ticks}
    for cid in arrays.character_ids:
        saved[f"local_{cid}"] = arrays.local[cid]
        saved[f"world_{cid}"] = arrays.world[cid]
        saved[f"present_{cid}"] = arrays.present[cid]
    np.savez(args.out, **saved)
    joints = {cid: arrays.local[cid].shape[1] for cid in arrays.character_ids}
    print(
        f"{args.out}: ticks {arrays.ticks[0]}..{arrays.ticks[-1]} of scene {scene.id}, "
        f"joints per character {joints}"
    )


if __name__ == "__main__":
    main()
