#!/usr/bin/env bash
# Fails when ARCHITECTURE.md names a path (in backticks, containing a slash) that does not exist.
set -euo pipefail
cd "$(dirname "$0")/.."
missing=0
while read -r path; do
  if [ ! -e "$path" ]; then echo "ARCHITECTURE.md names missing path: $path"; missing=1; fi
done < <(grep -o '`[A-Za-z0-9_./-]*/[A-Za-z0-9_./-]*`' ARCHITECTURE.md | tr -d '`' | sort -u)
[ "$missing" = 0 ] && echo "ARCHITECTURE.md paths all exist"
exit "$missing"
