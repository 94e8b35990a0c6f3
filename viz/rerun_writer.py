"""Rerun recordings of warpgran runs (rerun-sdk 0.41), written while the run goes.

:class:`RerunWriter` is a Simulation writer (``sim.writers.append(w)``: ``write(sim)`` at output
steps, ``failure(sim, msg)``, ``close(status)``).  It records headlessly to an ``.rrd`` file
through a file sink (no viewer, no display, no GPU) and flushes after every logged frame, so the
file can be read while it grows and holds every flushed frame if the process is killed (then
without the footer: readers fall back to a scan).  ``close`` writes the footer.  State is read
back from the device only on the frames that are logged (``every``).

Entities (2D; 3D uses the 3D archetypes and y-up view coordinates)::

    /grains/mobile        Points2D   mobile grains: positions (temporal), colors (temporal: contact
                                     stress), radii (static: the true radii [m])
    /grains/base          Points2D   glued base grains (static; a distinct blue)
    /grains/velocity      Arrows2D   per-grain velocity, length = v * grain_arrow_scale (all grains up
                                     to max_arrows, else a fixed random subset)
    /overlay/dem          Arrows2D   DEM velocity profile (bins of one d), drawn from x = 0
    /overlay/theory       LineStrips2D  Eq. (11) envelope (red, the curve of Fig. 1), same scale
    /profile/dem          LineStrips2D  v(depth): x = v [m/s], y = depth [m] below the surface
    /profile/theory       LineStrips2D  the same from Eq. (11)
    /series/energy/kinetic   Scalars  kinetic energy of the mobile grains [J]
    /series/slope            Scalars  slope theta [deg]
    /series/stress/N, /series/stress/tau   Scalars  depth-averaged N, tau [Pa]   (with profiles)
    /series/friction/mu, /series/inertial_number/I  Scalars  (with profiles)
    /log                  TextLog    start, failure, end status

3D slice (``slice_half_width`` w [m], ``slice_z`` z0 [m], default the middle of the width): only the grains
whose centre lies in the slab |z - z0| < w (minimum image across the periodic width) are logged, as Fig. 1
shows a 2D layer::

    /grains/mobile        Points3D   the mobile grains in the slab: positions, colors (contact stress) and
                                     radii, all temporal (the set changes as grains cross the slab faces)
    /grains/base          Points3D   glued grains in the slab (static)
    /grains/velocity      Arrows3D   velocities of the grains in the slab
    /slice/mobile, /slice/base  Points2D  the same grains seen along z, (x, -y) as in 2D: Fig. 1's picture
    /slice/overlay/dem, /slice/overlay/theory  the profile arrows and the Eq. (11) curve in that view

Timelines: ``time`` (duration, simulation time [s]) and ``step`` (sequence).  Recording
properties (``/__properties/warpgran``): ``scene`` (JSON), ``code_version``, ``dim``, ``n_grains``,
``dt``, ``stress_scale`` [Pa], ``velocity_scale`` [m/s], ``arrow_scale`` and ``grain_arrow_scale``
[s], ``h`` [m], ``y_base`` [m], ``y_flip``, ``slice_z`` and ``slice_half_width`` [m] (3D slice), and
``status`` at the end.  A default blueprint (grains on top, the profile and time series below)
is stored in the file (3D with a slice: the 3D view and the slice's 2D view side by side).

Conventions
-----------
* y flip: Rerun's 2D views draw +y downward, so grain-view positions are logged as (x, -y): the
  base is at the bottom and the free surface on top.  Velocities are flipped alike.  In the
  ``/profile`` view the vertical coordinate is the depth below the surface, which Rerun draws
  downward as it should: no flip there.  3D: positions as they are, view coordinates y up.
* Colour scale (fixed over the run): grains are shaded linearly from light sand (p = 0) to near
  black (p >= stress_scale) by their contact stress p [Pa] (``sim.contact_pressure``), as in
  Fig. 1 (dark = most stressed).  Default stress_scale = rho g h, the weight of the layer per unit
  area (a little above the lithostatic s rho g cos(theta) h at the base), h = packing.height * d.
* Layer: y_base = mean top of the glued grains (mean y + mean r), h = mobile grain area (volume)
  / (box length (x width) x packing.fraction), the free surface at y_base + h.  Depth = y_base +
  h - y.
* Arrows (fixed scales over the run): length [m] = v [m/s] * scale [s].  The velocity scale
  v_ref is the steady (Bagnold) surface velocity of the theory when one is given and accelerates,
  else sqrt(g h).  Profile arrows and the Eq. (11) envelope: arrow_scale = 0.4 L / v_ref (v_ref
  spans 40 % of the box length L); per-grain arrows: grain_arrow_scale = 2 d / v_ref.
* Theory (optional): ``theory=`` an object with ``velocity(depth, t)`` (e.g. a
  :class:`warpgran.viz.figures.PhasedTheory` or a :class:`warpgran.theory.Solution`, plus ``theory_t0``
  [s] its t = 0), or ``theta_r`` [deg] and ``beta`` to build a PhasedTheory from the scene's
  slope schedule (from rest at t = 0; s = packing.fraction unless given, h as above).
* Profiles (optional): ``profiles=`` a :class:`warpgran.measure.SlabProfiler` (its
  ``profile(state)`` is called at each logged frame, on the device), or a callable
  ``profiles(sim)`` returning a mapping or an object with ``depth`` (B,) [m below the free
  surface] and any of ``velocity``, ``normal_stress``, ``shear_stress``, ``friction``,
  ``inertial_number`` (B,), ``surface`` [m] (then the profile arrows hang from it).  Without
  it the writer bins the grain velocities itself (velocity only).  Depth averages are over
  0.1 h <= y <= 0.9 h.

Reading back: :func:`read_rrd` (``rerun.chunk.RrdReader``; works on a growing or cut-short file).
Pictures: :func:`render_png` drives the ``rerun`` viewer binary headlessly; on a machine without
a GPU it renders with Mesa's lavapipe Vulkan driver (Debian package ``mesa-vulkan-drivers``;
:func:`render_env` points ``VK_ICD_FILENAMES`` at it).  :func:`rrd_from_run` makes the same
recording after the fact from an HDF5 run file (with its ``/profiles`` series).

Overhead: ``python -m warpgran.viz.rerun_writer bench [--scene S] [--steps N] [--every 10,50,500]
[--device cpu]`` times a run with and without the writer (:func:`benchmark`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import tempfile
import time
import uuid
import warnings
from pathlib import Path

import numpy as np

from warpgran.writers import Writer

from .figures import CORE, PhasedTheory, VizError, scene_dict

__all__ = ["RerunWriter", "rrd_from_run", "read_rrd", "render_png", "render_env", "rerun_binary",
           "screenshot_blueprint", "RendererUnavailable", "RenderFailed", "stress_colors", "require_rerun", "benchmark",
           "ENTITIES", "SLICE_ENTITIES"]

APP_ID = "warpgran"
LIGHT = np.array([224, 200, 152], dtype=np.float64)  # p = 0: light sand
DARK = np.array([22, 20, 28], dtype=np.float64)  # p >= stress_scale: near black
BASE_COLOR = np.array([60, 110, 190, 255], dtype=np.uint8)
ARROW_COLOR = np.array([40, 90, 160, 255], dtype=np.uint8)
DEM_COLOR = np.array([0, 0, 0, 255], dtype=np.uint8)
THEORY_COLOR = np.array([220, 30, 30, 255], dtype=np.uint8)
BACKGROUND = [255, 255, 255, 255]
ENTITIES = ("/grains/mobile", "/grains/base", "/grains/velocity", "/overlay/dem", "/overlay/theory",
            "/profile/dem", "/profile/theory", "/series/energy/kinetic", "/series/slope",
            "/series/stress/N", "/series/stress/tau", "/series/friction/mu", "/series/inertial_number/I",
            "/log")
SLICE_ENTITIES = ("/slice/mobile", "/slice/base", "/slice/overlay/dem", "/slice/overlay/theory")  # 3D slice


def require_rerun():
    """Import rerun (0.41.x), or raise VizError saying how to install it."""
    try:
        import rerun as rr
    except ImportError:
        raise VizError("rerun-sdk is not installed: pip install 'rerun-sdk>=0.41,<0.42' "
                       "(the warpgran 'viz' extra)") from None
    if not rr.__version__.startswith("0.41."):
        warnings.warn(f"rerun-sdk {rr.__version__}: viz is written for 0.41.x", RuntimeWarning, stacklevel=2)
    return rr


def stress_colors(p, stress_scale: float) -> np.ndarray:
    """RGBA uint8 (N, 4): linear from light sand at p = 0 to near black at p >= stress_scale [Pa]."""
    f = np.clip(np.nan_to_num(np.asarray(p, dtype=np.float64), nan=0.0) / float(stress_scale), 0.0, 1.0)
    rgb = LIGHT[None, :] * (1.0 - f[:, None]) + DARK[None, :] * f[:, None]
    out = np.empty((f.size, 4), dtype=np.uint8)
    out[:, :3] = np.rint(rgb).astype(np.uint8)
    out[:, 3] = 255
    return out


def _code_version() -> str:
    try:
        from warpgran import __version__ as v
    except Exception:  # pragma: no cover
        v = "unknown"
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).resolve().parent,
                             capture_output=True, text=True, timeout=5)
        if rev.returncode == 0 and rev.stdout.strip():
            v += "+g" + rev.stdout.strip()
    except Exception:
        pass
    return v


def _blueprint(rr, dim: int, name: str, slice_label: str | None = None):
    import rerun.blueprint as rrb

    if dim == 2:
        grains = rrb.Spatial2DView(origin="/", contents=["/grains/**", "/overlay/**"],
                                   name=f"{name}: grains shaded by contact stress (y flipped: surface on top)",
                                   background=BACKGROUND)
    else:
        grains = rrb.Spatial3DView(origin="/", contents=["/grains/**", "/overlay/**"],
                                   name=f"{name}: grains shaded by contact stress", background=BACKGROUND)
        if slice_label:
            grains = rrb.Horizontal(grains, rrb.Spatial2DView(
                origin="/slice", name=f"{name}: slice {slice_label} seen along z, shaded by contact stress "
                                      "(y flipped: surface on top)", background=BACKGROUND))
    profile = rrb.Spatial2DView(origin="/profile", name="v(depth) [m/s, m]: DEM black, Eq. (11) red",
                                background=BACKGROUND)
    series = rrb.Tabs(
        rrb.TimeSeriesView(origin="/series/energy", name="kinetic energy [J]"),
        rrb.TimeSeriesView(origin="/series/stress", name="depth-averaged N, tau [Pa]"),
        rrb.TimeSeriesView(origin="/series/friction", name="depth-averaged mu [-]"),
        rrb.TimeSeriesView(origin="/series/slope", name="slope [deg]"),
    )
    return rrb.Blueprint(
        rrb.Vertical(grains, rrb.Horizontal(profile, series, column_shares=[1, 2]), row_shares=[3, 2]),
        rrb.TimePanel(timeline="time", state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


class _Recorder:
    """Logging of arrays (host side); shared by RerunWriter and rrd_from_run."""

    def __init__(self, path, *, dim, radius, fixed, positions0, box, scene, code_version, force=False,
                 stress_scale=None, arrow_scale=None, theory=None, theory_t0=0.0, theta_r=None, beta=None,
                 s=None, h=None, max_arrows=20000, seed=0, extra_props=None, recording_id=None,
                 grain_arrow_scale=None, blueprint=None, slice_half_width=None, slice_z=None):
        rr = require_rerun()
        self.rr = rr
        path = Path(path)
        if path.exists() and not force:
            raise VizError(f"output file {path} exists (use --force to overwrite)")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.dim = int(dim)
        sc = scene_dict(scene)
        self.scene = sc
        radius = np.asarray(radius, dtype=np.float64)
        fixed = np.asarray(fixed, dtype=bool)
        self.mob = ~fixed
        self.fixed = fixed
        self.radius = radius
        self.box = np.asarray(box, dtype=np.float64)
        d = float(sc.get("grains", {}).get("diameter", 2 * float(np.mean(radius)) if radius.size else 1.0))
        self.d = d
        rho = float(sc.get("grains", {}).get("density", 2500.0))
        g = float(sc.get("gravity", {}).get("g", 9.81))
        frac = float(sc.get("packing", {}).get("fraction", 0.8))
        x0 = np.asarray(positions0, dtype=np.float64)
        rb = radius[fixed]
        self.y_base = float(np.mean(x0[fixed, 1]) + np.mean(rb)) if fixed.any() else 0.0
        rm = radius[self.mob]
        if h is None:
            if self.dim == 2:
                h = float(np.sum(math.pi * rm ** 2)) / (self.box[0] * frac)
            else:
                h = float(np.sum(4.0 / 3.0 * math.pi * rm ** 3)) / (self.box[0] * self.box[2] * frac)
            h = h if h > 0 else d
        self.h = float(h)
        hs = float(sc.get("packing", {}).get("height", 0.0)) * d or self.h
        self.stress_scale = float(stress_scale) if stress_scale else rho * g * hs
        if theory is None and theta_r is not None and beta is not None:
            theory = PhasedTheory(sc, theta_r=theta_r, beta=beta, h=self.h, s=frac if s is None else s,
                                  d=d, rho=rho, g=g)
            theory_t0 = 0.0
        self.theory, self.theory_t0 = theory, float(theory_t0)
        self.v_ref = _velocity_scale(theory, g, self.h)
        self.arrow_scale = float(arrow_scale) if arrow_scale else 0.4 * float(self.box[0]) / self.v_ref
        self.grain_arrow_scale = (float(grain_arrow_scale) if grain_arrow_scale else 2.0 * d / self.v_ref)
        n_mob = int(self.mob.sum())
        self.max_arrows = int(max_arrows)
        if n_mob > max_arrows:
            rng = np.random.default_rng(seed)
            self.arrow_idx = np.sort(rng.choice(n_mob, size=max_arrows, replace=False))
        else:
            self.arrow_idx = None
        self.nbins = max(2, int(round(self.h / d)))
        self.slice = None  # (z0, w) [m]: 3D slab |z - z0| < w
        if slice_half_width is not None:
            if self.dim != 3:
                raise VizError("slice_half_width: a slice |z - z0| < w is for 3D runs (scene.dim = 3)")
            if not float(slice_half_width) > 0:
                raise VizError(f"slice_half_width = {slice_half_width}: a half width w > 0 [m]")
            z0 = 0.5 * float(self.box[2]) if slice_z is None else float(slice_z)
            self.slice = (z0, float(slice_half_width))
        elif slice_z is not None:
            raise VizError("slice_z needs slice_half_width (the slab |z - slice_z| < slice_half_width)")

        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id or str(uuid.uuid4()))
        name = str(sc.get("scene", {}).get("name", "warpgran"))
        label = None if self.slice is None else f"|z - {self.slice[0]:.3g}| < {self.slice[1]:.3g} m"
        self.rec.save(str(path), default_blueprint=blueprint or _blueprint(rr, self.dim, name, label))
        self.rec.send_recording_name(name)
        props = dict(scene=json_dumps(sc), code_version=code_version, dim=self.dim, n_grains=int(radius.size),
                     n_fixed=int(fixed.sum()), stress_scale=self.stress_scale, arrow_scale=self.arrow_scale,
                     grain_arrow_scale=self.grain_arrow_scale, velocity_scale=self.v_ref,
                     h=self.h, y_base=self.y_base, y_flip="2D grain view logs (x, -y): free surface on top",
                     stress_colors="linear light sand (p=0) to near black (p >= stress_scale) [Pa]",
                     status="running")
        if self.slice is not None:
            props.update(slice_z=self.slice[0], slice_half_width=self.slice[1])
        props.update(extra_props or {})
        self.props = props
        self.rec.send_property("warpgran", rr.AnyValues(**props))
        if self.dim == 3:
            self.rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Y_UP, static=True)
        P = rr.Points2D if self.dim == 2 else rr.Points3D
        self._P = P
        if self.slice is None:
            self.rec.log("/grains/mobile", P.from_fields(radii=rm.astype(np.float32)), static=True)
        base = fixed.copy()
        if self.slice is not None and fixed.any():
            base[fixed] = self.in_slice(x0[fixed])
        if base.any():
            nb, xb, rbs = int(base.sum()), x0[base], radius[base].astype(np.float32)
            self.rec.log("/grains/base", P(self._disp(xb), radii=rbs, colors=np.tile(BASE_COLOR, (nb, 1))),
                         static=True)
            if self.slice is not None:
                self.rec.log("/slice/base", rr.Points2D(self._flat(xb), radii=rbs,
                                                        colors=np.tile(BASE_COLOR, (nb, 1))), static=True)
        self.rec.log("/log", rr.TextLog(f"recording {name}: {radius.size} grains ({int(fixed.sum())} glued), "
                                        f"dim {self.dim}", level="INFO"), static=False)
        self.rec.flush()
        self.frames = 0
        self.last_step = None
        self.closed = False

    # --- coordinates -------------------------------------------------------------------------
    def _disp(self, x):
        """Positions for display: 2D (x, -y) (see the y flip in the module doc)."""
        x = np.asarray(x, dtype=np.float32)
        if self.dim == 2:
            return np.column_stack([x[:, 0], -x[:, 1]])
        return x

    def _flat(self, x):
        """(x, -y) of 2D or 3D points: the grain view of 2D, the slice view of 3D."""
        x = np.asarray(x, dtype=np.float32)
        return np.column_stack([x[:, 0], -x[:, 1]])

    def in_slice(self, x) -> np.ndarray:
        """Bool per point: centre in the slab |z - z0| < w (minimum image across the periodic width)."""
        z0, w = self.slice
        W = float(self.box[2])
        dz = np.asarray(x, dtype=np.float64)[:, 2] - z0
        dz -= W * np.round(dz / W)
        return np.abs(dz) < w

    def _disp_v(self, v):
        v = np.asarray(v, dtype=np.float32)
        if self.dim == 2:
            return np.column_stack([v[:, 0], -v[:, 1]])
        return v

    def _pt(self, xs, ys):
        """Points in the grain view at x, height y (2D flipped; 3D at z = 0)."""
        xs, ys = np.asarray(xs, dtype=np.float32), np.asarray(ys, dtype=np.float32)
        if self.dim == 2:
            return np.column_stack([xs, -ys])
        return np.column_stack([xs, ys, np.zeros_like(xs)])

    def _order(self, z: float) -> dict:
        """draw_order (2D archetypes only): grains < arrows < profile arrows < the Eq. (11) curve."""
        return {"draw_order": np.float32(z)} if self.dim == 2 else {}

    def _bin_profile(self, pos, vel):
        """Mean v_x of mobile grains in bins of height (one d) over the layer: (depth, v)."""
        y = pos[self.mob, 1]
        edges = self.y_base + np.linspace(0.0, self.h, self.nbins + 1)
        idx = np.digitize(y, edges) - 1
        ok = (idx >= 0) & (idx < self.nbins)
        cnt = np.bincount(idx[ok], minlength=self.nbins)
        sv = np.bincount(idx[ok], weights=vel[self.mob, 0][ok], minlength=self.nbins)
        with np.errstate(invalid="ignore", divide="ignore"):
            v = sv / cnt
        centres = 0.5 * (edges[1:] + edges[:-1])
        depth = self.y_base + self.h - centres
        keep = cnt > 0
        return depth[keep][::-1], v[keep][::-1]

    # --- logging -----------------------------------------------------------------------------
    def set_time(self, step: int, time: float):
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("time", duration=float(time))

    def frame(self, step, time, pos, vel, pressure, *, ke=None, slope=None, profile=None):
        """Log one frame: arrays for all grains (positions [m], velocities [m/s], pressure [Pa])."""
        rr, rec = self.rr, self.rec
        self.set_time(step, time)
        mob = self.mob
        pos = np.asarray(pos)
        vel = np.asarray(vel)
        if self.slice is not None:
            mob = mob.copy()
            mob[mob] = self.in_slice(pos[mob])
        xm = self._disp(pos[mob])
        colors = stress_colors(np.asarray(pressure)[mob], self.stress_scale)
        if self.slice is None:
            rec.log("/grains/mobile", self._P.from_fields(positions=xm, colors=colors))
            sel = slice(None) if self.arrow_idx is None else self.arrow_idx
        else:
            radii = self.radius[mob].astype(np.float32)
            rec.log("/grains/mobile", self._P(xm, colors=colors, radii=radii))
            rec.log("/slice/mobile", rr.Points2D(self._flat(pos[mob]), colors=colors, radii=radii))
            sel = slice(0, self.max_arrows)
        vm = self._disp_v(vel[mob]) * self.grain_arrow_scale
        A = rr.Arrows2D if self.dim == 2 else rr.Arrows3D
        rec.log("/grains/velocity", A(origins=xm[sel], vectors=vm[sel], colors=ARROW_COLOR,
                                      radii=np.float32(0.04 * self.d), **self._order(40.0)))
        if ke is not None:
            rec.log("/series/energy/kinetic", rr.Scalars(float(ke)))
        if slope is not None:
            rec.log("/series/slope", rr.Scalars(float(slope)))
        if profile is None:
            depth, v = self._bin_profile(pos, vel)
            profile = {"depth": depth, "velocity": v}
        self.profile(profile, time)
        self.frames += 1
        self.last_step = int(step)
        rec.flush()

    def profile(self, prof: dict, time: float):
        """Log a profile (depth [m] below the surface, fields (B,)) at the current time."""
        rr, rec = self.rr, self.rec
        depth = np.asarray(prof["depth"], dtype=np.float64)
        L = rr.LineStrips2D if self.dim == 2 else rr.LineStrips3D
        A = rr.Arrows2D if self.dim == 2 else rr.Arrows3D
        v = prof.get("velocity")
        if v is not None:
            v = np.asarray(v, dtype=np.float64)
            ok = np.isfinite(v) & np.isfinite(depth)
            if ok.sum() >= 1:
                top = float(prof["surface"]) if prof.get("surface") is not None else self.y_base + self.h
                yy = top - depth[ok]
                org = self._pt(np.zeros(int(ok.sum())), yy)
                vec = np.zeros_like(org)
                vec[:, 0] = v[ok] * self.arrow_scale
                rec.log("/overlay/dem", A(origins=org, vectors=vec, colors=DEM_COLOR,
                                          radii=np.float32(0.04 * self.d), **self._order(90.0)))
                if self.slice is not None:
                    rec.log("/slice/overlay/dem", rr.Arrows2D(origins=org[:, :2] * [1.0, -1.0], vectors=vec[:, :2],
                                                              colors=DEM_COLOR, radii=np.float32(0.04 * self.d),
                                                              draw_order=np.float32(90.0)))
                rec.log("/profile/dem", rr.LineStrips2D([np.column_stack([v[ok], depth[ok]]).astype(np.float32)],
                                                        colors=DEM_COLOR, radii=np.float32(-1.5)))
        if self.theory is not None and time >= self.theory_t0:
            yt = np.linspace(0.0, self.h, 64)
            vt = np.asarray(self.theory.velocity(yt, time - self.theory_t0), dtype=np.float64)
            rec.log("/overlay/theory", L([self._pt(vt * self.arrow_scale, self.y_base + self.h - yt)],
                                         colors=THEORY_COLOR, radii=np.float32(-2.0), **self._order(100.0)))
            if self.slice is not None:
                strip = np.column_stack([vt * self.arrow_scale, -(self.y_base + self.h - yt)]).astype(np.float32)
                rec.log("/slice/overlay/theory", rr.LineStrips2D([strip], colors=THEORY_COLOR, radii=np.float32(-2.0),
                                                                 draw_order=np.float32(100.0)))
            rec.log("/profile/theory", rr.LineStrips2D([np.column_stack([vt, yt]).astype(np.float32)],
                                                       colors=THEORY_COLOR, radii=np.float32(-2.0)))
        m = (depth >= CORE[0] * self.h) & (depth <= CORE[1] * self.h)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for key, ent in (("normal_stress", "/series/stress/N"), ("shear_stress", "/series/stress/tau"),
                             ("friction", "/series/friction/mu"), ("inertial_number", "/series/inertial_number/I")):
                if key in prof and prof[key] is not None and m.any():
                    val = float(np.nanmean(np.asarray(prof[key], dtype=np.float64)[m]))
                    if math.isfinite(val):
                        rec.log(ent, rr.Scalars(val))

    def text(self, msg: str, level: str = "INFO"):
        self.rec.log("/log", self.rr.TextLog(msg, level=level))
        self.rec.flush()

    def close(self, status: str = "complete"):
        if self.closed:
            return
        self.closed = True
        self.props["status"] = status
        self.rec.send_property("warpgran", self.rr.AnyValues(**self.props))
        self.rec.log("/log", self.rr.TextLog(f"run {status} after {self.frames} logged frames",
                                             level="INFO" if status == "complete" else "WARN"))
        self.rec.flush()
        self.rec.disconnect()  # finishes the file (footer)


_PROFILE_KEYS = ("depth", "velocity", "normal_stress", "shear_stress", "friction", "inertial_number",
                 "solid_fraction", "surface")


def _profile_dict(source, sim):
    """The ``profiles`` option evaluated for sim: a callable(sim) returning a mapping or an object
    with those attributes (e.g. a :class:`warpgran.measure.Profile`), or an object with
    ``profile(state)`` (a :class:`warpgran.measure.SlabProfiler`)."""
    if source is None:
        return None
    p = source.profile(sim.state) if hasattr(source, "profile") and not callable(source) else source(sim)
    if p is None or isinstance(p, dict):
        return p
    return {k: getattr(p, k) for k in _PROFILE_KEYS if hasattr(p, k)}


def _velocity_scale(theory, g: float, h: float) -> float:
    """v_ref [m/s]: the Bagnold surface velocity of the theory's first (accelerating) phase, else
    sqrt(g h)."""
    params = getattr(theory, "params", None)
    if isinstance(params, (list, tuple)):
        params = params[0] if params else None
    if params is not None and getattr(params, "accelerating", False):
        from warpgran.theory import steady_velocity

        v = float(steady_velocity(params, np.array([0.0]))[0])
        if v > 0 and math.isfinite(v):
            return v
    return math.sqrt(g * h) if g > 0 and h > 0 else 1.0


def json_dumps(d) -> str:
    return json.dumps(d, sort_keys=True)


class RerunWriter(Writer):
    """Simulation writer (``warpgran.writers.Writer``) recording to a Rerun ``.rrd`` file (see the module doc).

    ``RerunWriter(path, sim, every=K)``: log every K-th call of ``write`` (i.e. every K output
    frames; the first call is logged; ``close("complete")`` logs the final state if its frame was
    skipped).  Options: ``theory`` / ``theory_t0`` or ``theta_r`` [deg] + ``beta`` (+ ``s``) for
    the Eq. (11) envelope; ``profiles`` (callable ``profiles(sim) -> dict``); ``stress_scale`` [Pa];
    ``arrow_scale``, ``grain_arrow_scale`` [s]; ``max_arrows``; ``blueprint`` (replaces the default
    layout); ``slice_half_width`` w [m] and ``slice_z`` z0 [m] (3D: log only the slab |z - z0| < w, see
    the module doc); ``force`` (overwrite).  The writer does not log at
    construction: call ``write(sim)`` for the initial frame (``warpgran.viz.cli.attach_rrd`` does).
    """

    def __init__(self, path, sim, *, every: int = 1, theory=None, theory_t0: float = 0.0, theta_r=None,
                 beta=None, s=None, profiles=None, stress_scale=None, arrow_scale=None, grain_arrow_scale=None,
                 max_arrows: int = 20000, blueprint=None, force: bool = False, slice_half_width=None,
                 slice_z=None):
        if int(every) < 1:
            raise VizError(f"every = {every}: an integer >= 1")
        self.every = int(every)
        md = sim.model
        self.sim = sim
        self.profiles = profiles
        x0 = sim.state.position.numpy() if md.fixed_np.any() else np.zeros((md.n, md.dim))
        mob = ~md.fixed_np
        self._mass = md.mass_np[mob].astype(np.float64)
        inertia = None
        if md.features.rotation:
            inv = md.inv_inertia.numpy()[mob].astype(np.float64)
            inertia = np.where(inv > 0, 1.0 / np.maximum(inv, 1e-300), 0.0)
        self._inertia = inertia
        self._rec = _Recorder(path, dim=md.dim, radius=md.radius_np, fixed=md.fixed_np, positions0=x0,
                              box=md.box, scene=sim.scene, code_version=_code_version(), force=force,
                              stress_scale=stress_scale, arrow_scale=arrow_scale, theory=theory,
                              theory_t0=theory_t0, theta_r=theta_r, beta=beta, s=s, max_arrows=max_arrows,
                              grain_arrow_scale=grain_arrow_scale, blueprint=blueprint,
                              slice_half_width=slice_half_width, slice_z=slice_z,
                              extra_props={"dt": float(md.dt), "every_frames": self.every})
        self.path = self._rec.path
        self.calls = 0
        self.readbacks = 0
        self.log_seconds = 0.0  # wall time spent logging (readback + conversion + flush)

    @property
    def frames(self) -> int:
        """Frames logged so far."""
        return self._rec.frames

    @property
    def h(self) -> float:
        return self._rec.h

    @property
    def y_base(self) -> float:
        return self._rec.y_base

    @property
    def stress_scale(self) -> float:
        return self._rec.stress_scale

    @property
    def arrow_scale(self) -> float:
        return self._rec.arrow_scale

    def write(self, sim) -> None:
        i = self.calls
        self.calls += 1
        if i % self.every == 0:
            self._log(sim)

    def _log(self, sim) -> None:
        if self._rec.closed:
            return
        t0 = time.perf_counter()
        self._log_frame(sim)
        self.log_seconds += time.perf_counter() - t0

    def _log_frame(self, sim) -> None:
        s = sim.frame() if hasattr(sim, "frame") else sim.numpy()
        p = s["contact_pressure"] if "contact_pressure" in s else sim.contact_pressure()[0]
        self.readbacks += 1
        mob = self._rec.mob
        from warpgran.contact import kinetic_energy

        ke = kinetic_energy(self._mass, s["velocity"][mob], inertia=self._inertia,
                            angular_velocity=s["angular_velocity"][mob] if self._inertia is not None else None)
        prof = _profile_dict(self.profiles, sim)
        self._rec.frame(sim.step_count, sim.time, s["position"], s["velocity"], p, ke=ke,
                        slope=getattr(sim, "slope", None), profile=prof)

    def failure(self, sim, message: str) -> None:
        self._rec.text(f"run failed at step {sim.step_count}: {message}", level="ERROR")
        self._rec.close("failed")

    def close(self, status: str = "complete", message: str | None = None) -> None:
        if self._rec.closed:
            return
        if status == "complete" and self._rec.last_step != self.sim.step_count:
            self._log(self.sim)
        self._rec.close(status)


# --------------------------------------------------------------------------------------------
# From an HDF5 run file
# --------------------------------------------------------------------------------------------
def rrd_from_run(run_path, rrd_path, *, every: int = 1, force: bool = False, theta_r=None, beta=None, s=None,
                 theory=None, theory_t0: float = 0.0, stress_scale=None, arrow_scale=None,
                 grain_arrow_scale=None, max_arrows: int = 20000, blueprint=None, slice_half_width=None,
                 slice_z=None) -> Path:
    """Write a recording of an HDF5 run file (every ``every``-th frame), with the same layout as
    :class:`RerunWriter`; its ``/profiles`` (if any) give the profile view and the N, tau, mu, I
    series at their own times.  theta_r/beta: "fit" to fit Eq. (4) on the profiles (needs
    /profiles), numbers [deg, -], or None (no theory curve).  ``slice_half_width``, ``slice_z`` [m]:
    a 3D run's slab |z - z0| < w only (as :class:`RerunWriter`).  Returns the .rrd path."""
    from .figures import _open, _run_theory, load_run

    run_path = str(run_path)
    if not Path(run_path).exists():
        raise VizError(f"{run_path}: no such run file")
    with _open(run_path) as f:
        if "frames" not in f or "grains" not in f:
            raise VizError(f"{run_path}: no /frames or /grains: not a warpgran run file")
        if "scene" not in f.attrs:
            raise VizError(f"{run_path}: the root attribute 'scene' (scene JSON) is missing")
        scene = json.loads(f.attrs["scene"])
        dim = int(f.attrs.get("dim", scene.get("scene", {}).get("dim", 2)))
        radius = f["grains/radius"][()]
        fixed = f["grains/fixed"][()].astype(bool)
        mass = f["grains/mass"][()] if "grains/mass" in f else None
        fr = f["frames"]
        nfr = fr["time"].shape[0]
        if nfr == 0:
            raise VizError(f"{run_path}: no frame")
        dt = float(f.attrs.get("dt", 0.0))
        x0 = fr["position"][0]
        status = f["status"][0].decode() if "status" in f else "unknown"
        d = float(scene.get("grains", {}).get("diameter", 2.0 * float(np.mean(radius)) if radius.size else 1.0))
        L = float(scene.get("box", {}).get("length", 1.0)) * d
        W = float(scene.get("box", {}).get("width", 1.0)) * d
        box = [L, 1.0] if dim == 2 else [L, 1.0, W]
    has_prof = False
    try:
        prof = load_run(run_path)
        has_prof = True
    except VizError:
        prof = None
    if theory is None and (theta_r == "fit" or beta == "fit"):
        if prof is None:
            raise VizError(f"{run_path}: fitting theta_r/beta needs /profiles")
        th, _, _ = _run_theory(prof, theta_r=None if theta_r == "fit" else theta_r,
                               beta=None if beta == "fit" else beta, s=s)
        theory, theory_t0, theta_r, beta = th, 0.0, None, None
    rec = _Recorder(rrd_path, dim=dim, radius=radius, fixed=fixed, positions0=x0, box=box, scene=scene,
                    code_version=_code_version(), force=force, stress_scale=stress_scale, arrow_scale=arrow_scale,
                    theory=theory, theory_t0=theory_t0, theta_r=theta_r, beta=beta, s=s, max_arrows=max_arrows,
                    h=(prof.h if prof is not None else None), grain_arrow_scale=grain_arrow_scale,
                    blueprint=blueprint, slice_half_width=slice_half_width, slice_z=slice_z,
                    extra_props={"dt": dt, "source": os.path.abspath(run_path), "source_status": status})
    mob = ~fixed
    inertia = None
    if mass is not None:
        kind = scene.get("grains", {}).get("inertia", "sphere")
        inertia = (0.4 if kind == "sphere" else 0.5) * mass[mob] * radius[mob] ** 2
    from warpgran import scene as _sc

    try:
        sobj = _sc.from_dict(scene)
    except Exception:
        sobj = None
    pt = prof.time if has_prof else np.array([])
    with _open(run_path) as f:
        fr = f["frames"]
        for i in range(0, nfr, max(1, int(every))):
            t = float(fr["time"][i])
            pos, vel = fr["position"][i], fr["velocity"][i]
            pr = fr["contact_pressure"][i] if "contact_pressure" in fr else np.zeros(len(radius))
            ke = None
            if mass is not None:
                from warpgran.contact import kinetic_energy

                rot = "angular_velocity" in fr and inertia is not None
                ke = kinetic_energy(mass[mob], vel[mob], inertia=inertia if rot else None,
                                    angular_velocity=fr["angular_velocity"][i][mob] if rot else None)
            slope = sobj.slope_at(t) if sobj is not None else None
            profile = None
            if has_prof and pt.size:
                j = int(np.argmin(np.abs(pt - t)))
                if abs(pt[j] - t) <= 0.5 * (np.median(np.diff(pt)) if pt.size > 1 else max(t, 1.0)) + 1e-12:
                    profile = {"depth": prof.depth, **{k: a[j] for k, a in prof.fields.items()}}
            rec.frame(int(fr["step"][i]), t, pos, vel, pr, ke=ke, slope=slope, profile=profile)
    rec.close("complete" if status in ("complete", "unknown") else status)
    return rec.path


