#!/usr/bin/env python3
"""The hostile-client probe of issue 26, run against a real `rigstream serve`.

A tool for people, not part of ./test.sh or .ci/run: it starts the server binary itself on
fresh data directories (127.0.0.1, ports picked by the server), keeps one healthy WebSocket
subscriber on a 100-Fox scene for the whole run, counting its frames and the ticks it
skips, and plays an attacker or a careless client against it, item by item:

  0  nothing for 30 s: the healthy subscriber's skipped ticks under the machine's own load
  1  RunScenario, CreateScene and spawns over the character quota; the scene quota
  2  non-finite and out-of-range numbers in scenarios (positions, yaw, crowd area, timeline)
  3  huge finite command values (morph 1e38, translation 3e38, scale 1e38, rotation 1e38)
  4  idle and slowloris HTTP, a stalled body, silent gRPC and gRPC after the preface,
     1,000 idle connections, 300 idle connections under a 256-file limit, endless request
     streams on unary ListScenes, on Subscribe and on Watch
  5  16 tokenless 63 MiB gRPC UploadAsset calls at once (server RSS), tokenless HTTP upload
  6  6 concurrent 63 MB uploads over HTTP and over gRPC (RSS peak, RSS 10 s after)
  7  {"step": 100000} on a 100-Fox scene, then the largest allowed step with GET /state
  8  SQLite damage: 0-byte and missing database, pages corrupted mid-file and at the tail,
     a read-only database, scenes whose stored rows cannot be restored (listed damaged)
  9  415 bodies, gRPC decode errors, a glTF animation channel on node 1e9
  10 WebSocket views: NaN camera, fov 0, too fast, a bad view in subscribe
  restart: 4 scenes of 100 Foxes aged --restart-ticks ticks, /readyz after 3 graceful
     stops and 3 kill -9

The main server runs the default limits but `characters_per_tenant = 300`; items that need
other limits or a damaged store start servers of their own (item 4 one under a 256-file
limit, item 8 one per damage, restart one), each in its own data dir under `--work`. Each
check prints PASS or FAIL with what it measured; the exit status is 1 on any FAIL. Peak RSS
is read from /proc/PID/status (VmHWM, reset through /proc/PID/clear_refs) and sampled
every 20 ms. The whole run takes about 3 minutes with the release binary on a 2-core
machine (item 4 waits out the default timeouts: 60 s for a silent gRPC connection), more
with a debug binary.

  .venv/bin/python tests/probe/probe.py [--bin PATH] [--only ITEM[,ITEM]] [--markdown OUT]

`--bin` defaults to $HOME/.cache/rigstream-target/release/rigstream; run it from the
repository root (the server finds its bundled assets in ./assets).
"""

from __future__ import annotations

import argparse
import contextlib
import http.client
import json
import math
import multiprocessing as mp
import os
import resource
import select
import signal
import socket
import sqlite3
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Self

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "clients" / "python" / "src"))

import grpc
from rigstream.v1 import control_pb2, stream_pb2, types_pb2

MIB = 1 << 20
FOX_TOML = (ROOT / "examples" / "scenarios" / "fox_crowd.toml").read_text()


def fox_scenario(count: int) -> str:
    """The fox crowd example with `count` Foxes."""
    return FOX_TOML.replace("count = 1000", f"count = {count}")


ONE_FOX = """
[[asset]]
name = "fox"
file = "Fox.glb"
scale = 0.01

[[character]]
name = "a"
asset = "fox"
clip = "Walk"
{extra}
"""

# The start of a timeline entry for character `a` (its `do` and keys follow).
TL = '[[timeline]]\nat = 1.0\ncharacter = "a"\n'

MORPH_CUBE = """
[[asset]]
name = "cube"
file = "AnimatedMorphCube.glb"

[[character]]
name = "cube"
asset = "cube"
clip = "Square"
"""


# ---------------------------------------------------------------------------------------
# Results


@dataclass
class Check:
    """One probe check: what was sent, what the server promises, what it did."""

    item: str
    sent: str
    expected: str
    measured: str
    ok: bool


@dataclass
class Report:
    """Every check of the run, printed as they come."""

    checks: list[Check] = field(default_factory=list)

    def add(self, item: str, sent: str, expected: str, measured: str, ok: bool) -> bool:
        c = Check(item, sent, expected, measured, bool(ok))
        self.checks.append(c)
        print(f"{'PASS' if c.ok else 'FAIL'} [{item}] {sent}: {measured}", flush=True)
        return c.ok

    def markdown(self) -> str:
        rows = [
            "| item | sent | expected | measured | result |",
            "|---|---|---|---|---|",
        ]
        for c in self.checks:
            cells = [
                c.item,
                c.sent,
                c.expected,
                c.measured,
                "PASS" if c.ok else "**FAIL**",
            ]
            rows.append(
                "| "
                + " | ".join(x.replace("|", "\\|").replace("\n", " ") for x in cells)
                + " |"
            )
        return "\n".join(rows)


# ---------------------------------------------------------------------------------------
# The server under test


