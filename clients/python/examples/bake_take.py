"""Retarget a mocap take onto a glTF humanoid, clean it on the server and save the result.

    python clients/python/examples/bake_take.py 127.0.0.1:50051 "$(cat data/admin-token)" \\
        --http 127.0.0.1:8080 --take cmu_02_01_walk.bvh --onto CesiumMan.glb --out walk.glb

(assets of ./run.sh's server by name; the filters are a spike removal, an 8 Hz low-pass and a
foot lock, docs/mocap.md). Prints each filter's figures and writes the baked file: the
humanoid's GLB with the take as animation ``baked`` (``--out x.bvh``: the take as BVH).
"""

from __future__ import annotations

import argparse
import sys

import rigstream

FILTERS = [
    {"kind": "spikes"},
    {"kind": "butterworth", "cutoff_hz": 8, "order": 4},
    {"kind": "foot_lock"},
]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("grpc", help="gRPC address, host:port")
    ap.add_argument("token", help="bearer token (a local server's data/admin-token)")
    ap.add_argument("--http", required=True, help="the server's HTTP address, host:port")
    ap.add_argument("--take", default="cmu_02_01_walk.bvh", help="the take's asset name")
    ap.add_argument("--onto", default="CesiumMan.glb", help="the humanoid's asset name ('': none)")
    ap.add_argument("--out", default="baked.glb", help="where to write the result (.glb or .bvh)")
    args = ap.parse_args()
    with rigstream.Client(args.grpc, args.token, http=args.http) as c:
        by_name = {a.name: a.hash for a in c.list_assets()}
        missing = [n for n in (args.take, args.onto) if n and n not in by_name]
        if missing:
            sys.exit(f"bake_take: no asset {missing}; the server has {sorted(by_name)}")
        fmt = "glb" if args.out.endswith(".glb") else "bvh"
        onto = by_name[args.onto] if args.onto else None
        try:
            r = c.bake_mocap(by_name[args.take], onto=onto, filters=FILTERS, fmt=fmt)
        except rigstream.RigstreamError as e:
            sys.exit(f"bake_take: {e}")
        if r["retarget"]:
            print(
                f"retargeted: {r['retarget']['bones']} bones, "
                f"directions within {r['retarget']['directionMaxDeg']:.2f} degrees"
            )
        for f in r["filters"]:
            for g in f["figures"]:
                print(f"{f['filter']}: {g['name']}: {g['before']:.4g} -> {g['after']:.4g}")
        with open(args.out, "wb") as out:
            out.write(c.download_asset(r["asset"]["hash"]))
        print(f"wrote {args.out} ({r['asset']['name']}, {r['frames']} frames)")


if __name__ == "__main__":
    main()
