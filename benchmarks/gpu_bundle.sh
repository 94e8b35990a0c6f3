#!/usr/bin/env bash
# Repacks the Warp bundle of ../shared/gpu/make-bundle.sh (.gpu/a + .gpu/b, 80 MB: two calls back to back on the
# GPU machine) into one file that fits one call's 64 MiB carry: xz with the x86 branch filter and a 256 MiB
# dictionary shrinks warp.so's machine code (62 MB; ~5 min on 2 cores). Then a single call stages and runs:
#     run(carry=[".gpu/one"], command="mkdir -p /tmp/site && xz -d < .gpu/one/warp.tar.xz | tar x -C /tmp/site \
#         && export PYTHONPATH=/tmp/site:$PWD && bash benchmarks/gpu_suite.sh 540 study")
# The call carries the working tree too: .gpu/one (59.3 MiB) fits only while the tree is under 4.7 MiB, and on
# 2026-12-24 it was 6.0 MiB (docs/ alone 4.9 MB), so the call was refused. Check first with
# `bash benchmarks/carry_size.sh .gpu/one`; otherwise stage in two calls (.gpu/a, then .gpu/b).
# Usage, from the project root:  bash benchmarks/gpu_bundle.sh [WARP_VERSION]   (as make-bundle.sh; default 1.19.0)
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
../shared/gpu/make-bundle.sh "$@"  # the two parts, if missing or of another Warp version (arguments passed on)
if [[ -f .gpu/one/warp.tar.xz && $(cat .gpu/one/version 2>/dev/null) == $(cat .gpu/version) ]]; then
  echo ".gpu/one/warp.tar.xz (warp-lang $(cat .gpu/version)) already there"; exit 0
fi
tmp=$(mktemp -d); trap 'rm -rf "$tmp"' EXIT
cat .gpu/a/part_* .gpu/b/part_* | xz -d | tar x -C "$tmp"
mkdir -p .gpu/one
tar cf - -C "$tmp" . | xz -T2 --x86 --lzma2=preset=9e,dict=256MiB > .gpu/one/warp.tar.xz.part
mv .gpu/one/warp.tar.xz.part .gpu/one/warp.tar.xz
cp .gpu/version .gpu/one/version
ls -la .gpu/one/warp.tar.xz