class Server:
    """`rigstream serve` on a data directory, its stderr in `log`."""

    def __init__(
        self,
        binary: str,
        data: Path,
        limits: str = "",
        nofile: int = 8192,
        flags: tuple[str, ...] = (),
        wait: bool = True,
    ) -> None:
        self.data = data
        data.mkdir(parents=True, exist_ok=True)
        cfg = data.parent / f"{data.name}.toml"
        cfg.write_text(f"[limits]\n{limits}\n")
        self.log = data.parent / f"{data.name}.log"
        self.out = data.parent / f"{data.name}.out"
        self.started = time.monotonic()

        def limit_files() -> None:
            resource.setrlimit(resource.RLIMIT_NOFILE, (nofile, nofile))

        with open(self.log, "ab") as err, open(self.out, "wb") as out:
            self.proc = subprocess.Popen(
                [
                    binary,
                    "serve",
                    "--http",
                    "127.0.0.1:0",
                    "--grpc",
                    "127.0.0.1:0",
                    "--data-dir",
                    str(data),
                    "--config",
                    str(cfg),
                    "--no-demo",
                    *flags,
                ],
                stdout=out,
                stderr=err,
                cwd=ROOT,
                preexec_fn=limit_files,  # noqa: PLW1509 - it only calls setrlimit
                env={
                    **os.environ,
                    "RIGSTREAM_LOG": os.environ.get("RIGSTREAM_LOG", "info"),
                },
            )
        self.pid = self.proc.pid
        self.http_addr = ""
        self.grpc_addr = ""
        self.admin = ""
        if wait:
            self.wait_listening()

    def wait_listening(self, timeout: float = 60.0) -> bool:
        """Waits for the JSON listening line; False when the process exits first."""
        t = time.monotonic()
        while time.monotonic() - t < timeout:
            text = self.out.read_text(errors="replace")
            line = text.split("\n", 1)[0]
            if line.startswith("{") and text.count("\n") >= 1:
                v = json.loads(line)
                self.http_addr, self.grpc_addr = v["http"], v["grpc"]
                tok = self.data / "admin-token"
                self.admin = v.get("admin_token") or (
                    tok.read_text().strip() if tok.exists() else ""
                )
                return True
            if self.proc.poll() is not None:
                return False
            time.sleep(0.02)
        raise RuntimeError(f"no listening line from {self.data} in {timeout} s")

    # --- process ---------------------------------------------------------------------

    def status(self, key: str) -> int:
        """A /proc/PID/status figure in KiB (VmRSS, VmHWM)."""
        for line in Path(f"/proc/{self.pid}/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1])
        return 0

    def rss_mib(self) -> float:
        return self.status("VmRSS") / 1024

    def reset_hwm(self) -> None:
        Path(f"/proc/{self.pid}/clear_refs").write_text("5")

    def hwm_mib(self) -> float:
        return self.status("VmHWM") / 1024

    def log_text(self) -> str:
        return self.log.read_text(errors="replace")

    def stop(self, timeout: float = 60.0) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return None

    def kill9(self) -> None:
        self.proc.kill()
        self.proc.wait()

    # --- HTTP ------------------------------------------------------------------------

    def http(
        self,
        method: str,
        path: str,
        body: Any = None,
        token: str | None = None,
        headers: dict[str, str] | None = None,
        timeout: float = 30.0,
    ) -> tuple[int, dict[str, str], Any]:
        """One HTTP request; a dict or list body is sent as JSON; returns the decoded JSON
        (or the raw bytes) of the answer."""
        host, port = self.http_addr.rsplit(":", 1)
        c = http.client.HTTPConnection(host, int(port), timeout=timeout)
        h = dict(headers or {})
        if token:
            h["Authorization"] = f"Bearer {token}"
        if isinstance(body, (dict, list)):
            body = json.dumps(body).encode()
            h.setdefault("Content-Type", "application/json")
        try:
            c.request(method, path, body=body, headers=h)
            r = c.getresponse()
            raw = r.read()
            hdrs = {k.lower(): v for k, v in r.getheaders()}
        finally:
            c.close()
        try:
            return r.status, hdrs, json.loads(raw) if raw else None
        except ValueError:
            return r.status, hdrs, raw

    def ok(
        self, method: str, path: str, body: Any = None, token: str | None = None
    ) -> Any:
        st, _, v = self.http(method, path, body, token or self.admin)
        if st != 200:
            raise RuntimeError(f"{method} {path}: {st} {v}")
        return v

    def tenant(self, name: str, scope: str = "SCOPE_CONTROL") -> str:
        """A new tenant and a token of `scope` on it."""
        t = self.ok("POST", "/v1/tenants", {"name": name})
        tok = self.ok("POST", f"/v1/tenants/{t['id']}/tokens", {"scopes": [scope]})
        return tok["secret"]

    def scene(self, token: str, scenario: str, name: str = "") -> str:
        return self.ok(
            "POST", "/v1/scenes", {"name": name, "scenario": scenario}, token
        )["id"]

    def metric(self, name: str) -> float:
        _, _, raw = self.http("GET", "/metrics")
        text = raw.decode() if isinstance(raw, bytes) else str(raw)
        total = 0.0
        for line in text.splitlines():
            if line.startswith(name) and (line[len(name)] in " {"):
                total += float(line.rsplit(" ", 1)[1])
        return total

    def channel(self, **opts: int) -> grpc.Channel:
        options = [
            ("grpc.max_send_message_length", -1),
            ("grpc.max_receive_message_length", 64 * MIB),
        ]
        options += list(opts.items())
        return grpc.insecure_channel(self.grpc_addr, options=options)

    def sock(self, grpc_port: bool = False) -> socket.socket:
        host, port = (self.grpc_addr if grpc_port else self.http_addr).rsplit(":", 1)
        return socket.create_connection((host, int(port)), timeout=10)


def md(token: str | None) -> list[tuple[str, str]]:
    return [("authorization", f"Bearer {token}")] if token else []


def raw_method(ch: grpc.Channel, path: str, kind: str = "unary_unary") -> Any:
    """A gRPC method sending and receiving bytes as they are."""
    return getattr(ch, kind)(path, request_serializer=None, response_deserializer=None)


def closed_after(
    s: socket.socket,
    limit: float,
    feed: Callable[[], bytes | None] | None = None,
    every: float = 0.0,
) -> tuple[float, bytes]:
    """Seconds until the peer closes `s` (or `limit`), sending `feed()` every `every` s."""
    t = time.monotonic()
    got = b""
    next_feed = t + every
    s.setblocking(False)
    while time.monotonic() - t < limit:
        r, _, _ = select.select([s], [], [], 0.1)
        if r:
            try:
                b = s.recv(65536)
            except (ConnectionResetError, BrokenPipeError):
                return time.monotonic() - t, got
            if not b:
                return time.monotonic() - t, got
            got += b
        if feed and time.monotonic() >= next_feed:
            data = feed()
            next_feed += every
            if data:
                try:
                    s.send(data)
                except OSError:
                    return time.monotonic() - t, got
    return math.inf, got


class RssSampler:
    """Samples a server's VmRSS every 20 ms in a thread; `peak` is the highest seen."""

    def __init__(self, server: Server) -> None:
        self.server = server
        self.peak = 0.0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            with contextlib.suppress(OSError, ValueError):
                self.peak = max(self.peak, self.server.rss_mib())
            time.sleep(0.02)

    def __enter__(self) -> Self:
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join()


# ---------------------------------------------------------------------------------------
# The healthy subscriber (its own process, so the attack threads do not slow its reads)

# Shared counters: frames, skipped ticks (the frames' skipped_ticks plus jumps in the tick
# sequence), the highest latency in ms since the last reset, the last tick, closed.
FRAMES, GAPS, MAX_LAT_MS, LAST_TICK, CLOSED = range(5)


def healthy_subscriber(url: str, token: str, scene: str, counters: Any) -> None:
    from websockets.sync.client import connect

    # Ahead of the probe's own attack threads for the CPU, so a skipped tick is the
    # server's doing rather than this reader's (ignored where not permitted).
    with contextlib.suppress(OSError):
        os.nice(-10)

    try:
        with connect(
            url,
            additional_headers={"Authorization": f"Bearer {token}"},
            max_size=None,
            open_timeout=30,
        ) as ws:
            sub = stream_pb2.ClientMessage(
                subscribe=stream_pb2.SubscribeRequest(scene_id=scene)
            )
            ws.send(sub.SerializeToString())
            last = None
            while True:
                m = stream_pb2.ServerMessage.FromString(ws.recv())
                kind = m.WhichOneof("message")
                if kind == "frame":
                    f = m.frame
                    lat = (time.time_ns() - f.server_time_unix_ns) / 1e6
                    with counters.get_lock():
                        counters[FRAMES] += 1
                        gap = f.skipped_ticks
                        if last is not None and f.tick > last + 1 + f.skipped_ticks:
                            gap += f.tick - last - 1 - f.skipped_ticks
                        counters[GAPS] += gap
                        counters[MAX_LAT_MS] = max(counters[MAX_LAT_MS], lat)
                        counters[LAST_TICK] = f.tick
                    last = f.tick
                elif kind == "close":
                    break
    except Exception as e:  # noqa: BLE001 - any end of the stream is counted
        print(f"healthy subscriber ended: {e!r}", flush=True)
    counters[CLOSED] = 1


class Healthy:
    """The healthy subscriber's process and its counters, read around each item."""

    def __init__(self, server: Server, token: str, scene: str) -> None:
        ctx = mp.get_context("spawn")
        self.counters = ctx.Array("d", 5)
        url = f"ws://{server.http_addr}/v1/scenes/{scene}/stream"
        self.proc = ctx.Process(
            target=healthy_subscriber,
            args=(url, token, scene, self.counters),
            daemon=True,
        )
        self.proc.start()
        t = time.monotonic()
        while self.counters[FRAMES] < 30 and time.monotonic() - t < 30:
            time.sleep(0.1)
        self.mark()

    def mark(self) -> None:
        with self.counters.get_lock():
            self._frames = self.counters[FRAMES]
            self._gaps = self.counters[GAPS]
            self.counters[MAX_LAT_MS] = 0.0
            self._t = time.monotonic()

    def gaps(self) -> int:
        """Skipped ticks since the subscriber started."""
        return int(self.counters[GAPS])

    def since(self) -> tuple[int, int, float, float, bool]:
        """Frames, skipped ticks and the highest latency since `mark`, the seconds, closed."""
        with self.counters.get_lock():
            return (
                int(self.counters[FRAMES] - self._frames),
                int(self.counters[GAPS] - self._gaps),
                self.counters[MAX_LAT_MS],
                time.monotonic() - self._t,
                bool(self.counters[CLOSED]),
            )


# ---------------------------------------------------------------------------------------
# The probe's shared state


@dataclass
class Ctx:
    """What every item works on: the main server, its healthy subscriber and the report."""

    binary: str
    work: Path
    report: Report
    server: Server | None = None
    healthy: Healthy | None = None
    healthy_scene: str = ""
    args: Any = None

    def side(
        self,
        name: str,
        limits: str = "",
        nofile: int = 8192,
        flags: tuple[str, ...] = (),
        wait: bool = True,
    ) -> Server:
        """A server of its own on a fresh data directory (for limits the main one lacks)."""
        return Server(self.binary, self.work / name, limits, nofile, flags, wait)

    @property
    def s(self) -> Server:
        assert self.server is not None
        return self.server


def err_msg(v: Any) -> str:
    if isinstance(v, dict) and "error" in v:
        return str(v["error"].get("message", ""))[:160]
    return str(v)[:160]


# ---------------------------------------------------------------------------------------
# Item 0: the healthy subscriber with nothing else going on


def item_baseline(c: Ctx) -> None:
    """30 s of no probe at all: what the machine's own load costs the healthy subscriber,
    to read the other items' skipped ticks against."""
    time.sleep(c.args.baseline_s)
    c.report.add(
        "0",
        f"nothing ({c.args.baseline_s:.0f} s; load average {os.getloadavg()[0]:.1f})",
        "the healthy subscriber's line below",
        "-",
        True,
    )


def ws_status(s: Server, token: str, scene: str) -> int:
    """The HTTP status of a WebSocket handshake to `scene`'s stream (101 when upgraded)."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    url = f"ws://{s.http_addr}/v1/scenes/{scene}/stream"
    try:
        with connect(url, additional_headers={"Authorization": f"Bearer {token}"}):
            return 101
    except InvalidStatus as e:
        return e.response.status_code


# ---------------------------------------------------------------------------------------
# Item 1: quotas on every path that adds characters


def item_quota(c: Ctx) -> None:
    s, r = c.s, c.report
    tok = s.tenant("quota")
    crowd = fox_scenario(25_000)
    st, _, v = s.http("POST", "/v1/scenes", {"scenario": crowd}, tok)
    r.add(
        "1",
        "CreateScene (HTTP) with a crowd of 25,000, quota 300",
        "429",
        f"{st} {err_msg(v)}",
        st == 429,
    )
    sid = s.scene(tok, "")
    for n in (301, 25_000):
        st, _, v = s.http(
            "POST", f"/v1/scenes/{sid}/scenario", {"scenario": fox_scenario(n)}, tok
        )
        cnt = s.ok("GET", f"/v1/scenes/{sid}", token=tok)["characterCount"]
        r.add(
            "1",
            f"RunScenario (HTTP) with {n:,} Foxes on an empty scene, quota 300",
            "429, the scene keeps 0 characters",
            f"{st}, {cnt} characters; {err_msg(v)}",
            st == 429 and cnt == 0,
        )
    with s.channel() as ch:
        call = raw_method(ch, "/rigstream.v1.ControlService/RunScenario")
        req = control_pb2.RunScenarioRequest(
            scene_id=sid, scenario=fox_scenario(301)
        ).SerializeToString()
        try:
            call(req, metadata=md(tok), timeout=30)
            code = "OK"
        except grpc.RpcError as e:
            code = e.code().name
        cnt = s.ok("GET", f"/v1/scenes/{sid}", token=tok)["characterCount"]
        r.add(
            "1",
            "RunScenario (gRPC) with 301 Foxes",
            "RESOURCE_EXHAUSTED, 0 characters",
            f"{code}, {cnt} characters",
            code == "RESOURCE_EXHAUSTED" and cnt == 0,
        )
    # Within the quota it works; then spawns past it are refused, and a replacing scenario
    # counts the characters it replaces.
    st, _, v = s.http(
        "POST", f"/v1/scenes/{sid}/scenario", {"scenario": fox_scenario(300)}, tok
    )
    r.add(
        "1",
        "RunScenario with 300 Foxes (exactly the quota)",
        "200",
        f"{st} {err_msg(v) if st != 200 else ''}",
        st == 200,
    )
    fox = next(
        a
        for a in s.ok("GET", "/v1/assets", token=tok)["assets"]
        if a["name"] == "Fox.glb"
    )
    st, _, v = s.http(
        "POST",
        f"/v1/scenes/{sid}/characters",
        {"assetHash": fox["hash"], "clip": "Walk"},
        tok,
    )
    cnt = s.ok("GET", f"/v1/scenes/{sid}", token=tok)["characterCount"]
    r.add(
        "1",
        "SpawnCharacter at the quota (300 of 300)",
        "429, still 300",
        f"{st}, {cnt}; {err_msg(v)}",
        st == 429 and cnt == 300,
    )
    st, _, v = s.http(
        "POST", f"/v1/scenes/{sid}/scenario", {"scenario": fox_scenario(250)}, tok
    )
    cnt = s.ok("GET", f"/v1/scenes/{sid}", token=tok)["characterCount"]
    r.add(
        "1",
        "RunScenario 250 over the scene's 300 (replaces them)",
        "200, 250 characters",
        f"{st}, {cnt}",
        st == 200 and cnt == 250,
    )
    sid2 = s.scene(tok, "")
    st, _, v = s.http(
        "POST", f"/v1/scenes/{sid2}/scenario", {"scenario": fox_scenario(51)}, tok
    )
    cnt = s.ok("GET", f"/v1/scenes/{sid2}", token=tok)["characterCount"]
    r.add(
        "1",
        "RunScenario 51 on a second scene (250 + 51 > 300)",
        "429, 0 characters",
        f"{st}, {cnt}; {err_msg(v)}",
        st == 429 and cnt == 0,
    )
    for x in (sid, sid2):
        s.http("DELETE", f"/v1/scenes/{x}", token=tok)
    # Another tenant's scene is not there for this one.
    other = s.tenant("other")
    foreign = [
        ("GET", f"/v1/scenes/{c.healthy_scene}", None),
        ("GET", f"/v1/scenes/{c.healthy_scene}/state", None),
        (
            "POST",
            f"/v1/scenes/{c.healthy_scene}/commands",
            {"commands": [{"speed": 2}]},
        ),
        ("POST", f"/v1/scenes/{c.healthy_scene}/control", {"pause": True}),
        ("DELETE", f"/v1/scenes/{c.healthy_scene}", None),
    ]
    got = [s.http(m, p, b, other)[0] for m, p, b in foreign]
    got.append(ws_status(s, other, c.healthy_scene))
    r.add(
        "1",
        "another tenant's control token on the healthy scene: get, state, commands, "
        "control, delete, stream",
        "404 each",
        ", ".join(str(x) for x in got),
        all(x == 404 for x in got),
    )
    # The scene quota (scenes_per_tenant 32).
    tok2 = s.tenant("scenes")
    made, st, v = [], 200, None
    while st == 200 and len(made) < 40:
        st, _, v = s.http("POST", "/v1/scenes", {"scenario": ""}, tok2)
        if st == 200:
            made.append(v["id"])
    r.add(
        "1",
        "CreateScene (empty) until refused, scenes_per_tenant 32",
        "32 created, the 33rd 429",
        f"{len(made)} created, then {st}: {err_msg(v)}",
        len(made) == 32 and st == 429,
    )
    for x in made:
        s.http("DELETE", f"/v1/scenes/{x}", token=tok2)


# ---------------------------------------------------------------------------------------
# Item 2: numbers in scenarios


BAD_SCENARIOS: list[tuple[str, str]] = [
    (
        "position = [nan, 0, 0]",
        ONE_FOX.replace('clip = "Walk"', 'clip = "Walk"\nposition = [nan, 0.0, 0.0]'),
    ),
    (
        "position = [inf, 0, 0]",
        ONE_FOX.replace('clip = "Walk"', 'clip = "Walk"\nposition = [inf, 0.0, 0.0]'),
    ),
    (
        "position = [1e39, 0, 0]",
        ONE_FOX.replace('clip = "Walk"', 'clip = "Walk"\nposition = [1e39, 0.0, 0.0]'),
    ),
    (
        "position = [0, 0, 0, 0] (4 numbers)",
        ONE_FOX.replace(
            'clip = "Walk"', 'clip = "Walk"\nposition = [0.0, 0.0, 0.0, 0.0]'
        ),
    ),
    ("yaw_deg = nan", ONE_FOX.replace('clip = "Walk"', 'clip = "Walk"\nyaw_deg = nan')),
    (
        "crowd area = [nan, 20]",
        fox_scenario(10).replace("area = [60.0, 60.0]", "area = [nan, 20.0]"),
    ),
    (
        "timeline play duration = -1",
        ONE_FOX.format(extra=TL + 'do = "play"\nclip = "Run"\nduration = -1.0'),
    ),
    (
        "timeline play duration = nan",
        ONE_FOX.format(extra=TL + 'do = "play"\nclip = "Run"\nduration = nan'),
    ),
    (
        "timeline speed value = nan",
        ONE_FOX.format(
            extra='[[timeline]]\nat = 1.0\ncharacter = "a"\ndo = "speed"\nvalue = nan'
        ),
    ),
    (
        "timeline place position = [inf, 0, 0]",
        ONE_FOX.format(extra=TL + 'do = "place"\nposition = [inf, 0.0, 0.0]'),
    ),
    (
        "timeline at = nan",
        ONE_FOX.format(
            extra='[[timeline]]\nat = nan\ncharacter = "a"\ndo = "speed"\nvalue = 1.0'
        ),
    ),
    (
        "timeline morph value = 1e38",
        MORPH_CUBE
        + '\n[[timeline]]\nat = 1.0\ncharacter = "cube"\ndo = "morph"\n'
        + 'target = "target1"\nvalue = 1e38\n',
    ),
]


def item_scenario_values(c: Ctx) -> None:
    s, r = c.s, c.report
    tok = s.tenant("values")
    log0 = len(s.log_text())
    host = s.scene(tok, "")
    for what, text in BAD_SCENARIOS:
        text = text.format(extra="") if "{extra}" in text else text
        st, _, v = s.http("POST", "/v1/scenes", {"scenario": text}, tok)
        m = err_msg(v)
        has_pos = (
            any(ch.isdigit() for ch in m.split("scenario", 1)[-1][:40]) and ":" in m
        )
        r.add(
            "2",
            f"CreateScene: {what}",
            "400 naming line:column",
            f"{st}: {m}",
            st == 400 and has_pos,
        )
        st, _, v = s.http(
            "POST", f"/v1/scenes/{host}/scenario", {"scenario": text}, tok
        )
        r.add("2", f"RunScenario: {what}", "400", f"{st}: {err_msg(v)}", st == 400)
    cnt = s.ok("GET", f"/v1/scenes/{host}", token=tok)["characterCount"]
    r.add(
        "2",
        "the scene the refused scenarios were sent to",
        "unchanged (0 characters)",
        f"{cnt}",
        cnt == 0,
    )
    st, _, raw = s.http("GET", f"/v1/scenes/{c.healthy_scene}/state", token=s.admin)
    text = json.dumps(raw)
    r.add(
        "2",
        "GET /state of the 100-Fox scene",
        "200, no null numbers",
        f"{st}, {text.count('null')} nulls",
        st == 200 and "null" not in text,
    )
    time.sleep(1.0)
    tail = s.log_text()[log0:]
    bad = sum(
        1
        for line in tail.splitlines()
        if "not finite" in line or "encode failed" in line
    )
    r.add(
        "2",
        "server log during item 2",
        "no `encode failed`/`not finite` lines",
        f"{bad} lines",
        bad == 0,
    )
    s.http("DELETE", f"/v1/scenes/{host}", token=tok)


# ---------------------------------------------------------------------------------------
# Item 3: huge finite command values


def item_command_values(c: Ctx) -> None:
    s, r = c.s, c.report
    tok = s.tenant("commands")
    cube = s.scene(tok, MORPH_CUBE)
    fox = s.scene(tok, ONE_FOX.format(extra=""))
    ident = {
        "translation": {"x": 0, "y": 0, "z": 0},
        "rotation": {"x": 0, "y": 0, "z": 0, "w": 1},
        "scale": {"x": 1, "y": 1, "z": 1},
    }

    def world(**kw: Any) -> dict[str, Any]:
        w = json.loads(json.dumps(ident))
        w.update(kw)
        return {"characterId": "0", "world": w}

    cases: list[tuple[str, str, dict[str, Any]]] = [
        (
            "morph weight 1e38",
            cube,
            {"characterId": "0", "morphWeight": {"target": "target1", "weight": 1e38}},
        ),
        (
            "morph weight NaN",
            cube,
            {"characterId": "0", "morphWeight": {"target": "target1", "weight": "NaN"}},
        ),
        (
            "world translation x 3e38",
            fox,
            world(translation={"x": 3e38, "y": 0, "z": 0}),
        ),
        ("world scale x 1e38", fox, world(scale={"x": 1e38, "y": 1, "z": 1})),
        (
            "world rotation (1e38, 1e38, 0, 0)",
            fox,
            world(rotation={"x": 1e38, "y": 1e38, "z": 0, "w": 0}),
        ),
        (
            "world rotation (0, 0, 0, 0)",
            fox,
            world(rotation={"x": 0, "y": 0, "z": 0, "w": 0}),
        ),
        ("speed Infinity", fox, {"characterId": "0", "speed": "Infinity"}),
        (
            "ik target x 1e30",
            fox,
            {
                "characterId": "0",
                "ikTarget": {
                    "stage": "x",
                    "target": {"x": 1e30, "y": 0, "z": 0},
                    "weight": 1,
                },
            },
        ),
        (
            "layer weight 1e38 ramp NaN",
            fox,
            {"characterId": "0", "layerWeight": {"weight": 1e38, "rampS": "NaN"}},
        ),
    ]
    for what, sid, cmd in cases:
        st, _, v = s.http(
            "POST", f"/v1/scenes/{sid}/commands", {"commands": [cmd]}, tok
        )
        r.add(
            "3",
            f"SendCommands (HTTP): {what}",
            "400 naming the field",
            f"{st}: {err_msg(v)}",
            st == 400,
        )
    with s.channel() as ch:
        call = raw_method(ch, "/rigstream.v1.ControlService/SendCommands")
        grpc_cases = [
            (
                "morph weight 1e38",
                cube,
                control_pb2.Command(
                    morph_weight=control_pb2.MorphWeight(target="target1", weight=1e38)
                ),
            ),
            (
                "world translation x 3e38",
                fox,
                control_pb2.Command(
                    world=types_pb2.Transform(
                        translation=types_pb2.Vec3(x=3e38),
                        rotation=types_pb2.Quat(w=1),
                        scale=types_pb2.Vec3(x=1, y=1, z=1),
                    )
                ),
            ),
            (
                "world rotation (1e38, 1e38, 0, 0)",
                fox,
                control_pb2.Command(
                    world=types_pb2.Transform(
                        translation=types_pb2.Vec3(),
                        rotation=types_pb2.Quat(x=1e38, y=1e38),
                        scale=types_pb2.Vec3(x=1, y=1, z=1),
                    )
                ),
            ),
        ]
        for what, sid, cmd in grpc_cases:
            req = control_pb2.CommandRequest(
                scene_id=sid, commands=[cmd]
            ).SerializeToString()
            try:
                call(req, metadata=md(tok), timeout=30)
                code, msg = "OK", ""
            except grpc.RpcError as e:
                code, msg = e.code().name, (e.details() or "")[:120]
            r.add(
                "3",
                f"SendCommands (gRPC): {what}",
                "INVALID_ARGUMENT",
                f"{code}: {msg}",
                code == "INVALID_ARGUMENT",
            )
    # Both characters still stream and are in the state with finite numbers.
    for sid in (cube, fox):
        st, _, v = s.http("GET", f"/v1/scenes/{sid}/state", token=tok)
        n = len(v.get("characters", [])) if isinstance(v, dict) else -1
        r.add(
            "3",
            "GET /state after the refused commands",
            "200, the character there, no nulls",
            f"{st}, {n} character(s)",
            st == 200 and n == 1 and "null" not in json.dumps(v),
        )
    log = s.log_text()
    n = log.count("grid steps")
    r.add("3", "server log", "no `beyond ±2^30 grid steps`", f"{n} lines", n == 0)
    for sid in (cube, fox):
        s.http("DELETE", f"/v1/scenes/{sid}", token=tok)


# ---------------------------------------------------------------------------------------
# Item 4: connections and timeouts


def item_timeouts(c: Ctx) -> None:
    s, r = c.s, c.report
    tok = s.admin
    results: dict[str, Any] = {}

    def idle_http() -> None:
        results["idle_http"] = closed_after(s.sock(), 40)[0]

    def slowloris() -> None:
        sk = s.sock()
        sk.send(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")
        results["slowloris"] = closed_after(sk, 40, lambda: b"X", every=2.0)[0]

    def slow_body() -> None:
        sk = s.sock()
        sk.send(
            f"POST /v1/scenes HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {tok}\r\n"
            "Content-Type: application/json\r\nContent-Length: 1000\r\n\r\n{".encode()
        )
        t, got = closed_after(sk, 80)
        results["slow_body"] = (t, got.split(b"\r\n", 1)[0].decode(errors="replace"))

    def grpc_silent() -> None:
        results["grpc_silent"] = closed_after(s.sock(True), 100)[0]

    def grpc_preface() -> None:
        sk = s.sock(True)
        sk.send(b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n\x00\x00\x00\x04\x00\x00\x00\x00\x00")
        results["grpc_preface"] = closed_after(sk, 100)[0]

    def endless_unary() -> None:
        with s.channel() as ch:
            call = raw_method(
                ch, "/rigstream.v1.ControlService/ListScenes", "stream_unary"
            )
            sent = [0]

            def msgs() -> Any:
                while sent[0] < 1_000_000:
                    sent[0] += 1
                    yield b""

            t = time.monotonic()
            try:
                call(msgs(), metadata=md(tok), timeout=60)
                code = "OK"
            except grpc.RpcError as e:
                code = e.code().name
            results["endless_unary"] = (time.monotonic() - t, code, sent[0])

    def endless_subscribe() -> None:
        with s.channel() as ch:
            call = raw_method(
                ch, "/rigstream.v1.StreamService/Subscribe", "stream_stream"
            )
            sent = [0]
            req = stream_pb2.SubscribeRequest(
                scene_id=c.healthy_scene
            ).SerializeToString()

            def msgs() -> Any:
                while sent[0] < 1_000_000:
                    sent[0] += 1
                    yield req

            t = time.monotonic()
            code, n = "OK", 0
            try:
                for _ in call(msgs(), metadata=md(tok), timeout=60):
                    n += 1
            except grpc.RpcError as e:
                code = e.code().name
            results["endless_subscribe"] = (time.monotonic() - t, code, sent[0], n)

    def endless_watch() -> None:
        with s.channel() as ch:
            call = raw_method(ch, "/rigstream.v1.StreamService/Watch", "stream_stream")
            sent = [0]
            first = stream_pb2.WatchRequest(
                subscribe=stream_pb2.SubscribeRequest(scene_id=c.healthy_scene)
            ).SerializeToString()
            resync = stream_pb2.WatchRequest(
                resync=stream_pb2.Resync()
            ).SerializeToString()

            def msgs() -> Any:
                while sent[0] < 1_000_000:
                    sent[0] += 1
                    yield first if sent[0] == 1 else resync

            t = time.monotonic()
            code, n = "OK", 0
            try:
                for _ in call(msgs(), metadata=md(tok), timeout=60):
                    n += 1
            except grpc.RpcError as e:
                code = e.code().name
            results["endless_watch"] = (time.monotonic() - t, code, sent[0], n)

    threads = [
        threading.Thread(target=f, daemon=True)
        for f in (
            idle_http,
            slowloris,
            slow_body,
            grpc_silent,
            grpc_preface,
            endless_unary,
            endless_subscribe,
            endless_watch,
        )
    ]
    for t in threads:
        t.start()

    # 1,000 idle connections while the timeouts run: all closed by the header timeout,
    # /healthz answering meanwhile.
    conns = [s.sock() for _ in range(1000)]
    time.sleep(1.0)
    t0 = time.monotonic()
    st, _, _ = s.http("GET", "/healthz", timeout=10)
    hz = time.monotonic() - t0
    open_after = 0
    deadline = time.monotonic() + 30
    for k in conns:
        left = max(0.1, deadline - time.monotonic())
        if closed_after(k, left)[0] == math.inf:
            open_after += 1
        k.close()
    r.add(
        "4",
        "1,000 idle HTTP connections",
        "/healthz 200 meanwhile; all closed by header_read_timeout_s (10 s)",
        f"/healthz {st} in {hz:.2f} s; {open_after} still open after 30 s",
        st == 200 and open_after == 0,
    )

    for t in threads:
        t.join(130)
    limit = 10 + 3
    v = results.get("idle_http", math.inf)
    r.add(
        "4",
        "idle HTTP connection (no byte)",
        "closed within header_read_timeout_s 10 s",
        f"closed after {v:.1f} s",
        v <= limit,
    )
    v = results.get("slowloris", math.inf)
    r.add(
        "4",
        "slowloris headers (1 byte / 2 s)",
        "closed within 10 s",
        f"closed after {v:.1f} s",
        v <= limit,
    )
    v, line = results.get("slow_body", (math.inf, ""))
    r.add(
        "4",
        "body that stops after 1 of 1000 bytes",
        "closed with 400 within body_read_timeout_s 30 s",
        f"{line or 'no answer'} after {v:.1f} s",
        v <= 33,
    )
    v = results.get("grpc_silent", math.inf)
    r.add(
        "4",
        "silent gRPC connection (no preface)",
        "closed within grpc_idle_timeout_s 60 s",
        f"closed after {v:.1f} s",
        v <= 63,
    )
    v = results.get("grpc_preface", math.inf)
    r.add(
        "4",
        "gRPC connection that stops after the preface",
        "closed within keepalive 20 + 10 s",
        f"closed after {v:.1f} s",
        v <= 33,
    )
    v = results.get("endless_unary", (math.inf, "?", 0))
    r.add(
        "4",
        "endless message stream on unary ListScenes",
        "INVALID_ARGUMENT at once",
        f"{v[1]} after {v[0]:.2f} s, {v[2]} messages produced",
        v[1] == "INVALID_ARGUMENT" and v[0] < 5,
    )
    v = results.get("endless_subscribe", (math.inf, "?", 0, 0))
    r.add(
        "4",
        "endless SubscribeRequest stream on Subscribe",
        "INVALID_ARGUMENT, the stream reset",
        f"{v[1]} after {v[0]:.2f} s, {v[2]} produced, {v[3]} answers",
        v[1] == "INVALID_ARGUMENT" and v[0] < 5,
    )

    v = results.get("endless_watch", (math.inf, "?", 0, 0))
    r.add(
        "4",
        "Watch: subscribe, then resyncs as fast as they go",
        "ended RESOURCE_EXHAUSTED past ws_messages_per_s (20, burst 40)",
        f"{v[1]} after {v[0]:.2f} s, {v[2]} produced, {v[3]} answers",
        v[1] == "RESOURCE_EXHAUSTED" and v[0] < 10,
    )

    # Under a 256-file limit: 300 idle connections; refusals are answered, never an accept
    # error, and /healthz is back once the idle ones time out.
    side = c.side("fd256", nofile=256)
    try:
        conns = []
        for _ in range(300):
            try:
                conns.append(side.sock())
            except OSError:
                break
        time.sleep(1.0)
        st, _, v = side.http("GET", "/healthz", timeout=10)
        during = f"{st} {err_msg(v)}"
        refused = 0
        for k in conns[200:]:
            t, got = closed_after(k, 3)
            refused += got.startswith(b"HTTP/1.1 503")
        time.sleep(12)
        st2, _, _ = side.http("GET", "/healthz", timeout=10)
        log = side.log_text()
        accept_err = log.count("Too many open files")
        cap = [
            line
            for line in log.splitlines()
            if "connection" in line.lower()
            and ("limit" in line.lower() or "cap" in line.lower())
        ]
        r.add(
            "4",
            "300 idle connections, server open-file limit 256",
            "over the cap answered 503 at once, no accept error; "
            "/healthz 200 after the idle timeout",
            f"/healthz during: {during}; {refused} of {len(conns[200:])} beyond the 200th got 503; "
            f"/healthz after 13 s: {st2}; `Too many open files` {accept_err}x; "
            f"cap log: {cap[0][-90:] if cap else '-'}",
            accept_err == 0 and st2 == 200 and refused > 0,
        )
        for k in conns:
            k.close()
    finally:
        side.stop()


# ---------------------------------------------------------------------------------------
# Items 5 and 6: upload floods and memory


def garbage_glb(size: int) -> bytes:
    """`size` bytes with a GLB header and nothing a GLB needs after it."""
    return b"glTF\x02\x00\x00\x00" + struct.pack("<I", size) + bytes(size - 12)


def upload_request(size: int) -> bytes:
    return control_pb2.UploadAssetRequest(
        name="flood.glb", data=garbage_glb(size)
    ).SerializeToString()


def grpc_flood(
    s: Server, n: int, payload: bytes, token: str | None
) -> list[tuple[str, float]]:
    out: list[tuple[str, float]] = [("?", 0.0)] * n

    def one(i: int) -> None:
        with s.channel() as ch:
            call = raw_method(ch, "/rigstream.v1.ControlService/UploadAsset")
            t = time.monotonic()
            try:
                call(payload, metadata=md(token), timeout=120)
                code = "OK"
            except grpc.RpcError as e:
                code = e.code().name
            out[i] = (code, time.monotonic() - t)

    ts = [threading.Thread(target=one, args=(i,)) for i in range(n)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    return out


def summary(codes: list[tuple[str, float]]) -> str:
    counts: dict[str, int] = {}
    for code, _ in codes:
        counts[code] = counts.get(code, 0) + 1
    worst = max(t for _, t in codes)
    return (
        ", ".join(f"{k} x{v}" for k, v in sorted(counts.items()))
        + f"; slowest {worst:.2f} s"
    )


def budget_mib(s: Server) -> float:
    return 256.0


def item_tokenless_flood(c: Ctx) -> None:
    s, r = c.s, c.report
    payload = upload_request(63 * MIB)
    time.sleep(1.0)
    idle = s.rss_mib()
    s.reset_hwm()
    with RssSampler(s) as rs:
        codes = grpc_flood(s, 16, payload, None)
    hwm = max(s.hwm_mib(), rs.peak)
    bound = 2 * idle + budget_mib(s)
    r.add(
        "5",
        "16 tokenless gRPC UploadAsset of 63 MiB at once",
        "UNAUTHENTICATED each, fast",
        summary(codes),
        all(code == "UNAUTHENTICATED" for code, _ in codes),
    )
    r.add(
        "5",
        "server RSS under the tokenless flood",
        f"peak ≤ 2 x idle + 256 MiB = {bound:.0f} MiB",
        f"idle {idle:.0f} MiB, peak {hwm:.0f} MiB (+{hwm - idle:.0f})",
        hwm <= bound,
    )
    # HTTP: headers of a 63 MiB upload without a token are answered before the body.
    sk = s.sock()
    sk.send(
        f"POST /v1/assets?name=x.glb HTTP/1.1\r\nHost: x\r\n"
        f"Content-Length: {63 * MIB}\r\n\r\n".encode()
    )
    t = time.monotonic()
    sk.settimeout(10)
    try:
        first = sk.recv(4096).split(b"\r\n", 1)[0].decode(errors="replace")
    except OSError as e:
        first = repr(e)
    dt = time.monotonic() - t
    sk.close()
    r.add(
        "5",
        "tokenless HTTP upload, headers only (Content-Length 63 MiB)",
        "401 before the body",
        f"{first} after {dt:.2f} s",
        first.startswith("HTTP/1.1 401") and dt < 2,
    )


def http_upload(s: Server, token: str, body: bytes, out: list[Any], i: int) -> None:
    """POST /v1/assets over a raw socket, reading the answer while the body is sent, so a
    refusal before the body (503 admission) is seen rather than a broken pipe."""
    t = time.monotonic()
    sk = s.sock()
    sk.sendall(
        f"POST /v1/assets?name=flood.glb HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\n"
        f"Content-Type: application/octet-stream\r\nContent-Length: {len(body)}\r\n"
        "Connection: close\r\n\r\n".encode()
    )
    view, sent, got = memoryview(body), 0, b""
    sk.setblocking(False)
    try:
        while time.monotonic() - t < 120:
            want_w = [sk] if sent < len(body) else []
            rd, wr, _ = select.select([sk], want_w, [], 0.5)
            if rd:
                try:
                    chunk = sk.recv(65536)
                except ConnectionResetError:
                    chunk = b""
                got += chunk
                if not chunk or b"\r\n\r\n" in got:
                    break
            if wr:
                try:
                    sent += sk.send(view[sent : sent + (1 << 20)])
                except (BrokenPipeError, ConnectionResetError):
                    sent = len(body)
    finally:
        sk.close()
    head = got.split(b"\r\n\r\n", 1)[0].decode(errors="replace").split("\r\n")
    status = (
        head[0].split(" ")[1] if head and head[0].startswith("HTTP/") else "no answer"
    )
    retry = [
        h.split(":", 1)[1].strip() for h in head if h.lower().startswith("retry-after:")
    ]
    out[i] = (
        f"{status}{' Retry-After ' + retry[0] if retry else ''}",
        time.monotonic() - t,
    )


def item_upload_flood(c: Ctx) -> None:
    s, r = c.s, c.report
    tok = s.tenant("uploader")
    body = garbage_glb(63_000_000)
    time.sleep(1.0)
    for transport in ("HTTP", "gRPC"):
        gaps0 = c.healthy.gaps() if c.healthy else 0
        idle = s.rss_mib()
        s.reset_hwm()
        with RssSampler(s) as rs:
            if transport == "HTTP":
                out: list[Any] = [("?", 0.0)] * 6
                ts = [
                    threading.Thread(target=http_upload, args=(s, tok, body, out, i))
                    for i in range(6)
                ]
                for t in ts:
                    t.start()
                for t in ts:
                    t.join()
                codes = out
            else:
                codes = grpc_flood(s, 6, upload_request(63_000_000), tok)
        hwm = max(s.hwm_mib(), rs.peak)
        t = time.monotonic()
        after = s.rss_mib()
        while after > idle + 64 and time.monotonic() - t < 10:
            time.sleep(0.25)
            after = s.rss_mib()
        back = time.monotonic() - t
        bound = 2 * idle + budget_mib(s)
        okcodes = {"400", "503 Retry-After 1", "INVALID_ARGUMENT", "UNAVAILABLE"}
        r.add(
            "6",
            f"6 concurrent 63 MB {transport} uploads (not a valid GLB)",
            "each 400 (import refused) or 503 Retry-After (admission)",
            summary(codes),
            all(code in okcodes for code, _ in codes),
        )
        r.add(
            "6",
            f"server RSS, {transport} uploads",
            f"peak ≤ 2 x idle + 256 MiB = {bound:.0f} MiB; within 64 MiB of idle within 10 s after",
            f"idle {idle:.0f} MiB, peak {hwm:.0f} MiB, {after:.0f} MiB {back:.1f} s after "
            f"(the healthy subscriber skipped "
            f"{(c.healthy.gaps() - gaps0) if c.healthy else '-'} ticks meanwhile)",
            hwm <= bound and after <= idle + 64,
        )


# ---------------------------------------------------------------------------------------
# Item 7: bounded work per call


def drain_ws(
    s: Server, token: str, scene: str, stop: threading.Event, n: list[int]
) -> None:
    """Subscribes to `scene` over WebSocket and reads frames until `stop`."""
    from websockets.sync.client import connect

    url = f"ws://{s.http_addr}/v1/scenes/{scene}/stream"
    with connect(
        url, additional_headers={"Authorization": f"Bearer {token}"}, max_size=None
    ) as ws:
        sub = stream_pb2.ClientMessage(
            subscribe=stream_pb2.SubscribeRequest(scene_id=scene)
        )
        ws.send(sub.SerializeToString())
        while not stop.is_set():
            with contextlib.suppress(TimeoutError):
                ws.recv(timeout=0.2)
                n[0] += 1


def item_long_step(c: Ctx) -> None:
    s, r = c.s, c.report
    tok = s.tenant("stepper")
    sid = s.scene(tok, fox_scenario(100))
    s.ok("POST", f"/v1/scenes/{sid}/control", {"pause": True}, tok)
    # A watcher on the stepped scene, so its ticks evaluate and encode every pose.
    stop_watch = threading.Event()
    watched = [0]
    watcher = threading.Thread(
        target=drain_ws, args=(s, tok, sid, stop_watch, watched), daemon=True
    )
    watcher.start()
    time.sleep(1.0)
    t = time.monotonic()
    st, _, v = s.http("POST", f"/v1/scenes/{sid}/control", {"step": 100000}, tok)
    dt = time.monotonic() - t
    r.add(
        "7",
        '{"step": 100000} on a paused 100-Fox scene',
        "refused 400 at once, naming how many ticks fit (max_character_ticks_per_call 500,000)",
        f"{st} in {dt:.2f} s: {err_msg(v)}",
        st == 400 and dt < 2,
    )
    n = 5000
    done: dict[str, Any] = {}

    def step() -> None:
        t0 = time.monotonic()
        done["r"] = s.http(
            "POST", f"/v1/scenes/{sid}/control", {"step": n}, tok, timeout=600
        )
        done["t"] = time.monotonic() - t0

    th = threading.Thread(target=step)
    th.start()
    lat: list[float] = []
    codes: dict[int, int] = {}
    ticks: list[int] = []
    time.sleep(0.2)
    while th.is_alive():
        t0 = time.monotonic()
        st, _, v = s.http("GET", f"/v1/scenes/{sid}/state", token=tok, timeout=60)
        lat.append(time.monotonic() - t0)
        codes[st] = codes.get(st, 0) + 1
        if st == 200:
            ticks.append(int(v["tick"]))
        time.sleep(0.1)
    th.join()
    stop_watch.set()
    watcher.join(5)
    st = done["r"][0]
    worst = max(lat) if lat else 0.0
    r.add(
        "7",
        f'{{"step": {n}}} (the most the cap allows) with GET /state every 0.1 s',
        "step 200; every GET /state 200 within 1 s, the tick moving",
        f"step {st} after {done['t']:.1f} s; {len(lat)} reads {codes}, slowest {worst:.2f} s, "
        f"ticks {ticks[0] if ticks else '-'}..{ticks[-1] if ticks else '-'}; "
        f"a watcher read {watched[0]} messages",
        st == 200 and set(codes) == {200} and worst < 1.0 and len(set(ticks)) > 1,
    )
    s.http("DELETE", f"/v1/scenes/{sid}", token=tok)


# ---------------------------------------------------------------------------------------
# Item 8: storage damage


# Each seeded store's scene digests before it was damaged, by data dir.
DIGESTS: dict[str, dict[str, str]] = {}


def seeded_store(
    c: Ctx, name: str, scenes: int = 6
) -> tuple[Path, str, list[str], str]:
    """A data dir with a tenant's scenes (commands journaled), stopped gracefully."""
    s = c.side(name)
    tok = s.tenant("t")
    ids = []
    for i in range(scenes):
        sid = s.scene(tok, fox_scenario(20), name=f"s{i}")
        s.ok("POST", f"/v1/scenes/{sid}/control", {"pause": True}, tok)
        for _ in range(10):
            s.ok(
                "POST",
                f"/v1/scenes/{sid}/commands",
                {"commands": [{"characterId": "0", "speed": 1.5}]},
                tok,
            )
        s.ok("POST", f"/v1/scenes/{sid}/control", {"step": 3}, tok)
        ids.append(sid)
    DIGESTS[str(s.data)] = {
        x: s.ok("GET", f"/v1/scenes/{x}/state", token=tok)["digest"] for x in ids
    }
    admin = (s.data / "admin-token").read_bytes().decode()
    code = s.stop()
    assert code == 0, f"graceful stop exited {code}"
    return s.data, tok, ids, admin


def error_line(srv: Server) -> str:
    """The error a refused start printed (its last `rigstream serve:` line), shortened."""
    lines = srv.log_text().strip().splitlines()
    errs = [x for x in lines if x.startswith("rigstream serve:")] or lines[-1:]
    line = errs[-1] if errs else ""
    return line if len(line) <= 260 else line[:200] + " … " + line[-50:]


def start_damaged(
    c: Ctx, data: Path, flags: tuple[str, ...] = ()
) -> tuple[Server, bool]:
    srv = Server(c.binary, data, flags=flags, wait=False)
    up = srv.wait_listening(60)
    return srv, up


def storage_outcome(
    c: Ctx, what: str, data: Path, tok: str, ids: list[str], admin: str
) -> None:
    r = c.report
    log0 = len(
        data.parent.joinpath(f"{data.name}.log")
        .read_text(errors="replace")
        .splitlines()
    )
    srv, up = start_damaged(c, data)
    try:
        token_kept = (data / "admin-token").read_text() == admin
        if not up:
            code = srv.proc.wait(10)
            tail = [error_line(srv)]
            r.add(
                "8",
                what,
                "start refused naming the damage (exit 70); admin-token unchanged",
                f"exit {code}: {tail[0]}; admin-token {'unchanged' if token_kept else 'CHANGED'}",
                code not in (0, None) and token_kept,
            )
            return
        st, _, _ = srv.http("GET", "/readyz")
        st2, _, v = srv.http("GET", "/v1/scenes", token=tok)
        listed = (
            {x["id"]: x.get("status", "") for x in v.get("scenes", [])}
            if st2 == 200
            else {}
        )
        missing = [i for i in ids if i not in listed]
        damaged = [i for i in ids if listed.get(i) == "SCENE_STATUS_DAMAGED"]
        old_ok = srv.http("GET", "/v1/scenes", token=admin.strip())[0] == 200
        before = DIGESTS.get(str(data), {})
        changed = 0
        for i in ids:
            if listed.get(i) == "SCENE_STATUS_RUNNING":
                st3, _, v3 = srv.http("GET", f"/v1/scenes/{i}/state", token=tok)
                changed += st3 != 200 or v3.get("digest") != before.get(i)
        new = srv.log_text().splitlines()[log0:]
        warns = [x for x in new if " WARN " in x or " ERROR " in x]
        warns = [x for x in warns if "open-file limit" not in x]
        r.add(
            "8",
            what,
            "refused, or every scene listed (running with its digest, or damaged); "
            "old tokens work; admin-token unchanged",
            f"started; /readyz {st}; GET /v1/scenes {st2}; {len(missing)} missing, "
            f"{len(damaged)} damaged, {changed} running with another digest; "
            f"{len(warns)} warnings{': ' + warns[0][-120:] if warns else ''}; "
            f"admin token {'works' if old_ok else 'refused'}, "
            f"file {'unchanged' if token_kept else 'CHANGED'}",
            st2 == 200 and not missing and old_ok and token_kept and changed == 0,
        )
    finally:
        srv.stop()


def corrupt_pages(db: Path, where: str) -> str:
    """Overwrites part of a stopped server's database with 0xA5 bytes: whole pages in the
    middle third, the last page, or only the file's last 256 bytes (the last page's cell
    contents, which SQLite fills from the page's end, leaving its structure intact)."""
    size = db.stat().st_size
    pages = size // 4096
    with open(db, "r+b") as f:
        if where == "tail bytes":
            f.seek(size - 256)
            f.write(bytes([0xA5]) * 256)
            return f"the last 256 bytes of {pages} pages"
        if where == "mid":
            first, n = pages // 3, max(2, pages // 6)
        else:
            first, n = pages - 1, 1
        for p in range(first, first + n):
            f.seek(p * 4096)
            f.write(bytes([0xA5]) * 4096)
    return f"pages {first + 1}..{first + n} of {pages} overwritten"


def item_storage(c: Ctx) -> None:
    r = c.report
    # A 0-byte database, and a missing one, beside an initialised data dir.
    for case in ("zero", "missing"):
        data, tok, ids, admin = seeded_store(c, f"st-{case}", scenes=1)
        db = data / "rigstream.db"
        for p in (db, Path(f"{db}-wal"), Path(f"{db}-shm")):
            if p.exists() and p != db:
                p.unlink()
        if case == "zero":
            db.write_bytes(b"")
        else:
            db.unlink()
        srv, up = start_damaged(c, data)
        kept = (data / "admin-token").read_text() == admin
        if up:
            srv.stop()
        code = srv.proc.wait(10)
        tail = [error_line(srv)]
        r.add(
            "8",
            f"{'0-byte' if case == 'zero' else 'missing'} rigstream.db in an initialised data dir",
            "start refused; no new admin token; admin-token unchanged",
            f"{'started' if up else 'refused'}, exit {code}: {tail[0]}; "
            f"admin-token {'unchanged' if kept else 'CHANGED'}",
            not up and kept,
        )
    for where in ("mid", "tail", "tail bytes"):
        data, tok, ids, admin = seeded_store(
            c, f"st-{where.replace(' ', '')}", scenes=8
        )
        pages = corrupt_pages(data / "rigstream.db", where)
        storage_outcome(
            c,
            f"{'mid-file' if where == 'mid' else 'tail'} corruption ({pages})",
            data,
            tok,
            ids,
            admin,
        )
    # Read-only.
    data, tok, ids, admin = seeded_store(c, "st-ro", scenes=1)
    db = data / "rigstream.db"
    db.chmod(0o444)
    srv, up = start_damaged(c, data)
    try:
        if up:
            st, _, rz = srv.http("GET", "/readyz")
            st2, _, v = srv.http("POST", "/v1/scenes", {"scenario": ""}, tok)
            st3, _, _ = srv.http("GET", f"/v1/scenes/{ids[0]}", token=tok)
            st4, _, _ = srv.http(
                "POST",
                f"/v1/scenes/{ids[0]}/commands",
                {"commands": [{"characterId": "0", "speed": 1}]},
                tok,
            )
            r.add(
                "8",
                "read-only rigstream.db (mode 0444)",
                "reads 200; /readyz 503; writes 503 `read-only`",
                f"/readyz {st} {err_msg(rz) if st != 200 else ''}; GET scene {st3}; "
                f"CreateScene {st2}: {err_msg(v)}; "
                f"SendCommands {st4}",
                st == 503 and st3 == 200 and st2 == 503 and st4 == 503,
            )
        else:
            r.add(
                "8",
                "read-only rigstream.db (mode 0444)",
                "starts read-only, /readyz 503",
                "start refused",
                False,
            )
    finally:
        srv.stop()
        db.chmod(0o644)
    item_damaged_scenes(c)


def item_damaged_scenes(c: Ctx) -> None:
    r = c.report
    s = c.side("st-damaged")
    tok = s.tenant("t")
    ids = []
    for i in range(3):
        sid = s.scene(tok, fox_scenario(5), name=f"d{i}")
        s.ok("POST", f"/v1/scenes/{sid}/control", {"pause": True}, tok)
        s.ok(
            "POST",
            f"/v1/scenes/{sid}/commands",
            {"commands": [{"characterId": "0", "speed": 1.5}]},
            tok,
        )
        s.ok("POST", f"/v1/scenes/{sid}/control", {"step": 3}, tok)
        ids.append(sid)
    # A scene whose spawned character's asset file goes missing.
    bvh = (ROOT / "assets" / "accad_male2_A1_stand_idle.bvh").read_bytes() + b"\n\n"
    st, _, info = s.http(
        "POST",
        "/v1/assets?name=probe.bvh&unit_scale=0.01",
        bvh,
        tok,
        {"Content-Type": "application/octet-stream"},
    )
    asset_scene = s.scene(tok, "", name="asset")
    s.ok(
        "POST", f"/v1/scenes/{asset_scene}/characters", {"assetHash": info["hash"]}, tok
    )
    assert s.stop() == 0
    db = s.data / "rigstream.db"
    with contextlib.closing(sqlite3.connect(db)) as con:
        con.execute(
            "UPDATE state_snapshots SET state = 'not bytes' WHERE scene_id = ?",
            (ids[0],),
        )
        con.execute("DELETE FROM state_snapshots WHERE scene_id = ?", (ids[1],))
        con.execute(
            "UPDATE journal SET body = X'ffffffff' WHERE scene_id = ?", (ids[1],)
        )
        con.commit()
    asset_file = s.data / "assets" / info["hash"]
    if not asset_file.exists():
        raise RuntimeError(f"no stored file {asset_file} for the uploaded asset")
    asset_file.unlink()
    s2 = Server(c.binary, s.data)
    try:
        st, _, _ = s2.http("GET", "/readyz")
        _, _, v = s2.http("GET", "/v1/scenes", token=tok)
        listed = {x["id"]: x for x in v["scenes"]}
        for what, sid in (
            ("state snapshot not bytes", ids[0]),
            ("journal row that does not decode", ids[1]),
            ("spawned asset's file deleted", asset_scene),
        ):
            x = listed.get(sid, {})
            st2, _, _ = s2.http("GET", f"/v1/scenes/{sid}/state", token=tok)
            r.add(
                "8",
                f"damaged scene: {what}",
                "listed SCENE_STATUS_DAMAGED with a reason; GET /state 409",
                f"{x.get('status', 'MISSING')}: {str(x.get('damageReason', ''))[:90]}; "
                f"/state {st2}",
                x.get("status") == "SCENE_STATUS_DAMAGED"
                and bool(x.get("damageReason"))
                and st2 == 409,
            )
        good = listed.get(ids[2], {}).get("status")
        gauge = s2.metric("rigstream_scenes_damaged")
        st3, _, _ = s2.http("DELETE", f"/v1/scenes/{ids[0]}", token=tok)
        r.add(
            "8",
            "the rest of a store with damaged scenes",
            "/readyz 200, the good scene running, gauge 3, delete 200",
            f"/readyz {st}, good scene {good}, rigstream_scenes_damaged {gauge:.0f}, DELETE {st3}",
            st == 200 and good == "SCENE_STATUS_RUNNING" and gauge == 3 and st3 == 200,
        )
    finally:
        s2.stop()


# ---------------------------------------------------------------------------------------
# Item 9: minor


def glb(doc: dict[str, Any], binary: bytes) -> bytes:
    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(j) + 8 + len(binary)
    return (
        b"glTF"
        + struct.pack("<II", 2, total)
        + struct.pack("<I", len(j))
        + b"JSON"
        + j
        + struct.pack("<I", len(binary))
        + b"BIN\0"
        + binary
    )


def channel_on_node(node: int) -> bytes:
    data = struct.pack("<4f", 0.0, 1.0, 2.0, 3.0)
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "root"}],
        "buffers": [{"byteLength": 16}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 4},
            {"buffer": 0, "byteOffset": 4, "byteLength": 12},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 1,
                "type": "SCALAR",
                "min": [0.0],
                "max": [0.0],
            },
            {"bufferView": 1, "componentType": 5126, "count": 1, "type": "VEC3"},
        ],
        "animations": [
            {
                "samplers": [{"input": 0, "output": 1}],
                "channels": [
                    {"sampler": 0, "target": {"node": node, "path": "translation"}}
                ],
            }
        ],
    }
    return glb(doc, data)


