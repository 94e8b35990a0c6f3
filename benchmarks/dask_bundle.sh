#!/usr/bin/env bash
# The Dask wheels for the GPU machine (Python 3.12, x86-64, no package index), fetched here: dask, distributed
# and every package they need on Python 3.12 (the GPU image may hold some of them; the bundle does not rely on
# it), at the versions installed in this environment's Python (the ones the tests ran with), into .gpu/dask/
# (git-ignored). Then checks that the folder is complete for CPython 3.12 on x86-64 Linux (every requirement of
# every wheel met by a wheel there) and prints its size: it travels with a device call (carry .gpu/dask), < 60 MiB.
#   bash benchmarks/dask_bundle.sh            (PY=/path/to/python to read the versions from another Python)
# On the GPU machine, benchmarks/dask_gpu.sh installs them into /tmp/dasksite.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
DEST=.gpu/dask
# dask's and distributed's requirements on Python 3.12 (their METADATA's Requires-Dist; importlib_metadata and
# zipp only below 3.12), with those of their requirements (partd: locket, toolz; jinja2: markupsafe)
NAMES="dask distributed click cloudpickle fsspec packaging partd pyyaml toolz jinja2 markupsafe locket msgpack
psutil sortedcontainers tblib tornado zict"
# shellcheck disable=SC2086
specs=$("$PY" - $NAMES <<'PYEOF'
import sys
from importlib.metadata import PackageNotFoundError, version
out = []
for name in sys.argv[1:]:
    try:
        out.append(f"{name}=={version(name)}")
    except PackageNotFoundError:
        sys.exit(f"dask_bundle: {name} is not installed in {sys.executable}: install 'warpgran[dask]' there "
                 "(or give PY=)")
print(" ".join(out))
PYEOF
)
PLAT="--python-version 3.12 --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64
      --platform manylinux2014_x86_64 --platform manylinux_2_12_x86_64 --platform manylinux2010_x86_64
      --platform manylinux_2_5_x86_64 --platform manylinux1_x86_64"
rm -rf "$DEST" && mkdir -p "$DEST"
echo "dask_bundle: $specs"
# shellcheck disable=SC2086
"$PY" -m pip download -q --no-deps --only-binary=:all: $PLAT -d "$DEST" $specs
# Complete: every Requires-Dist of every wheel (markers evaluated for CPython 3.12 on x86-64 Linux, no extras;
# pip's own resolver would evaluate them for the Python running here) is met by a wheel of the folder.
"$PY" - "$DEST" <<'PYEOF'
import sys
import zipfile
from email.parser import Parser
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

env = dict(python_version="3.12", python_full_version="3.12.3", implementation_name="cpython",
           platform_python_implementation="CPython", sys_platform="linux", platform_system="Linux",
           platform_machine="x86_64", os_name="posix", extra="")
wheels = sorted(Path(sys.argv[1]).glob("*.whl"))
meta = {}
for w in wheels:
    with zipfile.ZipFile(w) as z:
        name = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        m = Parser().parsestr(z.read(name).decode())
    meta[canonicalize_name(m["Name"])] = (Version(m["Version"]), m.get_all("Requires-Dist") or [])
missing = [f"{top} itself" for top in ("dask", "distributed") if top not in meta]
for name, (_, reqs) in sorted(meta.items()):
    for r in map(Requirement, reqs):
        if r.marker is not None and not r.marker.evaluate(env):
            continue
        have = meta.get(canonicalize_name(r.name))
        if have is None or not r.specifier.contains(have[0], prereleases=True):
            missing.append(f"{name} needs {r} (bundle: {have[0] if have else 'none'})")
size = sum(w.stat().st_size for w in wheels)
if missing:
    sys.exit("dask_bundle: incomplete for CPython 3.12: " + "; ".join(missing))
print(f"dask_bundle: {len(wheels)} wheels in {sys.argv[1]}, {size / 2**20:.1f} MiB, complete for CPython 3.12 "
      "(every requirement met inside the folder): " + ", ".join(f"{n} {v}" for n, (v, _) in sorted(meta.items())))
if size >= 60 * 2**20:
    sys.exit("dask_bundle: the bundle is 60 MiB or more: too large to travel with a device call")
PYEOF