# --------------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------------
def _column(arr):
    """A pyarrow list column -> list of numpy arrays (one per row)."""
    import pyarrow as pa

    out = []
    for item in arr.to_pylist() if not isinstance(arr, pa.ChunkedArray) else arr.combine_chunks().to_pylist():
        out.append(None if item is None else np.asarray(item))
    return out


def read_rrd(path) -> dict:
    """Read a recording into numpy: ``{"properties": {name: {key: value}}, "entities": {entity:
    {"static": {component: array}, "step": (R,), "time": (R,) [s], component: [array per row]}},
    "blueprints": n}``, one row per log call, sorted by step (rows logged without the step
    timeline have step -1).  Works on a file still being written or cut short."""
    require_rerun()
    import rerun.chunk as rc

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer/manifest" on a file being written
        reader = rc.RrdReader(str(path))
        chunks = reader.stream().to_chunks()
        n_bp = len(reader.blueprints())
    props: dict = {}
    ents: dict = {}
    for ch in chunks:
        rb = ch.to_record_batch()
        ep = ch.entity_path
        names = rb.schema.names
        comps = [n for n in names if (rb.schema.field(n).metadata or {}).get(b"rerun:kind") == b"data"]
        if ep.startswith("/__properties"):
            key = ep[len("/__properties"):].strip("/") or "_"
            d = props.setdefault(key, {})
            for c in comps:
                vals = _column(rb.column(c))
                v = vals[-1]
                d[c] = v.item() if v is not None and v.size == 1 else v
            continue
        e = ents.setdefault(ep, {"static": {}, "_rows": []})
        if ch.is_static:
            for c in comps:
                e["static"][c] = _column(rb.column(c))[-1]
            continue
        steps = rb.column("step").to_numpy() if "step" in names else np.full(rb.num_rows, -1)
        times = (rb.column("time").cast("int64").to_numpy() * 1e-9) if "time" in names else np.full(rb.num_rows, np.nan)
        cols = {c: _column(rb.column(c)) for c in comps}
        for r in range(rb.num_rows):
            e["_rows"].append((int(steps[r]), float(times[r]), {c: cols[c][r] for c in comps}))
    for ep, e in ents.items():
        rows = sorted(e.pop("_rows"), key=lambda x: x[0])  # stable: logging order within a step
        e["step"] = np.array([r[0] for r in rows], dtype=np.int64)
        e["time"] = np.array([r[1] for r in rows])
        for k in sorted({k for r in rows for k in r[2]}):
            e[k] = [r[2].get(k) for r in rows]
    return {"properties": props, "entities": ents, "blueprints": n_bp}


