"""Checks the licences of the Python and npm packages the tests and clients install.

Reads each distribution installed in `.venv` (`importlib.metadata`, so it must run under
`.venv/bin/python`) and every `package.json` under `clients/web/node_modules` and
`tests/threejs/node_modules`, prints one table row per package and exits 1 if a package's
licence is missing or falls outside the allowed list.

The allowed list is `deny.toml`'s `[licenses] allow` (the Rust dependencies' policy), plus
the permissive licences only Python packages use (`EXTRA_ALLOWED`). A licence is an SPDX
expression: `OR` needs one allowed side, `AND` needs both, `WITH` an exception keeps its
licence's verdict.

    .venv/bin/python tests/license_check.py
"""

from __future__ import annotations

import importlib.metadata
import json
import re
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NODE_MODULES = [
    ROOT / "clients" / "web" / "node_modules",
    ROOT / "tests" / "threejs" / "node_modules",
]

# Permissive licences that no Rust dependency uses, so deny.toml does not list them.
EXTRA_ALLOWED = {
    "MIT-0": "cffi (MIT without the attribution clause)",
    "PSF-2.0": "typing_extensions (the Python Software Foundation licence)",
}

# Packages whose metadata names no licence: (ecosystem, name, version) -> (SPDX, reason).
# Pinned to a version, so an upgrade is checked again.
CLARIFY = {
    ("pypi", "bvh", "0.3"): (
        "MIT",
        "no licence metadata or file; upstream's LICENSE (20tab/bvh-python) is MIT",
    ),
}

# Legacy `License:` values and the first lines of licence texts, as SPDX ids.
LICENSE_NAMES = {
    "mit license": "MIT",
    "the mit license": "MIT",
    "mit": "MIT",
    "bsd 2-clause license": "BSD-2-Clause",
    "bsd 3-clause license": "BSD-3-Clause",
    "apache software license": "Apache-2.0",
    "apache license 2.0": "Apache-2.0",
    "apache 2.0": "Apache-2.0",
    "isc license": "ISC",
}

# Trove classifiers, as SPDX ids.
CLASSIFIERS = {
    "License :: OSI Approved :: MIT License": "MIT",
    "License :: OSI Approved :: BSD License": None,  # which BSD is not said
    "License :: OSI Approved :: Apache Software License": "Apache-2.0",
    "License :: OSI Approved :: ISC License (ISCL)": "ISC",
    "License :: OSI Approved :: zlib/libpng License": "Zlib",
    "License :: OSI Approved :: Mozilla Public License 2.0 (MPL 2.0)": "MPL-2.0",
}

SPDX_ID = re.compile(r"^[A-Za-z0-9.+-]+$")


def allowed_licenses() -> set[str]:
    """deny.toml's allowed licences plus `EXTRA_ALLOWED`."""
    with open(ROOT / "deny.toml", "rb") as f:
        deny = tomllib.load(f)
    return set(deny["licenses"]["allow"]) | set(EXTRA_ALLOWED)


def tokens(expression: str) -> list[str]:
    """Splits an SPDX expression into ids, operators and parentheses."""
    return re.findall(r"\(|\)|[^\s()]+", expression)


def satisfied(expression: str, allowed: set[str]) -> bool:
    """Whether an SPDX expression can be met with allowed licences only.

    Recursive descent: `or_expr := and_expr (OR and_expr)*`, `and_expr := term (AND
    term)*`, `term := id [WITH exception] | ( or_expr )`. A malformed expression is not
    satisfied.
    """
    toks = tokens(expression)
    pos = 0

    def peek() -> str | None:
        return toks[pos] if pos < len(toks) else None

    def take() -> str:
        nonlocal pos
        if pos >= len(toks):
            raise ValueError("expression ends early")
        pos += 1
        return toks[pos - 1]

    def term() -> bool:
        tok = take()
        if tok == "(":
            value = or_expr()
            if take() != ")":
                raise ValueError("unbalanced parentheses")
            return value
        if not SPDX_ID.match(tok) or tok.upper() in ("AND", "OR", "WITH"):
            raise ValueError(f"not a licence id: {tok}")
        if peek() is not None and peek().upper() == "WITH":
            take()
            take()
        return tok.removesuffix("+") in allowed

    def and_expr() -> bool:
        value = term()
        while peek() is not None and peek().upper() == "AND":
            take()
            value = term() and value
        return value

    def or_expr() -> bool:
        value = and_expr()
        while peek() is not None and peek().upper() == "OR":
            take()
            value = and_expr() or value
        return value

    try:
        value = or_expr()
        return value and pos == len(toks)
    except ValueError:
        return False


def is_expression(text: str) -> bool:
    """Whether a free-text licence field is already an SPDX expression."""
    return all(SPDX_ID.match(t) or t in "()" for t in tokens(text)) and bool(text)