def item_minor(c: Ctx) -> None:
    s, r = c.s, c.report
    tok = s.tenant("minor")
    for path, hdrs in (
        ("/v1/scenes", {"Content-Type": "application/json", "Content-Encoding": "br"}),
        (
            "/v1/assets?name=x.glb",
            {"Content-Type": "application/octet-stream", "Content-Encoding": "deflate"},
        ),
    ):
        st, _, v = s.http("POST", path, b"\x8b\x00\x80", tok, hdrs)
        r.add(
            "9",
            f"POST {path.split('?')[0]} with Content-Encoding {hdrs['Content-Encoding']}",
            "415 with the JSON error body",
            f"{st}: {err_msg(v) or '(empty body)'}",
            st == 415 and isinstance(v, dict) and "error" in v,
        )
    st, _, v = s.http(
        "POST", "/v1/scenes", b"name=x", tok, {"Content-Type": "text/plain"}
    )
    r.add(
        "9",
        "POST /v1/scenes with Content-Type text/plain and a form body",
        "a JSON error body (the body is read as JSON)",
        f"{st}: {err_msg(v) or '(empty body)'}",
        st in (400, 415) and isinstance(v, dict) and "error" in v,
    )
    with s.channel() as ch:
        for method, body in (
            ("CreateScene", b"\xff\xff\xff\xff"),
            ("SendCommands", b"\x12\x05\x0a\x01"),
            ("UploadAsset", b"\x1a\xff\xff\xff\x0f"),
        ):
            call = raw_method(ch, f"/rigstream.v1.ControlService/{method}")
            try:
                call(body, metadata=md(tok), timeout=30)
                code, msg = "OK", ""
            except grpc.RpcError as e:
                code, msg = e.code().name, (e.details() or "")[:100]
            r.add(
                "9",
                f"gRPC {method} with bytes that do not decode",
                "INVALID_ARGUMENT",
                f"{code}: {msg}",
                code == "INVALID_ARGUMENT",
            )
    log0 = len(s.log_text().splitlines())
    st, _, v = s.http(
        "POST",
        "/v1/assets?name=node1e9.glb",
        channel_on_node(1_000_000_000),
        tok,
        {"Content-Type": "application/octet-stream"},
    )
    time.sleep(0.5)
    new = s.log_text().splitlines()[log0:]
    trace = [
        x
        for x in new
        if "backtrace" in x.lower()
        or "RUST_BACKTRACE" in x
        or x.strip().startswith(("at ", "0:", "1:"))
    ]
    r.add(
        "9",
        "glTF with an animation channel on node 1e9",
        "400; at most one log line, no backtrace",
        f"{st}: {err_msg(v)}; {len(new)} log line(s), {len(trace)} backtrace/panic line(s)",
        st == 400 and len(new) <= 1 and not trace,
    )


