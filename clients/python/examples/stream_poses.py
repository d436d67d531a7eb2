"""Subscribe to a scene and print each character's root position and the frame latency.

    python clients/python/examples/stream_poses.py 127.0.0.1:50051 "$(cat data/admin-token)"

(the demo scene of ./run.sh; add ``--ws 127.0.0.1:8080`` to stream over WebSocket).
"""

from __future__ import annotations

import argparse

import rigstream


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("grpc")
    ap.add_argument("token")
    ap.add_argument("--ws", help="HTTP address: stream over WebSocket instead of gRPC")
    ap.add_argument("--frames", type=int, default=120)
    args = ap.parse_args()
    with rigstream.Client(args.grpc, args.token, http=args.ws) as c:
        scene = c.list_scenes()[0]
        print(f"scene {scene.id} ({scene.name}) at tick {scene.tick}, {scene.tick_rate_hz} Hz")
        sub = c.subscribe(scene.id, transport="ws" if args.ws else "grpc", events=True)
        for i, frame in enumerate(sub):
            roots = {
                cid: p.model[0, :3, 3].round(3).tolist() for cid, p in frame.characters.items()
            }
            print(f"tick {frame.tick}: latency {frame.latency_s * 1e3:.2f} ms, roots {roots}")
            for e in frame.events:
                print(f"  event {e.kind} character {e.character_id} clip {e.clip}")
            if i + 1 >= args.frames:
                break
        sub.close()


if __name__ == "__main__":
    main()
