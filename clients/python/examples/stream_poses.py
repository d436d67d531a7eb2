"""Subscribe to a scene and print each character's root position and the frame latency.

    python clients/python/examples/stream_poses.py 127.0.0.1:50051 "$(cat data/admin-token)"

(the demo scene of ./run.sh; ``--scene NAME`` picks another scene, ``--ws 127.0.0.1:8080``
streams over WebSocket).
"""

from __future__ import annotations

import argparse
import sys

import rigstream


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("grpc", help="gRPC address, host:port")
    ap.add_argument("token", help="bearer token (a local server's data/admin-token)")
    ap.add_argument("--scene", default="demo", help="the scene's name (default: demo)")
    ap.add_argument("--ws", help="HTTP address: stream over WebSocket instead of gRPC")
    ap.add_argument("--frames", type=int, default=120)
    args = ap.parse_args()
    with rigstream.Client(args.grpc, args.token, http=args.ws) as c:
        try:
            scene = c.find_scene(args.scene)
        except rigstream.NotFoundError as e:
            sys.exit(f"stream_poses: {e.message}")
        print(f"scene {scene.id} ({scene.name}) at tick {scene.tick}, {scene.tick_rate_hz} Hz")
        transport = "ws" if args.ws else "grpc"
        with c.subscribe(scene.id, transport=transport, events=True) as sub:
            for i, frame in enumerate(sub):
                roots = {
                    cid: p.model[0, :3, 3].round(3).tolist() for cid, p in frame.characters.items()
                }
                print(f"tick {frame.tick}: latency {frame.latency_s * 1e3:.2f} ms, roots {roots}")
                for e in frame.events:
                    print(f"  event {e.kind} character {e.character_id} clip {e.clip}")
                if i + 1 >= args.frames:
                    break


if __name__ == "__main__":
    main()