# --------------------------------------------------------------------------------------------
# Headless screenshots
# --------------------------------------------------------------------------------------------
class RendererUnavailable(RuntimeError):
    """The rerun viewer binary cannot render here (missing binary, no Vulkan/GL device): the viewer is absent."""


class RenderFailed(RuntimeError):
    """The viewer started but gave no picture: a failure to report, not a missing viewer (tests fail on it)."""


LAVAPIPE_ICDS = ("/usr/share/vulkan/icd.d/lvp_icd.x86_64.json", "/usr/share/vulkan/icd.d/lvp_icd.aarch64.json",
                 "/usr/share/vulkan/icd.d/lvp_icd.json")


def render_env(base=None) -> dict:
    """Environment for a headless CPU render: Mesa's lavapipe Vulkan ICD (VK_ICD_FILENAMES, if
    installed and not already set), WGPU_BACKEND=vulkan, RUST_LOG=error, a private XDG_RUNTIME_DIR
    if unset."""
    env = dict(os.environ if base is None else base)
    if "VK_ICD_FILENAMES" not in env:
        for icd in LAVAPIPE_ICDS:
            if os.path.exists(icd):
                env["VK_ICD_FILENAMES"] = icd
                break
    env.setdefault("WGPU_BACKEND", "vulkan")
    env.setdefault("RUST_LOG", "error")  # the viewer's own log (it inherits stderr)
    if not env.get("XDG_RUNTIME_DIR") or not os.path.isdir(env["XDG_RUNTIME_DIR"]):
        d = os.path.join(tempfile.gettempdir(), f"warpgran-xdg-{os.getuid()}")
        os.makedirs(d, mode=0o700, exist_ok=True)
        env["XDG_RUNTIME_DIR"] = d
    return env


