"""Stream a BVH file into a character as if it were a live capture, watch it come back, and
measure the latency from each push to the first frame that shows it.

    python clients/python/examples/push_live_take.py 127.0.0.1:50051 "$(cat data/admin-token)" \\
        --bvh assets/cmu_02_01_walk.bvh --unit-scale 0.0564 --filter butterworth

Uploads the file (the character's skeleton is the take's own), makes a scene ticking at the
take's rate with one character, and pushes every frame at that rate on
``LiveService.PushPoses`` while a subscription on the same machine reads the frames. Prints
(``--json``: one JSON object) the samples pushed and shown, the push-to-frame latency p50, p99
and max, and the filter's own lag: the shift, in samples, that best lines the shown poses up
with the raw ones (0 without a filter).
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np

import rigstream

ROOT = Path(__file__).resolve().parents[3]


def angle_error(a: np.ndarray, b: np.ndarray) -> float:
    """Mean angle between two poses' rotations (joints x 4), radians."""
    d = np.abs(np.sum(a * b, axis=1)).clip(0.0, 1.0)
    return float(np.mean(2.0 * np.arccos(d)))


def filter_lag(shown: dict[int, np.ndarray], raw: list[rigstream.LivePose]) -> int:
    """The lag, in samples, that lines the shown poses up best with the raw ones."""
    best, best_err = 0, float("inf")
    for k in range(0, 40):
        errs = [
            angle_error(r, raw[s - 1 - k].rotations) for s, r in shown.items() if s - 1 - k >= 0
        ]
        if errs and (e := float(np.mean(errs))) < best_err:
            best, best_err = k, e
    return best


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("grpc", help="gRPC address, host:port")
    ap.add_argument("token", help="bearer token (a local server's data/admin-token)")
    ap.add_argument("--bvh", default=str(ROOT / "assets/cmu_02_01_walk.bvh"), help="the take")
    ap.add_argument("--unit-scale", type=float, default=0.0564, help="metres per file unit")
    ap.add_argument("--frames", type=int, default=0, help="frames to push (0: all)")
    ap.add_argument("--filter", choices=["none", "butterworth", "one_euro"], default="none")
    ap.add_argument("--cutoff-hz", type=float, default=6.0, help="the Butterworth cut-off")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    with rigstream.Client(args.grpc, args.token) as c:
        info = c.upload_asset(Path(args.bvh).name, Path(args.bvh).read_bytes(), args.unit_scale)
        names = [j.name for j in info.proto.skeleton.joints]
        rate, poses = rigstream.bvh_poses(args.bvh, names, args.unit_scale)
        if args.frames:
            poses = poses[: args.frames]
        scene = c.create_scene("live-take", "", tick_rate_hz=round(rate)).id
        cid = c.spawn(scene, info.hash)
        flt = {
            "none": None,
            "butterworth": rigstream.live_filter("butterworth", cutoff_hz=args.cutoff_hz),
            "one_euro": rigstream.live_filter("one_euro", min_cutoff_hz=1.0, beta=0.3),
        }[args.filter]
        first_seen: dict[int, int] = {}
        shown: dict[int, np.ndarray] = {}
        sub = c.subscribe(scene, profile="exact")
        frames = iter(sub)
        next(frames)

        def watch() -> None:
            for f in frames:
                seq = f.live.get(cid, (0, 0))[0]
                if seq and seq not in shown and cid in f.characters:
                    shown[seq] = f.characters[cid].local[:, 3:7].copy()
                for s in range(max(first_seen, default=0) + 1, seq + 1):
                    first_seen[s] = f.received_unix_ns
                if seq >= len(poses):
                    return

        reader = threading.Thread(target=watch, daemon=True)
        reader.start()
        sent: list[int] = []
        with c.push_poses(scene, cid, rate_hz=rate, filter=flt) as push:
            t0 = time.perf_counter()
            for i, p in enumerate(poses):
                sent.append(time.time_ns())
                push.send(p)
                time.sleep(max(0.0, t0 + (i + 1) / rate - time.perf_counter()))
        reader.join(10)
        sub.close()
        c.delete_scene(scene)
    lat = np.array([first_seen[s] - sent[s - 1] for s in first_seen]) / 1e6
    out = {
        "pushed": len(poses),
        "rate_hz": round(rate, 3),
        "filter": args.filter,
        "shown": len(shown),
        "latency_ms": {
            "p50": round(float(np.percentile(lat, 50)), 2),
            "p99": round(float(np.percentile(lat, 99)), 2),
            "max": round(float(lat.max()), 2),
        },
        "filter_lag_samples": filter_lag(shown, poses),
    }
    out["filter_lag_ms"] = round(out["filter_lag_samples"] / rate * 1000, 1)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")


if __name__ == "__main__":
    main()
