"""The Python client against a cluster on this machine (real processes): a throwaway
PostgreSQL, one `nats-server`, one `rigstream sim` and two `rigstream edge`s. A client given
both edges goes on through the second when the first is killed."""

from __future__ import annotations

import contextlib
import glob
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from test_service import ROOT, SCENARIO, _binary

import rigstream


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def _postgres() -> Iterator[str]:
    """A throwaway PostgreSQL cluster (as root, run as the `postgres` user, which
    PostgreSQL asks for); yields its connection string."""
    bins = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    assert bins, "PostgreSQL's server binaries are missing: ./test.sh installs them"
    bin_dir = Path(bins[-1]).parent
    d = Path(tempfile.mkdtemp(prefix="rigstream-py-pg-"))
    run_as: list[str] = []
    if os.geteuid() == 0:
        shutil.chown(d, "postgres", "postgres")
        run_as = ["runuser", "-u", "postgres", "--"]
    data, port = d / "data", _free_port()
    initdb = [str(bin_dir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres"]
    flags = ["-E", "UTF8", "--locale=C", "--no-sync"]
    subprocess.run([*run_as, *initdb, *flags], check=True, capture_output=True)
    opts = f"-p {port} -k {d} -c listen_addresses=127.0.0.1 -F"
    ctl = [*run_as, str(bin_dir / "pg_ctl"), "-D", str(data)]
    start = [*ctl, "-o", opts, "-l", str(d / "log"), "-w", "start"]
    subprocess.run(start, check=True, capture_output=True)
    try:
        yield f"host=127.0.0.1 port={port} user=postgres dbname=postgres"
    finally:
        subprocess.run([*ctl, "-m", "immediate", "-w", "stop"], capture_output=True)
        shutil.rmtree(d, ignore_errors=True)


@contextlib.contextmanager
def _nats() -> Iterator[str]:
    installed = Path.home() / ".cache/rigstream-tools/bin/nats-server"
    exe = os.environ.get("RIGSTREAM_NATS_SERVER") or str(installed)
    assert Path(exe).exists(), f"nats-server is not at {exe}: ./test.sh installs it"
    port = _free_port()
    proc = subprocess.Popen([exe, "-a", "127.0.0.1", "-p", str(port)], stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 10
    while True:
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=1):
            break
        assert time.monotonic() < deadline, "nats-server did not start"
        time.sleep(0.05)
    try:
        yield f"nats://127.0.0.1:{port}"
    finally:
        proc.kill()
        proc.wait()


def _role(role: str, data: Path, store: str, nats: str) -> tuple[subprocess.Popen, dict]:
    listen = ["--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0", "--data-dir", str(data)]
    cluster = ["--no-demo", "--store-url", store, "--nats", nats]
    proc = subprocess.Popen(
        [_binary(), role, *listen, "--assets-dir", str(ROOT / "assets"), *cluster],
        stdout=subprocess.PIPE,
        stderr=sys.stderr,
        text=True,
        env={**os.environ, "RIGSTREAM_LOG": "warn"},
    )
    line = json.loads(proc.stdout.readline())
    assert line["event"] == "listening"
    return proc, {"grpc": line["grpc"], "http": line["http"]}


@contextlib.contextmanager
def _cluster() -> Iterator[tuple[str, list[tuple[subprocess.Popen, dict]]]]:
    """PostgreSQL, one nats-server, one sim and two edges; yields the operator token and the
    edges (process, addresses). Everything is stopped and removed afterwards."""
    with _postgres() as store, _nats() as nats:
        root = Path(tempfile.mkdtemp(prefix="rigstream-py-cluster-"))
        procs: list[subprocess.Popen] = []
        try:
            for d in ("sim", "e1", "e2"):
                (root / d).mkdir()
            sim, _ = _role("sim", root / "sim", store, nats)
            procs.append(sim)
            token = (root / "sim" / "admin-token").read_text().strip()
            edges = []
            for name in ("e1", "e2"):
                (root / name / "admin-token").write_text(token + "\n")
                p, a = _role("edge", root / name, store, nats)
                procs.append(p)
                edges.append((p, a))
            yield token, edges
        finally:
            for p in procs:
                with contextlib.suppress(ProcessLookupError):
                    p.kill()
                p.wait()
            shutil.rmtree(root, ignore_errors=True)


@pytest.mark.parametrize("transport", ["grpc", "ws"])
def test_a_client_given_two_edges_goes_on_through_the_second_one(transport: str) -> None:
    """Killing the edge the client uses: its subscription reconnects to the other edge."""
    with _cluster() as (token, edges):
        client = rigstream.Client(
            [a["grpc"] for _, a in edges], token, http=[a["http"] for _, a in edges]
        )
        scene = client.create_scene(scenario=SCENARIO).id
        sub = client.subscribe(scene, transport=transport, max_reconnects=8)
        frames = iter(sub)
        before = [next(frames).tick for _ in range(10)]
        edges[0][0].kill()
        edges[0][0].wait()
        after = [next(frames) for _ in range(30)]
        assert sub.reconnects >= 1, "the subscription reconnected"
        assert client.target == edges[1][1]["grpc"], "it moved to the second edge"
        ticks = [f.tick for f in after]
        assert ticks == sorted(ticks) and ticks[0] > before[-1], (before, ticks)
        for f in after[-5:]:
            for c in f.characters.values():
                assert np.isfinite(c.local).all()
        client.close()


def test_the_async_client_moves_to_the_next_edge_when_asked() -> None:
    """An async subscription is one connection: after the edge dies the caller moves on."""
    import asyncio

    with _cluster() as (token, edges):

        async def run() -> list[int]:
            c = rigstream.AsyncClient([a["grpc"] for _, a in edges], token)
            scene = (await c.create_scene(scenario=SCENARIO)).id
            edges[0][0].kill()
            edges[0][0].wait()
            assert await c.next_address()
            assert c.target == edges[1][1]["grpc"]
            ticks = []
            async with c.subscribe(scene) as sub:
                async for f in sub:
                    ticks.append(f.tick)
                    if len(ticks) == 5:
                        break
            await c.close()
            return ticks

        ticks = asyncio.run(run())
        assert len(ticks) == 5 and ticks == sorted(ticks)


def test_addresses_split_host_port_lists_but_not_grpc_targets() -> None:
    from rigstream.client import addresses

    assert addresses("a:1, b:2") == ["a:1", "b:2"]
    assert addresses(["a:1", "b:2"]) == ["a:1", "b:2"]
    assert addresses("ipv4:10.0.0.1:1,10.0.0.2:2") == ["ipv4:10.0.0.1:1,10.0.0.2:2"]
    assert addresses("dns:///edges.local:50051") == ["dns:///edges.local:50051"]
    assert addresses(None) == []
    with pytest.raises(ValueError, match="one HTTP address per gRPC address"):
        rigstream.Client(["a:1", "b:2"], "t", http=["h:1"])
