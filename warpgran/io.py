"""HDF5 run files.

Layout (format ``warpgran-run/1``; every dataset carries a ``unit`` attribute)::

    /                      attrs: format, code_version, warp_version, device (e.g. "cpu", "cuda:0"),
                                  device_name, scene (resolved scene, JSON), dim, dt [s], thickness_2d [m],
                                  box_length (dim,) [m] (the periodic lengths; 0 along the open y axis),
                                  periodic (dim,) bool, run_id (hex; the run's checkpoints carry the same),
                                  scene_sha256 (of the scene JSON); strings are fixed-length (see fixed_strings)
    /status                (1,) bytes: "running" | "complete" | "failed" | "interrupted" (a dataset,
                           so that it can change under SWMR)
    /message               (1,) bytes: the failure message, if any
    /grains/radius         (N,)            m
    /grains/fixed          (N,)            bool, glued base grains
    /grains/glued          (N,)            uint8, the same flag as a number (1: glued), for XDMF/ParaView
    /grains/mass           (N,)            kg (inf for glued grains)
    /frames/step           (T,)            int64
    /frames/time           (T,)            s
    /frames/position       (T, N, dim)     m
    /frames/velocity       (T, N, dim)     m/s
    /frames/angular_velocity (T, N) in 2D (about z) or (T, N, 3)   rad/s
    /frames/contact_pressure (T, N)        Pa, per-grain contact stress (see measure_kernels.contact_stress)
    /frames/coordination   (T, N)          contacts per grain
    /frames/mean_coordination (T,)         contacts per mobile grain, averaged over the mobile grains
    /frames/image          (T, N, dim)     int32 periodic image counts (LAMMPS' ix iy iz): the unwrapped
                                           position is position + image * box_length (frame_data.ImageTracker)
    /contacts/...          with ``contacts=True`` (``warpgran run --contacts``): the contacts of every frame,
                           concatenated: start (T,) and count (T,) index the rows of frame t; pairs (M, 2)
                           int32 (i < j), normal_force (M,) N, tangential_force (M, dim) N (on i),
                           normal (M, dim) unit vector from j to i (frame_data.contact_list)
    /profiles/...          with a [profiles] section (``warpgran run``): warpgran.measure's layout

Every frame dataset carries an HDF5 ``fletcher32`` checksum per chunk (one frame): a corrupted frame cannot be
read back silently. A failed run's last good state goes to the sidecar ``<run>.lastgood.h5`` (same fields, no T
axis), whose path is then also recorded in ``/message``.

Frames are appended and flushed one by one in SWMR mode, so a reader
(``h5py.File(path, "r", swmr=True)``) sees every complete frame while the run
goes on, and a killed run leaves a file holding every frame flushed before.
A frame with a non-finite value is never written: the run stops first.

Reading: :func:`open_run` is the one place that opens a run file for reading; it refuses a file shorter than its
HDF5 superblock says (truncated, or cut while a writer extended it) at once, instead of letting HDF5's SWMR reader
retry its metadata reads for minutes or read the missing bytes as zeros.

XDMF sidecar (``run.xdmf``, for ParaView's XDMF reader): written when the file is created and
rewritten atomically (a temporary file renamed over it) after frames are appended (after each of the
first 100, then at most every 2 s of wall time) and at close, so that it always lists only frames
that are in the file, also after a kill. A reader that does not open SWMR files (ParaView) needs the
writer closed; a file left by a killed writer opens with ``h5py.File(path, "r", swmr=True)``, or after
``h5clear -s run.h5`` (HDF5's tools) for every reader.
"""

from __future__ import annotations

import hashlib
import json
import os
import stat
import struct
import time as _time
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .writers import Writer

FORMAT = "warpgran-run/1"
FRAME_FIELDS = ("step", "time", "position", "velocity", "angular_velocity", "contact_pressure", "coordination",
                "mean_coordination", "image")


class OutputExistsError(FileExistsError):
    pass


class RunFileError(ValueError):
    """A run file that cannot be read or continued (truncated, foreign, not HDF5); one line."""


def fixed_strings(attrs: dict) -> dict:
    """String attributes as fixed-length bytes: stored in the (checksummed) object header, where h5py's default
    variable-length strings go to HDF5's global heap, which has no checksum and on which a changed byte can make
    HDF5 loop for ever. Read them back with :func:`text`."""
    return {k: np.bytes_(v.encode()) if isinstance(v, str) else v for k, v in attrs.items()}


