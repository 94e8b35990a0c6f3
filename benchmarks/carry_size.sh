#!/usr/bin/env bash
# What one device call would carry: the working tree (tracked files and untracked files git does not ignore, as the
# device tool copies them) plus the ignored paths named as arguments (the call's `carry`), against the 64 MiB limit.
# Run it before a call that carries large files (.gpu/one, a checkpoint archive): a refused call costs nothing, but
# the time spent finding what to leave out is the session's.
#     bash benchmarks/carry_size.sh .gpu/one            # -> "working tree 7.1 MiB + carry 59.3 MiB = 66.4 MiB: too large"
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
tree=$( { git ls-files -z; git ls-files -z --others --exclude-standard; } | xargs -0 -r stat -c %s -- 2>/dev/null \
        | awk '{s += $1} END {print s + 0}')
carry=0
for p in "$@"; do carry=$(( carry + $(du -sb -- "$p" | cut -f1) )); done
awk -v t="$tree" -v c="$carry" 'BEGIN {
  m = 1048576; total = (t + c) / m
  printf "working tree %.1f MiB + carry %.1f MiB = %.1f MiB: %s\n", t / m, c / m, total, (total <= 64 ? "fits" : "too large")
  exit (total <= 64 ? 0 : 1) }'