# ---------------------------------------------------------------------------------------
# Item 10: views on a WebSocket stream


def view_msg(
    pos: tuple[float, float, float] = (0.0, 5.0, 20.0),
    fov: float = 0.8,
    budget: int = 1_000_000,
) -> stream_pb2.View:
    return stream_pb2.View(
        camera=stream_pb2.ViewCamera(
            position=types_pb2.Vec3(x=pos[0], y=pos[1], z=pos[2]),
            orientation=types_pb2.Quat(w=1.0),
            vfov_rad=fov,
            viewport_height_px=720,
            viewport_width_px=1280,
        ),
        budget_bytes_per_s=budget,
    )


def item_views(c: Ctx) -> None:
    from websockets.sync.client import connect

    s, r = c.s, c.report
    if "view" not in stream_pb2.ClientMessage.DESCRIPTOR.fields_by_name:
        r.add(
            "10", "ClientMessage.view", "exists", "not in stream.proto: skipped", True
        )
        return
    url = f"ws://{s.http_addr}/v1/scenes/{c.healthy_scene}/stream"
    hdr = {"Authorization": f"Bearer {s.admin}"}
    with connect(url, additional_headers=hdr, max_size=None) as ws:
        ws.send(
            stream_pb2.ClientMessage(
                subscribe=stream_pb2.SubscribeRequest(
                    scene_id=c.healthy_scene, view=view_msg()
                )
            ).SerializeToString()
        )

        def drain(secs: float) -> tuple[int, list[Any], Any]:
            frames, rejected, close = 0, [], None
            end = time.monotonic() + secs
            while time.monotonic() < end:
                try:
                    m = stream_pb2.ServerMessage.FromString(
                        ws.recv(timeout=max(0.01, end - time.monotonic()))
                    )
                except TimeoutError:
                    break
                k = m.WhichOneof("message")
                frames += k == "frame"
                if k == "view_rejected":
                    rejected.append(m.view_rejected)
                if k == "close":
                    close = m.close
                    break
            return frames, rejected, close

        drain(1.0)
        for what, v, field_name in (
            (
                "NaN camera position",
                view_msg(pos=(math.nan, 0, 0)),
                "camera.position.x",
            ),
            ("fov 0", view_msg(fov=0.0), "camera.vfov_rad"),
            ("budget 1 byte/s", view_msg(budget=1), "budget_bytes_per_s"),
        ):
            ws.send(stream_pb2.ClientMessage(view=v).SerializeToString())
            frames, rej, close = drain(1.0)
            got = [f"{x.field}: {x.reason[:60]}" for x in rej]
            r.add(
                "10",
                f"WebSocket view: {what}",
                f"ViewRejected `{field_name}`, the stream goes on",
                f"{got or 'no ViewRejected'}; {frames} frames in the next 1 s; "
                f"close {close.code if close else '-'}",
                any(x.field == field_name for x in rej)
                and frames > 0
                and close is None,
            )
        time.sleep(1.0)
        for _ in range(20):
            ws.send(stream_pb2.ClientMessage(view=view_msg()).SerializeToString())
        frames, rej, close = drain(1.5)
        fast = [x for x in rej if x.field == "" and x.retry_after_ms > 0]
        r.add(
            "10",
            "20 valid views at once (the bucket holds 5)",
            'ViewRejected `""` with retry_after_ms, the stream goes on',
            f"{len(fast)} rate refusals "
            f"(retry_after_ms {fast[0].retry_after_ms if fast else '-'}); {frames} frames after; "
            f"close {close.code if close else '-'}",
            len(fast) > 0 and frames > 0 and close is None,
        )
    with connect(url, additional_headers=hdr, max_size=None) as ws:
        ws.send(
            stream_pb2.ClientMessage(
                subscribe=stream_pb2.SubscribeRequest(
                    scene_id=c.healthy_scene, view=view_msg(pos=(math.nan, 0, 0))
                )
            ).SerializeToString()
        )
        code, reason = None, ""
        try:
            while True:
                m = stream_pb2.ServerMessage.FromString(ws.recv(timeout=5))
                if m.WhichOneof("message") == "close":
                    code, reason = m.close.code, m.close.reason
                    break
        except Exception as e:  # noqa: BLE001 - the close frame is what is read
            rcvd = getattr(e, "rcvd", None)
            code = getattr(rcvd, "code", code)
            reason = getattr(rcvd, "reason", reason) or ""
        r.add(
            "10",
            "subscribe with a NaN camera position",
            "close 4400 naming `view.camera.position.x`",
            f"close {code}: {reason[:90]}",
            code == 4400 and "view." in reason,
        )