def text(value) -> str | None:
    """A string attribute as str (fixed-length bytes decoded; None stays None)."""
    if isinstance(value, (bytes, np.bytes_)):
        return bytes(value).decode(errors="replace")
    return None if value is None else str(value)


def scene_sha256(scene) -> str:
    """Digest of a scene's resolved JSON: a run file and its checkpoints carry it (hex)."""
    return hashlib.sha256(scene.to_json().encode()).hexdigest()


_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _superblock(path: Path) -> dict | str:
    """{"size", "eof", "flags"} of an HDF5 file's superblock, or one line saying why it has none."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            return f"{path} is not a regular file"
        size = st.st_size
        with open(path, "rb") as fh:
            off = 0
            while off + 64 <= size:
                fh.seek(off)
                head = fh.read(64)
                if head[:8] == _HDF5_SIGNATURE:
                    break
                off = 512 if off == 0 else 2 * off
            else:
                return f"{path} is not an HDF5 file ({size} bytes, no HDF5 signature)"
    except OSError as e:
        return f"{path}: {e.strerror}"
    version = head[8]
    if version in (0, 1):
        osz, start, flags = head[13], (24 if version == 0 else 28), int.from_bytes(head[20:24], "little")
    elif version in (2, 3):
        osz, start, flags = head[9], 12, head[11]
    else:
        return f"{path}: unknown HDF5 superblock version {version} (a damaged file?)"
    if osz not in (2, 4, 8):
        return f"{path}: damaged HDF5 superblock"
    fmt = {2: "<H", 4: "<I", 8: "<Q"}[osz]
    base = struct.unpack_from(fmt, head, start)[0]
    eof = struct.unpack_from(fmt, head, start + 2 * osz)[0]
    return {"size": size, "eof": None if eof == (1 << (8 * osz)) - 1 else base + eof, "flags": flags}


def hdf5_truncation(path: str | Path) -> str | None:
    """None for a file at least as long as its HDF5 superblock's end-of-file address; otherwise (or for a
    file with no HDF5 superblock) one line saying why it cannot be read."""
    sb = _superblock(Path(path))
    if isinstance(sb, str):
        return sb
    if sb["eof"] is not None and sb["size"] < sb["eof"]:
        return (f"{path} is truncated: {sb['size']} bytes, its HDF5 header says {sb['eof']} (the file was cut, "
                f"or its writer was killed while extending it)")
    return None


SWMR_READ_ATTEMPTS = 10  # HDF5's default for SWMR readers is 100, with growing sleeps: minutes on a damaged file


def _swmr_fapl():
    """A file-access property list limiting SWMR metadata read attempts (``H5Pset_metadata_read_attempts``, which
    h5py does not wrap: called in the libhdf5 h5py loaded), or None where that library cannot be found."""
    import ctypes

    try:
        with open("/proc/self/maps") as fh:
            lib = next(ln.split()[-1] for ln in fh if "/libhdf5" in ln and "libhdf5_hl" not in ln
                       and os.path.basename(ln.split()[-1]).startswith("libhdf5"))
        fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
        if ctypes.CDLL(lib).H5Pset_metadata_read_attempts(ctypes.c_int64(fapl.id), ctypes.c_uint(SWMR_READ_ATTEMPTS)) < 0:
            return None
        return fapl
    except (OSError, StopIteration, AttributeError):
        return None


def open_run(path: str | Path, *, swmr: bool = True) -> h5py.File:
    """A run file opened for reading (also one a SWMR writer has open or left open when killed).
    Raises RunFileError at once for a missing, non-HDF5, truncated or damaged file."""
    path = Path(path)
    if not path.exists():
        raise RunFileError(f"{path}: no such file")
    sb = _superblock(path)
    why = hdf5_truncation(path)
    if why:
        raise RunFileError(why)
    try:
        return h5py.File(path, "r")
    except OSError as e:
        first = (str(e).splitlines() or [""])[0][:200]
        if not swmr:
            raise RunFileError(f"{path}: not a readable HDF5 file ({first})") from None
    fapl = _swmr_fapl()
    try:
        if fapl is not None:
            return h5py.File(h5py.h5f.open(os.fsencode(path), h5py.h5f.ACC_RDONLY | h5py.h5f.ACC_SWMR_READ, fapl=fapl))
        if sb["flags"]:  # marked open by a writer: only a SWMR reader can open it (no retry limit here)
            return h5py.File(path, "r", swmr=True)
    except OSError as e:
        first = (str(e).splitlines() or [""])[0][:200]
    raise RunFileError(f"{path}: not a readable HDF5 file ({first}): it is damaged")


class H5Writer(Writer):
    """Append frames of a Simulation to an HDF5 file (see module docstring for the layout)."""

    def __init__(self, path: str | Path, sim, *, force: bool = False, append: bool = False, contacts: bool = False,
                 extras=()):
        """``contacts``: also write the contacts of every frame (/contacts). ``extras``: ``writers.FileExtra``
        objects that add groups to the file: ``create(file, sim)`` (called before SWMR mode, when no group can
        be added any more), ``reopen(file, sim)`` (on ``append``: drop what is later than the simulation's
        step) and ``write_frame(file, sim)`` (with every frame)."""
        from .frame_data import ImageTracker

        path = Path(path)
        self.extras = list(extras)
        self._xdmf_time = 0.0
        self.images = getattr(sim, "image_tracker", None) or ImageTracker(sim)
        if append and path.exists():
            self._reopen(path, sim)
            return
        if path.exists() and not force:
            raise OutputExistsError(f"output file {path} exists (use --force to overwrite)")
        if path.is_symlink():
            raise OutputExistsError(f"output file {path} is a symbolic link: warpgran writes no file through a link")
        path.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(path.parent, os.W_OK):
            raise PermissionError(f"output directory {path.parent} is not writable")
        self.path = path
        self.lastgood_path: Path | None = None
        md = sim.model
        n, dim = md.n, md.dim
        self.f = h5py.File(path, "w", libver="latest")
        f = self.f
        import warp as wp

        periodic = np.array([True, False, True][:dim])
        f.attrs.update(fixed_strings(dict(
            format=FORMAT, code_version=__version__, warp_version=wp.config.version, device=str(md.device),
            device_name=str(wp.get_device(md.device).name), scene=sim.scene.to_json(), dim=dim, dt=md.dt,
            thickness_2d=md.thickness_2d, box_length=np.where(periodic, md.box, 0.0), periodic=periodic,
            run_id=sim.run_id, scene_sha256=scene_sha256(sim.scene))))
        f.create_dataset("status", data=np.array([b"running"], dtype="S32"))
        f.create_dataset("message", data=np.array([b""], dtype="S4096"))
        g = f.create_group("grains")
        self._ds(g, "radius", data=md.radius_np, unit="m")
        self._ds(g, "fixed", data=md.fixed_np, unit="1")
        self._ds(g, "glued", data=md.fixed_np.astype(np.uint8), unit="1")
        self._ds(g, "mass", data=md.mass_np, unit="kg")
        fr = f.create_group("frames")
        fdt = np.float32 if md.features.precision == "float32" else np.float64  # mixed: positions hi+lo
        ang = (n,) if dim == 2 else (n, 3)
        self.fields = {
            "step": ((), np.int64, "1"),
            "time": ((), np.float64, "s"),
            "position": ((n, dim), fdt, "m"),
            "velocity": ((n, dim), fdt, "m/s"),
            "angular_velocity": (ang, fdt, "rad/s"),
            "contact_pressure": ((n,), fdt, "Pa"),
            "coordination": ((n,), np.int32, "1"),
            "mean_coordination": ((), np.float64, "1"),
            "image": ((n, dim), np.int32, "1"),
        }
        for name, (shape, dtype, unit) in self.fields.items():
            chunk = (1,) + shape if shape else (1024,)
            ds = fr.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dtype, chunks=chunk,
                                   fletcher32=True)
            ds.attrs["unit"] = unit
        if contacts:
            from .frame_data import ContactsOutput

            self.extras.append(ContactsOutput())
        for x in self.extras:
            x.create(f, sim)
        f.swmr_mode = True
        f.flush()
        self.frames = 0
        self.times: list[float] = []
        try:
            self._write_xdmf()
        except OSError as e:  # e.g. a full disk: the file says so, and is closed (no writer holds it)
            self._set_status("failed", f"could not write the XDMF sidecar: {e}")
            self.f = None
            f.close()
            raise

    def _reopen(self, path: Path, sim) -> None:
        """Continue a file after a restart: drop frames later than the checkpoint's step.

        A file left by a killed SWMR writer keeps its "open for writing" flag and can then only be
        opened for reading (``swmr=True``); it is then copied, frame by frame, into a fresh file."""
        self.path = path
        self.lastgood_path = None
        check_resume_target(path, run_id=sim.run_id, scene=sim.scene, step=sim.step_count)
        try:
            self.f = h5py.File(path, "r+", libver="latest")
        except OSError:
            _recover(path)
            self.f = h5py.File(path, "r+", libver="latest")
        fr = self.f["frames"]
        steps = fr["step"][()]
        keep = int(np.searchsorted(steps, sim.step_count, side="right"))
        self.fields = {name: (fr[name].shape[1:], fr[name].dtype, fr[name].attrs.get("unit")) for name in FRAME_FIELDS}
        for name in fr:
            fr[name].resize(keep, axis=0)
        self.frames = keep
        self.times = [float(t) for t in fr["time"][:keep]]
        from .frame_data import ContactsOutput

        if "contacts" in self.f and not any(isinstance(x, ContactsOutput) for x in self.extras):
            self.extras.append(ContactsOutput())
        for x in self.extras:
            x.reopen(self.f, sim)
        self.f["status"][0] = b"running"
        self.f["message"][0] = b""
        self.f.swmr_mode = True
        self.f.flush()

    @staticmethod
    def _ds(group, name, *, data, unit):
        ds = group.create_dataset(name, data=data, fletcher32=data.size > 0)
        ds.attrs["unit"] = unit
        return ds

    def _frame(self, sim, state) -> dict:
        s = state.numpy()
        p, c = sim.contact_pressure(state)
        s.update(contact_pressure=p, coordination=c)
        return s

    def write(self, sim) -> None:
        data = dict(sim.frame())
        for k in ("position", "velocity", "angular_velocity"):
            if not np.all(np.isfinite(data[k])):
                raise FloatingPointError(f"non-finite {k} at step {sim.step_count}: frame not written")
        mob = ~sim.model.fixed_np
        data.update(step=sim.step_count, time=sim.time, image=self.images.numpy(),
                    mean_coordination=float(np.mean(data["coordination"][mob])) if mob.any() else 0.0)
        fr = self.f["frames"]
        try:
            for x in self.extras:
                x.write_frame(self.f, sim)
            for name in self.fields:
                ds = fr[name]
                ds.resize(self.frames + 1, axis=0)
                ds[self.frames] = data[name]
                ds.flush()
        except BaseException:  # e.g. a full disk: leave no half-written frame behind (best effort)
            try:
                for name in self.fields:
                    if fr[name].shape[0] > self.frames:
                        fr[name].resize(self.frames, axis=0)
                        fr[name].flush()
            except Exception:  # noqa: BLE001 - the first error is the one to report
                pass
            raise
        self.frames += 1
        self.times.append(float(sim.time))
        if self.frames <= 100 or _time.perf_counter() - self._xdmf_time >= 2.0:
            self._write_xdmf()

    def _write_xdmf(self) -> None:
        fr = self.f["frames"]
        N, dim = fr["position"].shape[1:]
        xml = xdmf_text(self.path.name, times=self.times, n=N, dim=dim, prec=fr["position"].dtype.itemsize,
                        ang3=fr["angular_velocity"].ndim == 3, names=set(fr), grains=set(self.f["grains"]))
        _replace_text(self.path.with_suffix(".xdmf"), xml)
        self._xdmf_time = _time.perf_counter()

    def failure(self, sim, message: str) -> None:
        """Record the failure and, in SWMR-compatible form, nothing else: the last good state goes to a sidecar
        (written atomically; ``lastgood_path`` is set once it exists, and /message then names it)."""
        if sim.last_good is not None:
            side = self.path.with_suffix(".lastgood.h5")
            try:
                from .paths import atomic_file

                with atomic_file(side) as fh, h5py.File(fh, "w") as g:
                    g.attrs.update(format=FORMAT + "/last-good", scene=sim.scene.to_json(), step=sim.last_good_step,
                                   time=sim.last_good_step * sim.model.dt, message=message, run_id=sim.run_id)
                    for k, v in self._frame(sim, sim.last_good).items():
                        g.create_dataset(k, data=v)
                self.lastgood_path = side
                message += f"; the last good state (step {sim.last_good_step}) is in {side}"
            except OSError as e:
                message += f"; the last good state could not be written ({e})"
        self._set_status("failed", message)

    def _set_status(self, status: str, message: str | None = None) -> None:
        self.f["status"][0] = status.encode()
        self.f["status"].flush()
        if message is not None:
            self.f["message"][0] = message.encode()[:4096]
            self.f["message"].flush()

    def close(self, status: str = "complete", message: str | None = None) -> None:
        """Write the XDMF sidecar, set the status (if still "running") and its message, close the file.

        For "complete" the sidecar comes first and its OSError propagates with the file still open and
        "running" (the caller then closes it as "failed"): a file reads "complete" only once all is written."""
        if not self.f:
            return
        f = self.f
        try:
            self._write_xdmf()
        except OSError:
            if status == "complete":
                raise
        try:
            if f["status"][0] == b"running":
                self._set_status(status, message)
            f.flush()
        finally:
            self.f = None
            f.close()


def check_resume_target(path: Path, *, run_id: str, scene, step: int) -> None:
    """Refuse (RunFileError) to continue a run file that is not the checkpoint's: truncated or damaged, not a
    warpgran run file, another run's (run_id) or scene's (scene_sha256), or whose frames up to the checkpoint's
    step do not read back intact (fletcher32)."""
    again = "move it away and --resume again (a new run file is written from the checkpoint's step)"
    try:
        with open_run(path) as f:
            if text(f.attrs.get("format")) != FORMAT or "status" not in f or "grains" not in f or "frames" not in f \
                    or sorted(f["frames"]) != sorted(FRAME_FIELDS):
                raise RunFileError(f"{path} is not a warpgran run file: {again}")
            rid = text(f.attrs.get("run_id"))
            if rid is None:
                raise RunFileError(f"{path} has no run id (written by an older warpgran): it cannot be proven to "
                                   f"belong to the checkpoint; {again}")
            if rid != str(run_id) or text(f.attrs.get("scene_sha256")) != scene_sha256(scene):
                raise RunFileError(f"{path} belongs to another run (run id {rid}, the checkpoint's is {run_id}): "
                                   f"give the run's own --out, or {again}")
            if int(f.attrs.get("dim", -1)) != scene.dim or float(f.attrs.get("dt", -1.0)) != scene.dt:
                raise RunFileError(f"{path}: its dim/dt attributes do not match its scene: the file is damaged; {again}")
            for name in f["grains"]:
                f["grains"][name][()]  # read: HDF5 checks the fletcher32 checksums
            fr = f["frames"]
            steps = fr["step"][()]
            if steps.size and (np.any(np.diff(steps) <= 0) or steps[0] < 0):
                raise RunFileError(f"{path}: its frame steps are not increasing: the file is damaged; {again}")
            keep = int(np.searchsorted(steps, step, side="right"))  # the frames the run keeps
            every = scene.time.output_every
            if step > 0 and every > 0 and (keep == 0 or steps[keep - 1] < step - step % every):
                raise RunFileError(f"{path}: its frames end at step {steps[keep - 1] if keep else 'none'}, before "
                                   f"step {step - step % every} of the checkpoint's run (an older copy?): {again}")
            for i in range(keep):
                for name in fr:
                    fr[name][i]
    except RunFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as e:
        first = (str(e).splitlines() or [type(e).__name__])[0][:200]
        raise RunFileError(f"{path} cannot be read back ({first}): the file is damaged; {again}") from None


def _recover(path: Path) -> None:
    """Rewrite a run file whose writer was killed (readable with swmr=True only) as a closed file, atomically
    (fletcher32 checksums verified on the way: a corrupt frame raises OSError instead of being copied)."""
    from .paths import atomic_file

    def copy(src: h5py.Group, dst: h5py.Group) -> None:  # groups at any depth (e.g. /profiles/<field>/...)
        dst.attrs.update(dict(src.attrs))
        for name in src:
            obj = src[name]
            if isinstance(obj, h5py.Group):
                copy(obj, dst.create_group(name))
            else:
                ds = dst.create_dataset(name, data=obj[()], maxshape=obj.maxshape, chunks=obj.chunks,
                                        fletcher32=obj.fletcher32)
                ds.attrs.update(dict(obj.attrs))

    with (open_run(path) as src, atomic_file(path) as fh,
          h5py.File(fh, "w", libver="latest") as dst):
        copy(src, dst)


def read_frames(path: str | Path) -> dict:
    """All frames of a run file as numpy arrays, plus 'radius', 'fixed' and the scene dict."""
    with open_run(path) as f:
        out = {k: f["frames"][k][()] for k in f["frames"]}
        out["radius"] = f["grains/radius"][()]
        out["fixed"] = f["grains/fixed"][()]
        out["scene"] = json.loads(f.attrs["scene"])
        out["status"] = f["status"][0].decode()
        out["message"] = f["message"][0].decode()
        return out


def _replace_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`warpgran.paths.atomic_file`: a fresh temporary file with a
    random name, renamed over it; a link planted at a temporary name is never followed)."""
    from .paths import atomic_file

    with atomic_file(path) as fh:
        fh.write(text.encode())