def python_license(dist: importlib.metadata.Distribution) -> tuple[str | None, str]:
    """A distribution's licence as SPDX and where it was read.

    In order: `License-Expression`, a `License` field that is an expression or a known
    name (or a licence text whose first line is one), the licence file's first line, the
    classifiers, then `CLARIFY`.
    """
    meta = dist.metadata
    name, version = meta["Name"], dist.version
    if meta.get("License-Expression"):
        return meta["License-Expression"], "License-Expression"
    text = (meta.get("License") or "").strip()
    if text:
        first = text.splitlines()[0].strip()
        if first.lower() in LICENSE_NAMES:
            return LICENSE_NAMES[first.lower()], "License"
        if "\n" not in text and is_expression(text):
            return text, "License"
    for file in meta.get_all("License-File") or []:
        body = dist.read_text(f"licenses/{file}") or dist.read_text(file) or ""
        first = body.strip().splitlines()[0].strip().lower() if body.strip() else ""
        if first in LICENSE_NAMES:
            return LICENSE_NAMES[first], f"{file} (first line)"
    ids = {
        CLASSIFIERS.get(c)
        for c in meta.get_all("Classifier") or []
        if c.startswith("License ::")
    }
    ids.discard(None)
    if len(ids) == 1:
        return ids.pop(), "classifier"
    clarified = CLARIFY.get(("pypi", name.lower(), version))
    if clarified:
        return clarified[0], f"clarified: {clarified[1]}"
    return None, "no licence metadata"


def python_rows() -> list[tuple[str, str, str, str | None, str]]:
    """(ecosystem, name, version, licence, source) for each distribution in `.venv`."""
    rows = {}
    for dist in importlib.metadata.distributions():
        name = dist.metadata["Name"]
        spdx, source = python_license(dist)
        rows[name.lower()] = ("pypi", name, dist.version, spdx, source)
    return sorted(rows.values(), key=lambda r: r[1].lower())


def package_dirs(node_modules: Path) -> list[Path]:
    """Every package folder under a `node_modules`, nested ones included."""
    found = []
    for entry in sorted(node_modules.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.name.startswith("@"):
            found += [
                p for p in sorted(entry.iterdir()) if (p / "package.json").is_file()
            ]
        elif (entry / "package.json").is_file():
            found.append(entry)
    for package in list(found):
        if (package / "node_modules").is_dir():
            found += package_dirs(package / "node_modules")
    return found


def npm_rows() -> list[tuple[str, str, str, str | None, str]]:
    """(ecosystem, name, version, licence, source) for each npm package installed."""
    rows = {}
    for node_modules in NODE_MODULES:
        if not node_modules.is_dir():
            sys.exit(
                f"{node_modules.relative_to(ROOT)} is missing: run npm ci there first"
            )
        for package in package_dirs(node_modules):
            manifest = json.loads(
                (package / "package.json").read_text(encoding="utf-8")
            )
            name, version = (
                manifest.get("name", package.name),
                manifest.get("version", "?"),
            )
            spdx, source = npm_license(manifest)
            clarified = CLARIFY.get(("npm", name, version))
            if spdx is None and clarified:
                spdx, source = clarified[0], f"clarified: {clarified[1]}"
            rows[(name, version)] = ("npm", name, version, spdx, source)
    return sorted(rows.values(), key=lambda r: r[1].lower())


def npm_license(manifest: dict) -> tuple[str | None, str]:
    """A package.json's licence: `license` (a string or a legacy object) or `licenses`."""
    value = manifest.get("license")
    if isinstance(value, dict):
        value = value.get("type")
    if isinstance(value, str) and value.strip():
        return value.strip(), "license"
    legacy = manifest.get("licenses")
    if isinstance(legacy, list) and legacy:
        types = [
            item.get("type") if isinstance(item, dict) else item for item in legacy
        ]
        if all(isinstance(t, str) and t for t in types):
            return " OR ".join(types), "licenses"
    return None, "no licence field"


def main() -> int:
    """Prints the table and returns 1 if any package is refused."""
    allowed = allowed_licenses()
    rows = python_rows() + npm_rows()
    refused = [r for r in rows if r[3] is None or not satisfied(r[3], allowed)]
    widths = [max(len(str(r[i] or "-")) for r in rows) for i in range(4)]
    for row in rows:
        verdict = "REFUSED" if row in refused else "ok"
        cells = [str(row[i] or "-").ljust(widths[i]) for i in range(4)]
        print(f"{verdict:7}  {'  '.join(cells)}  ({row[4]})")
    pypi = sum(r[0] == "pypi" for r in rows)
    print(
        f"\n{pypi} Python and {len(rows) - pypi} npm packages; {len(refused)} refused"
    )
    if refused:
        print("allowed: " + ", ".join(sorted(allowed)), file=sys.stderr)
        print(
            "To fix: replace the package, or if its licence is allowed but not in its "
            "metadata, add it to CLARIFY in tests/license_check.py with the reason.",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