# ---------------------------------------------------------------------------------------
# Restart of a data dir with 4 aged scenes


def readyz_after(c: Ctx, data: Path) -> tuple[float, Server]:
    t = time.monotonic()
    srv = Server(c.binary, data)
    while True:
        try:
            if srv.http("GET", "/readyz", timeout=5)[0] == 200:
                return time.monotonic() - t, srv
        except OSError:
            pass
        if time.monotonic() - t > 120:
            return math.inf, srv
        time.sleep(0.005)


def item_restart(c: Ctx) -> None:
    r = c.report
    ticks = c.args.restart_ticks
    s = c.side("restart")
    tok = s.tenant("aged")
    ids = [s.scene(tok, fox_scenario(100), name=f"aged{i}") for i in range(4)]
    cap = 500_000 // 100
    t0 = time.monotonic()
    budget = c.args.restart_age_s

    def age(sid: str) -> None:
        s.ok("POST", f"/v1/scenes/{sid}/control", {"pause": True}, tok)
        done = 0
        while done < ticks and time.monotonic() - t0 < budget:
            n = min(cap, ticks - done)
            s.ok("POST", f"/v1/scenes/{sid}/control", {"step": n}, tok)
            done += n

    ts = [threading.Thread(target=age, args=(x,)) for x in ids]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    aged = [int(s.ok("GET", f"/v1/scenes/{x}", token=tok)["tick"]) for x in ids]
    digests = {
        x: s.ok("GET", f"/v1/scenes/{x}/state", token=tok)["digest"] for x in ids
    }
    print(f"aged 4 scenes to ticks {aged} in {time.monotonic() - t0:.0f} s", flush=True)
    assert s.stop() == 0
    graceful: list[float] = []
    killed: list[float] = []
    notes: list[str] = []
    # Three starts after a graceful stop (the scenes paused: digests must be equal) ...
    for _ in range(3):
        dt, srv = readyz_after(c, s.data)
        graceful.append(dt)
        same = all(
            srv.ok("GET", f"/v1/scenes/{x}/state", token=tok)["digest"] == digests[x]
            for x in ids
        )
        notes.append(
            f"replayed {srv.metric('rigstream_replayed_ticks_total'):.0f}"
            f"{'' if same else ' DIGEST DIFFERS'}"
        )
        if srv.stop() != 0:
            notes.append("graceful stop failed")
    # ... then three after kill -9 of the server with the scenes running.
    dt, srv = readyz_after(c, s.data)
    for x in ids:
        srv.ok("POST", f"/v1/scenes/{x}/control", {"pause": False}, tok)
    time.sleep(2.0)
    srv.kill9()
    for _ in range(3):
        dt, srv = readyz_after(c, s.data)
        killed.append(dt)
        notes.append(f"replayed {srv.metric('rigstream_replayed_ticks_total'):.0f}")
        time.sleep(2.0)
        srv.kill9()
    dt, srv = readyz_after(c, s.data)
    srv.stop()
    worst = max(graceful + killed)
    r.add(
        "restart",
        f"4 scenes of 100 Foxes aged {min(aged):,}..{max(aged):,} ticks: start to /readyz 200",
        "≤ 2 s (aged 90,000 ticks)",
        f"after a graceful stop {', '.join(f'{x:.2f}' for x in graceful)} s; after kill -9 "
        f"{', '.join(f'{x:.2f}' for x in killed)} s ({'; '.join(notes)})",
        worst <= 2.0
        and min(aged) >= ticks
        and not any("DIFFERS" in n or "failed" in n for n in notes),
    )