def xdmf_text(name: str, *, times, n: int, dim: int, prec: int, ang3: bool, names=(), grains=()) -> str:
    """XDMF 3 of a run file named ``name`` (in the same directory) with ``len(times)`` frames of ``n``
    grains: one Polyvertex grid per frame with radius, glued flag, velocity, contact pressure,
    coordination, periodic image counts and (2D) the spin, as far as the file has them (``names``: the
    datasets of /frames, ``grains``: of /grains)."""
    T, N = len(times), n

    def slab(ds, t, cols, number="Float", precision=prec):
        shape = f"1 {N} {cols}" if cols else f"1 {N}"
        start, stride, count = (f"{t} 0 0", "1 1 1", f"1 {N} {cols}") if cols else (f"{t} 0", "1 1", f"1 {N}")
        rank = 3 if cols else 2
        dims = f"{T} {N} {cols}" if cols else f"{T} {N}"
        return (f'<DataItem ItemType="HyperSlab" Dimensions="{shape}">'
                f'<DataItem Dimensions="3 {rank}" Format="XML">{start} {stride} {count}</DataItem>'
                f'<DataItem Dimensions="{dims}" NumberType="{number}" Precision="{precision}" Format="HDF">'
                f'{name}:/frames/{ds}</DataItem></DataItem>')

    names, grains = set(names), set(grains)
    static = (f'<Attribute Name="radius" Center="Node"><DataItem Dimensions="{N}" NumberType="Float" Precision="8" '
              f'Format="HDF">{name}:/grains/radius</DataItem></Attribute>')
    if "glued" in grains:
        static += (f'<Attribute Name="glued" Center="Node"><DataItem Dimensions="{N}" NumberType="UChar" '
                   f'Precision="1" Format="HDF">{name}:/grains/glued</DataItem></Attribute>')
    grids = []
    geom = "XY" if dim == 2 else "XYZ"
    for t in range(T):
        grids.append(
            f'<Grid Name="frame{t}" GridType="Uniform"><Time Value="{times[t]:.9g}"/>'
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{N}"/>'
            f'<Geometry GeometryType="{geom}">{slab("position", t, dim)}</Geometry>' + static
            + f'<Attribute Name="velocity" AttributeType="Vector" Center="Node">{slab("velocity", t, dim)}</Attribute>'
            f'<Attribute Name="contact_pressure" Center="Node">{slab("contact_pressure", t, 0)}</Attribute>'
            + (f'<Attribute Name="coordination" Center="Node">{slab("coordination", t, 0, "Int", 4)}</Attribute>'
               if "coordination" in names else "")
            + (f'<Attribute Name="image" AttributeType="Vector" Center="Node">{slab("image", t, dim, "Int", 4)}'
               '</Attribute>' if "image" in names else "")
            + (f'<Attribute Name="angular_velocity" Center="Node">{slab("angular_velocity", t, 0)}</Attribute>'
               if not ang3 else "")
            + "</Grid>")
    return ('<?xml version="1.0" ?>\n<Xdmf Version="3.0"><Domain><Grid Name="grains" GridType="Collection" '
            'CollectionType="Temporal">' + "".join(grids) + "</Grid></Domain></Xdmf>\n")


def write_xdmf(path: str | Path) -> Path:
    """The XDMF sidecar (``<run>.xdmf``, :func:`xdmf_text`) of a run file, so that ParaView opens its grains
    directly (File > Open, "XDMF Reader"). The run writer keeps it up to date itself; this is for files
    made otherwise (e.g. recovered)."""
    path = Path(path)
    with open_run(path) as f:
        fr = f["frames"]
        T, N, dim = fr["position"].shape
        xml = xdmf_text(path.name, times=fr["time"][()], n=N, dim=dim, prec=fr["position"].dtype.itemsize,
                        ang3=fr["angular_velocity"].ndim == 3, names=set(fr), grains=set(f["grains"]))
    out = path.with_suffix(".xdmf")
    _replace_text(out, xml)
    return out
