#!/usr/bin/env bash
# Checks that the tree's map of itself is true, in three parts:
#   1. every path ARCHITECTURE.md names (in backticks, containing a slash) exists;
#   2. the tree (tracked files and untracked ones git does not ignore) holds no editor or
#      merge backup files (*.orig, *.rej, *~, *.bak, *.tmp, *.swp, #name#, ...);
#   3. every crate under server/ lists each of its source files in the `# Layout` section of
#      its crate docs (the `//!` block at the top of src/lib.rs, or src/main.rs for a
#      binary), and lists no file that does not exist; a crate whose src/ holds only its
#      root file needs no Layout.
#
# The Layout format (part 3): one bullet per file under src/, its path relative to src/ in
# backticks, first on the line; continuation lines are indented. lib.rs, main.rs and files
# under src/bin/ are not listed. The section ends at the next `//! #` heading or at the end
# of the crate docs.
#
#   //! # Layout
#   //! - `encoder.rs`: the encoder of one delta chain.
#   //! - `scene/ops.rs`: the operations a scene runs between ticks, each
#   //!   acknowledged after its journal commit.
#
# Run from anywhere: bash tests/check_architecture.sh (exit 0: all three hold).
set -euo pipefail
cd "$(dirname "$0")/.."
failed=0

# The tree as git sees it: tracked files still on disk plus untracked, non-ignored ones.
tree_files() {
  git ls-files --cached --others --exclude-standard | while IFS= read -r f; do
    [ -e "$f" ] && printf '%s\n' "$f"
  done
}

# 1. Paths named in ARCHITECTURE.md.
arch_ok=1
while read -r path; do
  if [ ! -e "$path" ]; then
    echo "ARCHITECTURE.md names missing path: $path (fix the path or drop it from ARCHITECTURE.md)"
    arch_ok=0
    failed=1
  fi
done < <(grep -o '`[A-Za-z0-9_./-]*/[A-Za-z0-9_./-]*`' ARCHITECTURE.md | tr -d '`' | sort -u)
[ "$arch_ok" = 1 ] && echo "ARCHITECTURE.md paths all exist"

# 2. Backup and merge leftovers.
backups=$(tree_files | grep -E '(\.orig|\.rej|\.bak|\.tmp|\.swp|\.swo|\.swn|~)$|(^|/)(#[^/]*#|\.#[^/]*)$|\.(BACKUP|BASE|LOCAL|REMOTE)\.[^/]*$' || true)
if [ -n "$backups" ]; then
  while IFS= read -r f; do
    echo "backup file in the tree: $f (delete it: git rm, or rm if untracked)"
  done <<<"$backups"
  failed=1
else
  echo "no backup files in the tree"
fi

# 3. Crate Layout sections.
# Prints the paths listed in the `# Layout` section of a crate root's leading `//!` block,
# or the single line `!no-layout` when the block has no such section.
layout_entries() {
  awk '
    # The crate docs: leading `//!` lines, inner attributes and blank lines.
    !/^\/\/!/ && !/^#!\[/ && !/^[[:space:]]*$/ { exit }
    !/^\/\/!/ { next }
    # Lines inside a code fence are not headings.
    /^\/\/![[:space:]]*```/ { fenced = !fenced; next }
    fenced { next }
    /^\/\/![[:space:]]*#+[[:space:]]/ {
      in_layout = ($0 ~ /^\/\/![[:space:]]*#+[[:space:]]+Layout[[:space:]]*$/)
      if (in_layout) seen = 1
      next
    }
    in_layout && /^\/\/! - `[^`]+`/ {
      line = $0
      sub(/^\/\/! - `/, "", line)
      sub(/`.*/, "", line)
      print line
    }
    END { if (!seen) print "!no-layout" }
  ' "$1"
}

for crate_dir in server/*/; do
  crate_dir=${crate_dir%/}
  src="$crate_dir/src"
  if [ -f "$src/lib.rs" ]; then
    root="$src/lib.rs"
  elif [ -f "$src/main.rs" ]; then
    root="$src/main.rs"
  else
    continue
  fi
  files=$(tree_files | grep -E "^$src/.*\.rs$" | sed "s|^$src/||" |
    grep -v -x -E 'lib\.rs|main\.rs' | grep -v -E '^bin/' | sort -u || true)
  listed=$(layout_entries "$root")
  # A crate that is its root file alone has nothing to list.
  if [ -z "$files" ] && [ "$listed" = "!no-layout" ]; then
    echo "$crate_dir: no source files besides $root"
    continue
  fi
  if [ "$listed" = "!no-layout" ]; then
    echo "$crate_dir: $root has no '# Layout' section in its crate docs (add '//! # Layout' with a line '//! - \`file.rs\`: what it holds' per source file)"
    failed=1
    continue
  fi
  crate_ok=1
  while IFS= read -r f; do
    [ -z "$f" ] && continue
    if ! grep -q -x -F -- "$f" <<<"$listed"; then
      echo "$crate_dir: $src/$f is not in the '# Layout' section of $root (add '//! - \`$f\`: what it holds')"
      crate_ok=0
    fi
  done <<<"$files"
  while IFS= read -r f; do
    [ -z "$f" ] && continue
    if [ ! -f "$src/$f" ]; then
      echo "$crate_dir: the '# Layout' section of $root names $f, which does not exist under $src/ (fix the path or drop the entry)"
      crate_ok=0
    fi
  done <<<"$listed"
  if [ "$crate_ok" = 1 ]; then echo "$crate_dir: Layout lists every source file"; else failed=1; fi
done

exit "$failed"
