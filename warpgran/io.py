"""HDF5 run files.

Layout (format ``warpgran-run/1``; every dataset carries a ``unit`` attribute)::

    /                      attrs: format, code_version, warp_version, device (e.g. "cpu", "cuda:0"),
                                  device_name, scene (resolved scene, JSON), dim, dt [s], thickness_2d [m],
                                  box_length (dim,) [m] (the periodic lengths; 0 along the open y axis),
                                  periodic (dim,) bool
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
    /last_good/...         on a failed run: the last state that passed the checks (same fields, no T axis)

Frames are appended and flushed one by one in SWMR mode, so a reader
(``h5py.File(path, "r", swmr=True)``) sees every complete frame while the run
goes on, and a killed run leaves a file holding every frame flushed before.
A frame with a non-finite value is never written: the run stops first.

XDMF sidecar (``run.xdmf``, for ParaView's XDMF reader): written when the file is created and
rewritten atomically (a temporary file renamed over it) after frames are appended (after each of the
first 100, then at most every 2 s of wall time) and at close, so that it always lists only frames
that are in the file, also after a kill. A reader that does not open SWMR files (ParaView) needs the
writer closed; a file left by a killed writer opens with ``h5py.File(path, "r", swmr=True)``, or after
``h5clear -s run.h5`` (HDF5's tools) for every reader.
"""

from __future__ import annotations

import json
import os
import time as _time
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .writers import Writer

FORMAT = "warpgran-run/1"


class OutputExistsError(FileExistsError):
    pass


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
        path.parent.mkdir(parents=True, exist_ok=True)
        if not os.access(path.parent, os.W_OK):
            raise PermissionError(f"output directory {path.parent} is not writable")
        self.path = path
        md = sim.model
        n, dim = md.n, md.dim
        self.f = h5py.File(path, "w", libver="latest")
        f = self.f
        import warp as wp

        periodic = np.array([True, False, True][:dim])
        f.attrs.update(format=FORMAT, code_version=__version__, warp_version=wp.config.version,
                       device=str(md.device), device_name=str(wp.get_device(md.device).name),
                       scene=sim.scene.to_json(), dim=dim, dt=md.dt, thickness_2d=md.thickness_2d,
                       box_length=np.where(periodic, md.box, 0.0), periodic=periodic)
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
            ds = fr.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dtype, chunks=chunk)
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
        self._write_xdmf()

    def _reopen(self, path: Path, sim) -> None:
        """Continue a file after a restart: drop frames later than the checkpoint's step.

        A file left by a killed SWMR writer keeps its "open for writing" flag and can then only be
        opened for reading (``swmr=True``); it is then copied, frame by frame, into a fresh file."""
        self.path = path
        try:
            self.f = h5py.File(path, "r+", libver="latest")
        except OSError:
            _recover(path)
            self.f = h5py.File(path, "r+", libver="latest")
        fr = self.f["frames"]
        steps = fr["step"][()]
        keep = int(np.searchsorted(steps, sim.step_count, side="right"))
        self.fields = {name: (fr[name].shape[1:], fr[name].dtype, fr[name].attrs["unit"]) for name in fr}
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
        self.f.swmr_mode = True
        self.f.flush()

    @staticmethod
    def _ds(group, name, *, data, unit):
        ds = group.create_dataset(name, data=data)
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
        for x in self.extras:
            x.write_frame(self.f, sim)
        for name in self.fields:
            ds = fr[name]
            ds.resize(self.frames + 1, axis=0)
            ds[self.frames] = data[name]
            ds.flush()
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
        """Record the failure and, in SWMR-compatible form, nothing else: the last good state goes to a sidecar."""
        self._set_status("failed", message)
        if sim.last_good is not None:
            side = self.path.with_suffix(".lastgood.h5")
            with h5py.File(side, "w") as g:
                g.attrs.update(format=FORMAT + "/last-good", scene=sim.scene.to_json(), step=sim.last_good_step,
                               time=sim.last_good_step * sim.model.dt, message=message)
                for k, v in self._frame(sim, sim.last_good).items():
                    g.create_dataset(k, data=v)

    def _set_status(self, status: str, message: str | None = None) -> None:
        self.f["status"][0] = status.encode()
        self.f["status"].flush()
        if message is not None:
            self.f["message"][0] = message.encode()[:4096]
            self.f["message"].flush()

    def close(self, status: str = "complete") -> None:
        if self.f:
            if self.f["status"][0] == b"running":
                self._set_status(status)
            self.f.flush()
            self._write_xdmf()
            self.f.close()
            self.f = None


def _recover(path: Path) -> None:
    """Rewrite a run file whose writer was killed (readable with swmr=True only) as a closed file."""
    tmp = path.with_name(path.name + ".recover")
    with h5py.File(path, "r", swmr=True) as src, h5py.File(tmp, "w", libver="latest") as dst:
        for k, v in src.attrs.items():
            dst.attrs[k] = v
        for name in src:
            obj = src[name]
            if isinstance(obj, h5py.Group):
                g = dst.create_group(name)
                g.attrs.update(dict(obj.attrs))
                for k in obj:
                    ds = obj[k]
                    maxshape = ds.maxshape
                    g.create_dataset(k, data=ds[()], maxshape=maxshape, chunks=ds.chunks)
                    g[k].attrs.update(dict(ds.attrs))
            else:
                dst.create_dataset(name, data=obj[()])
    os.replace(tmp, path)


def read_frames(path: str | Path) -> dict:
    """All frames of a run file as numpy arrays, plus 'radius', 'fixed' and the scene dict."""
    with h5py.File(path, "r", swmr=True) as f:
        out = {k: f["frames"][k][()] for k in f["frames"]}
        out["radius"] = f["grains/radius"][()]
        out["fixed"] = f["grains/fixed"][()]
        out["scene"] = json.loads(f.attrs["scene"])
        out["status"] = f["status"][0].decode()
        out["message"] = f["message"][0].decode()
        return out


def _replace_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (a temporary file renamed over it)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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
    with h5py.File(path, "r", swmr=True) as f:
        fr = f["frames"]
        T, N, dim = fr["position"].shape
        xml = xdmf_text(path.name, times=fr["time"][()], n=N, dim=dim, prec=fr["position"].dtype.itemsize,
                        ang3=fr["angular_velocity"].ndim == 3, names=set(fr), grains=set(f["grains"]))
    out = path.with_suffix(".xdmf")
    _replace_text(out, xml)
    return out