def rerun_binary() -> str | None:
    """Path of the ``rerun`` viewer binary (next to the Python interpreter, or on PATH)."""
    import sys

    cand = Path(sys.executable).parent / "rerun"
    if cand.exists():
        return str(cand)
    return shutil.which("rerun")


def screenshot_blueprint(x_range, y_range, *, contents=("/grains/mobile", "/grains/base")):
    """A blueprint with one 2D view named "grains" of fixed visual bounds [m] (display
    coordinates: y_range = (-top, -bottom) because of the y flip), white background and the
    side panels collapsed; pass it as ``RerunWriter(..., blueprint=...)``."""
    import rerun.blueprint as rrb

    require_rerun()
    view = rrb.Spatial2DView(origin="/", contents=list(contents), name="grains", background=BACKGROUND,
                             visual_bounds=rrb.VisualBounds2D(x_range=list(x_range), y_range=list(y_range)))
    return rrb.Blueprint(view, rrb.TimePanel(state="collapsed"), rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"), collapse_panels=True)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def render_png(rrd_path, png_path, *, view: str | None = None, step: int | None = None, method: str = "client",
               size=(1600, 900), timeout: float = 60.0, max_shots: int = 12) -> Path:
    """Headless screenshot of a recording with the ``rerun`` viewer binary (lavapipe on a CPU).

    method "client" (default): ``rerun --headless`` spawned through
    ``rerun.experimental.ViewerClient``; the recording is opened (waiting for its load), the time
    cursor set to ``step`` (default: the last step) and paused, then the whole viewer (1920x1080)
    or the view whose name contains ``view`` is shot until two consecutive shots agree (the data
    streams in lazily; at least 3, at most ``max_shots`` shots) and saved.  The viewer's start-up
    notifications may overlay the top-right corner.  method "cli": ``rerun --headless
    --screenshot-to PNG --window-size WxH RRD`` (``size`` in points, the PNG at 2 px/point); that
    one shoots a fixed number of frames after start-up, possibly before the data has loaded, at
    whatever time the cursor is.  Raises :class:`RendererUnavailable` if the binary or a Vulkan
    device (Mesa lavapipe: Debian ``mesa-vulkan-drivers``) is missing.
    """
    exe = rerun_binary()
    if exe is None:
        raise RendererUnavailable("the rerun viewer binary is not on PATH (pip install rerun-sdk)")
    env = render_env()
    png_path = Path(png_path).absolute()
    png_path.parent.mkdir(parents=True, exist_ok=True)
    if png_path.exists():
        png_path.unlink()
    rrd_path = str(Path(rrd_path).absolute())
    if method == "cli":
        args = [exe, "--headless", "--screenshot-to", str(png_path), "--window-size", f"{size[0]}x{size[1]}",
                "--port", str(_free_port()), "--hide-welcome-screen", rrd_path]
        try:
            res = subprocess.run(args, env=env, capture_output=True, text=True, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise RendererUnavailable(f"rerun --headless did not finish within {timeout:g} s") from None
        if res.returncode != 0 or not png_path.exists():
            tail = (res.stderr or res.stdout or "").strip().splitlines()[-3:]
            raise RendererUnavailable(f"rerun --headless failed (exit {res.returncode}): " + " | ".join(tail))
        return png_path
    if method != "client":
        raise ValueError(f"method = {method!r}: 'client' or 'cli'")
    require_rerun()
    import rerun.experimental as rx

    if step is None:
        steps = [int(e["step"].max()) for e in read_rrd(rrd_path)["entities"].values()
                 if len(e.get("step", ())) and e["step"].max() >= 0]
        step = max(steps) if steps else None
    saved = {k: os.environ.get(k) for k in env if os.environ.get(k) != env[k]}
    os.environ.update({k: env[k] for k in saved})
    vc = None
    try:
        try:
            vc = rx.ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True,
                                       executable_path=exe)
            vc.open([rrd_path])
        except Exception as e:  # no adapter: the viewer panics at start-up
            raise RendererUnavailable(f"rerun --headless could not start: {str(e).splitlines()[0]}") from None
        if step is not None:
            vc.set_time("step", sequence=int(step), play_state="paused")

        def find_view():
            if view is None:
                return None
            views = vc.get_state().views
            hit = [v for v in views if view in (v.name or "")]
            if not hit:
                raise VizError(f"no view named like {view!r} (views: {', '.join(v.name for v in views)})")
            return hit[0].view_id

        # chunks stream in lazily after the cursor moves (and the stored blueprint replaces the
        # first one): shoot until two consecutive shots agree
        prev, png, err = None, None, None
        for k in range(max_shots):
            try:
                shot = vc.take_screenshot(find_view())
            except (ConnectionError, RuntimeError) as e:  # view ids change when the blueprint lands
                err = e
                time.sleep(0.2)
                continue
            if shot == prev and k >= 2:
                png = shot
                break
            prev = png = shot
        if png is None:
            raise RenderFailed(f"the viewer started but gave no screenshot: {err}")
        png_path.write_bytes(png)
    finally:
        if vc is not None:
            try:
                vc.quit()
            except Exception:
                pass
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if not png_path.exists():
        raise RenderFailed("the viewer answered but wrote no screenshot")
    return png_path