# ---------------------------------------------------------------------------------------
# The run


ITEMS: dict[str, Callable[[Ctx], None]] = {
    "0": item_baseline,
    "1": item_quota,
    "2": item_scenario_values,
    "3": item_command_values,
    "4": item_timeouts,
    "5": item_tokenless_flood,
    "6": item_upload_flood,
    "7": item_long_step,
    "8": item_storage,
    "9": item_minor,
    "10": item_views,
    "restart": item_restart,
}
MAIN_SERVER = {"0", "1", "2", "3", "4", "5", "6", "7", "9", "10"}


def main_metrics(c: Ctx) -> tuple[float, float]:
    """The main server's frames dropped and tick overruns so far (all subscribers, scenes)."""
    if c.server is None or c.server.proc.poll() is not None:
        return (0.0, 0.0)
    return (
        c.server.metric("rigstream_frames_dropped_total"),
        c.server.metric("rigstream_tick_overruns_total"),
    )


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--bin",
        default=os.path.expanduser("~/.cache/rigstream-target/release/rigstream"),
    )
    ap.add_argument(
        "--only", default="", help="comma-separated items: " + ", ".join(ITEMS)
    )
    ap.add_argument(
        "--work",
        default="",
        help="where the data dirs and logs go (default: a temp dir)",
    )
    ap.add_argument("--markdown", default="", help="write the results table here")
    ap.add_argument("--restart-ticks", type=int, default=90_000)
    ap.add_argument(
        "--baseline-s", type=float, default=30.0, help="item 0's quiet time"
    )
    ap.add_argument(
        "--restart-age-s",
        type=float,
        default=600.0,
        help="the most seconds spent ageing",
    )
    args = ap.parse_args()
    only = [x for x in args.only.split(",") if x] or list(ITEMS)
    unknown = [x for x in only if x not in ITEMS]
    if unknown:
        ap.error(f"unknown items {unknown}")
    _soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    resource.setrlimit(resource.RLIMIT_NOFILE, (min(hard, 8192), hard))
    work = Path(args.work or tempfile.mkdtemp(prefix="rigstream-probe-"))
    work.mkdir(parents=True, exist_ok=True)
    report = Report()
    c = Ctx(args.bin, work, report, args=args)
    print(
        f"probe: {args.bin}; work dir {work}; load average {os.getloadavg()}",
        flush=True,
    )
    t_run = time.monotonic()
    if MAIN_SERVER & set(only):
        c.server = Server(
            args.bin, work / "main", "characters_per_tenant = 300", nofile=8192
        )
        c.healthy_scene = c.server.scene(
            c.server.admin, fox_scenario(100), name="healthy"
        )
        c.healthy = Healthy(c.server, c.server.admin, c.healthy_scene)
        time.sleep(3)
        c.healthy.mark()
        time.sleep(5)
        f, g, lat, secs, _ = c.healthy.since()
        print(
            f"healthy subscriber baseline: {f} frames in {secs:.1f} s, {g} ticks skipped, "
            f"latency ≤ {lat:.0f} ms; server RSS {c.server.rss_mib():.0f} MiB",
            flush=True,
        )
    try:
        for item in only:
            t = time.monotonic()
            if c.healthy:
                c.healthy.mark()
            m0 = main_metrics(c)
            try:
                ITEMS[item](c)
            except Exception as e:  # noqa: BLE001 - a crash of one item is its FAIL
                import traceback

                traceback.print_exc()
                report.add(
                    item, "the item ran", "to its end", f"raised {e!r}"[:200], False
                )
            if c.healthy and item in MAIN_SERVER:
                f, g, lat, secs, closed = c.healthy.since()
                alive = c.server is not None and c.server.proc.poll() is None
                m1 = main_metrics(c) if alive else m0
                drops, overruns = (m1[0] - m0[0], m1[1] - m0[1])
                report.add(
                    item,
                    "healthy subscriber (100 Foxes, WebSocket) during the item",
                    "no ticks skipped, stream open",
                    f"{f} frames in {secs:.0f} s, {g} ticks skipped, "
                    f"latency ≤ {lat:.0f} ms{', CLOSED' if closed else ''}"
                    f"{'' if alive else ', SERVER DIED'}"
                    f" (server-wide: {drops:.0f} frames dropped, {overruns:.0f} tick overruns)",
                    g == 0 and not closed and alive,
                )
            print(f"-- item {item}: {time.monotonic() - t:.0f} s", flush=True)
    finally:
        if c.server:
            code = c.server.stop()
            print(f"main server stopped: exit {code}", flush=True)
    fails = [x for x in report.checks if not x.ok]
    print(
        f"\n{len(report.checks) - len(fails)} PASS, {len(fails)} FAIL "
        f"in {time.monotonic() - t_run:.0f} s; "
        f"load average {os.getloadavg()}; logs in {work}"
    )
    if args.markdown:
        Path(args.markdown).write_text(report.markdown() + "\n")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
