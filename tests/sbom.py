"""Writes the server's CycloneDX SBOM, `deploy/sbom.cdx.json`, from `cargo metadata`.

The server is the `rigstream` binary (`rigstream-cli`). Its components are every crate it
depends on, through normal and build dependencies, when built for x86_64 Linux (a fixed
target, so the file is the same whichever machine writes it). Each component carries its
name, version, purl (`pkg:cargo/NAME@VERSION`), licence expression (deny.toml's
clarification where a crate states none) and, for registry crates, the SHA-256 of its
`.crate` file from Cargo.lock. Crates that end up in the binary have scope `required`;
those that only run at build time (build-script dependencies, proc-macros and what they
use) have scope `excluded`. The file has no timestamp or serial number, so it changes only
when the dependencies do.

    .venv/bin/python tests/sbom.py           # rewrite deploy/sbom.cdx.json
    .venv/bin/python tests/sbom.py --check   # exit 1 if it is not current (./test.sh)
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SBOM = ROOT / "deploy" / "sbom.cdx.json"
ROOT_PACKAGE = "rigstream-cli"
TARGET = "x86_64-unknown-linux-gnu"


def cargo_metadata() -> dict:
    """The locked dependency graph for `TARGET`."""
    out = subprocess.run(
        [
            "cargo",
            "metadata",
            "--format-version",
            "1",
            "--locked",
            "--filter-platform",
            TARGET,
        ],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out)


def lock_checksums() -> dict[tuple[str, str], str]:
    """(name, version) -> SHA-256 of the `.crate` file, from Cargo.lock."""
    with open(ROOT / "Cargo.lock", "rb") as f:
        lock = tomllib.load(f)
    return {
        (p["name"], p["version"]): p["checksum"]
        for p in lock["package"]
        if "checksum" in p
    }


def clarified_licenses() -> dict[str, str]:
    """Crate name -> licence expression, from deny.toml's `[[licenses.clarify]]`."""
    with open(ROOT / "deny.toml", "rb") as f:
        deny = tomllib.load(f)
    return {
        c["crate"].split("@")[0]: c["expression"]
        for c in deny["licenses"].get("clarify", [])
    }


def spdx(license_field: str) -> str:
    """A Cargo `license` field as an SPDX expression (the old `/` separator means OR)."""
    return re.sub(r"\s*/\s*", " OR ", license_field.strip())


def purl(package: dict) -> str:
    """The package URL of a crate."""
    return f"pkg:cargo/{package['name']}@{package['version']}"


def walk(metadata: dict) -> tuple[set[str], set[str], dict[str, set[str]]]:
    """The ids the server needs at run time, those it needs to build, and the edges.

    Run time: reachable from `ROOT_PACKAGE` through normal dependencies without passing a
    proc-macro. Build time: everything else reachable through normal or build edges.
    """
    packages = {p["id"]: p for p in metadata["packages"]}
    nodes = {n["id"]: n for n in metadata["resolve"]["nodes"]}
    proc_macro = {
        pid
        for pid, p in packages.items()
        if any("proc-macro" in t["kind"] for t in p["targets"])
    }
    (root,) = [
        pid
        for pid in metadata["workspace_members"]
        if packages[pid]["name"] == ROOT_PACKAGE
    ]

    def kinds(dep: dict) -> set[str | None]:
        return {k["kind"] for k in dep["dep_kinds"]}

    edges: dict[str, set[str]] = {}
    runtime, everything = {root}, {root}
    stack = [root]
    while stack:
        pid = stack.pop()
        edges[pid] = set()
        for dep in nodes[pid]["deps"]:
            dep_kinds = kinds(dep)
            if not dep_kinds & {None, "build"}:
                continue
            edges[pid].add(dep["pkg"])
            if dep["pkg"] not in everything:
                everything.add(dep["pkg"])
                stack.append(dep["pkg"])
    stack = [root]
    while stack:
        pid = stack.pop()
        for dep in nodes[pid]["deps"]:
            child = dep["pkg"]
            if None in kinds(dep) and child not in proc_macro and child not in runtime:
                runtime.add(child)
                stack.append(child)
    return runtime, everything - runtime, edges


def component(package: dict, scope: str, checksums: dict, clarify: dict) -> dict:
    """One CycloneDX component for a crate."""
    entry: dict = {
        "type": "library",
        "bom-ref": purl(package),
        "name": package["name"],
        "version": package["version"],
        "scope": scope,
        "purl": purl(package),
    }
    if package["license"]:
        entry["licenses"] = [{"expression": spdx(package["license"])}]
    elif package["name"] in clarify:
        entry["licenses"] = [{"expression": clarify[package["name"]]}]
    checksum = checksums.get((package["name"], package["version"]))
    if checksum and package["source"]:
        entry["hashes"] = [{"alg": "SHA-256", "content": checksum}]
    return entry


def sbom() -> dict:
    """The whole CycloneDX document."""
    metadata = cargo_metadata()
    packages = {p["id"]: p for p in metadata["packages"]}
    runtime, build_only, edges = walk(metadata)
    checksums, clarify = lock_checksums(), clarified_licenses()
    (root,) = [pid for pid in runtime if packages[pid]["name"] == ROOT_PACKAGE]

    def key(pid: str) -> tuple[str, str]:
        return packages[pid]["name"], packages[pid]["version"]

    components = [
        component(
            packages[pid],
            "required" if pid in runtime else "excluded",
            checksums,
            clarify,
        )
        for pid in sorted((runtime | build_only) - {root}, key=key)
    ]
    main = component(packages[root], "required", checksums, clarify)
    main["type"] = "application"
    del main["scope"]
    dependencies = [
        {
            "ref": purl(packages[pid]),
            "dependsOn": sorted({purl(packages[d]) for d in edges[pid]}),
        }
        for pid in sorted(edges, key=key)
    ]
    return {
        "bomFormat": "CycloneDX",
        "specVersion": "1.6",
        "version": 1,
        "metadata": {
            "tools": {"components": [{"type": "application", "name": "tests/sbom.py"}]},
            "component": main,
            "properties": [{"name": "cargo:target", "value": TARGET}],
        },
        "components": components,
        "dependencies": dependencies,
    }


def main() -> int:
    """Writes the SBOM, or with `--check` compares it with the file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--check", action="store_true", help="fail if the file is not current"
    )
    parser.add_argument(
        "--output", type=Path, default=SBOM, help="where to write or compare"
    )
    args = parser.parse_args()
    document = sbom()
    text = json.dumps(document, indent=2, ensure_ascii=False) + "\n"
    required = sum(c["scope"] == "required" for c in document["components"])
    summary = (
        f"{len(document['components'])} components ({required} in the binary, "
        f"{len(document['components']) - required} build-time only)"
    )
    if args.check:
        current = (
            args.output.read_text(encoding="utf-8") if args.output.exists() else ""
        )
        if current != text:
            print(
                f"{args.output.relative_to(ROOT)} is not current with Cargo.lock.\n"
                "To fix: run `.venv/bin/python tests/sbom.py` and commit the file.",
                file=sys.stderr,
            )
            return 1
        print(f"{args.output.relative_to(ROOT)} is current: {summary}")
        return 0
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output.relative_to(ROOT)}: {summary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