# --------------------------------------------------------------------------------------------
# Logging overhead
# --------------------------------------------------------------------------------------------
def benchmark(scene_path=None, *, steps: int = 2000, every=(10, 50, 250), device: str = "cpu", repeats: int = 3,
              out_dir=None) -> list[dict]:
    """Logging cost of a RerunWriter (every=1, i.e. a frame every k steps) on
    ``sim.run(steps, output_every=k)``, against the same run without writers (best of
    ``repeats``, fresh Simulation each time; output_every is the same in both since the chunking
    changes the step cost).  Returns rows: every_steps, base_s (no writer), rrd_s (with it),
    ms_per_frame (time inside the writer per logged frame: readback, contact stress, conversion,
    flush), overhead = time inside the writer / base_s, overhead_end_to_end = (rrd_s - base_s) /
    base_s (noisier), bytes_per_frame, frames, grains."""
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines on stdout
    from warpgran import scene as sc
    from warpgran.simulation import Simulation

    scene = sc.load(scene_path or "demo")  # a path, or a packaged scene name
    out_dir = Path(out_dir or tempfile.mkdtemp(prefix="warpgran-rrd-bench-"))
    Simulation(scene, device=device).run(200, output_every=200)  # load kernels

    def once(k, with_writer, tag):
        sim = Simulation(scene, device=device)
        w = None
        if with_writer:
            w = RerunWriter(out_dir / f"{tag}.rrd", sim, every=1, force=True)
            sim.writers.append(w)
        wp.synchronize_device(sim.model.device)
        t0 = time.perf_counter()
        sim.run(steps, output_every=k)
        wp.synchronize_device(sim.model.device)
        dt = time.perf_counter() - t0
        size, inside = 0, 0.0
        if w is not None:
            inside = w.log_seconds
            w.close("complete")
            size = (out_dir / f"{tag}.rrd").stat().st_size
        return dt, (w.frames if w else 0), size, sim.model.n, inside

    rows = []
    for k in every:
        base = min(once(k, False, "")[0] for _ in range(repeats))
        runs = [once(k, True, f"every{k}_{r}") for r in range(repeats)]
        rrd = min(r[0] for r in runs)
        inside = min(r[4] for r in runs)
        frames, size, n = runs[0][1], runs[0][2], runs[0][3]
        rows.append(dict(every_steps=int(k), base_s=base, rrd_s=rrd, overhead=inside / base,
                         overhead_end_to_end=(rrd - base) / base, ms_per_frame=1e3 * inside / max(frames, 1),
                         bytes_per_frame=size / max(frames, 1), frames=frames, grains=n, steps=steps, device=device))
    return rows


def _main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m warpgran.viz.rerun_writer",
                                description="bench: Rerun logging overhead against a run without writers")
    p.add_argument("command", choices=["bench"])
    p.add_argument("--scene", help="scene TOML (default: the demo scene)")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--every", default="10,50,250", help="steps between logged frames, comma-separated")
    p.add_argument("--device", default="cpu")
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    rows = benchmark(a.scene, steps=a.steps, every=[int(x) for x in a.every.split(",")], device=a.device,
                     repeats=a.repeats)
    print(f"{'every':>6} {'frames':>6} {'no writer [s]':>13} {'rerun [s]':>10} {'ms/frame':>9} {'overhead':>9} "
          f"{'(end-to-end)':>12} {'kB/frame':>9}   ({rows[0]['grains']} grains, {rows[0]['steps']} steps, "
          f"{a.device})")
    for r in rows:
        print(f"{r['every_steps']:>6} {r['frames']:>6} {r['base_s']:>13.3f} {r['rrd_s']:>10.3f} "
              f"{r['ms_per_frame']:>9.2f} {100 * r['overhead']:>8.1f}% {100 * r['overhead_end_to_end']:>11.1f}% "
              f"{r['bytes_per_frame'] / 1e3:>9.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
