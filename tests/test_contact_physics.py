"""Tangential contact physics against closed forms: a grain resting on a flat (a glued grain of radius 1e4 r)
under gravity, kicked sideways. Each reference is written from textbook mechanics, not from warpgran.contact:

* normal load m g = (4/3) E* sqrt(R*) xi^1.5 (Hertz; E* = E / (2 (1 - nu^2)), R* = r Rw / (r + Rw)), or k_n xi (linear);
* tangential stiffness k_t = 8 G* sqrt(R* xi) (Mindlin; G* = G / (2 (2 - nu)), G = E / (2 (1 + nu))), twice that for
  the paper's printed Eq. 16 (``contact.tangential_stiffness = "paper"``), or ratio x k_n (linear law);
* a sticking contact: the slip u = v_x + l omega of the contact point obeys u'' = -k_t (1/m + l^2/I) u, so the
  tangential force oscillates with period 2 pi sqrt(m_t / k_t), m_t = m / (1 + m l^2 / I) (sphere: 2 m / 7; without
  rotation m_t = m);
* viscous tangential friction F_t = -c_t u (below mu F_n): u decays as exp(-t c_t / m_t).
"""

import math

import numpy as np
import pytest

from warpgran import verify
from warpgran.build import from_grains
from warpgran.model import make_control
from warpgran.solver import Solver

MAT = dict(youngs_modulus=1e8, poisson_ratio=0.235, density=2500.0)
R, MU, G, V0 = 0.05, 0.5, 9.81, 1e-3  # grain radius [m], friction, gravity [m/s^2], sideways kick [m/s]
RW = verify.WALL * R


def _mass():
    m = 4.0 / 3.0 * math.pi * R**3 * MAT["density"]
    return m, 0.4 * m * R**2


def _reference(law, convention, rotation, ratio=None, kn=None):
    """(equilibrium overlap [m], k_t [N/m], m_t [kg]) from the closed forms of the module docstring."""
    E, nu = MAT["youngs_modulus"], MAT["poisson_ratio"]
    m, inertia = _mass()
    if law == "linear":
        xi, kt = m * G / kn, ratio * kn
    else:
        estar, rstar = E / (2.0 * (1.0 - nu**2)), R * RW / (R + RW)
        xi = (3.0 * m * G / (4.0 * estar * math.sqrt(rstar))) ** (2.0 / 3.0)
        gstar = E / (2.0 * (1.0 + nu)) / (2.0 * (2.0 - nu))
        kt = 8.0 * gstar * math.sqrt(rstar * xi) * (2.0 if convention == "paper" else 1.0)
    lever = R - 0.5 * xi
    m_t = m / (1.0 + m * lever**2 / inertia) if rotation else m
    return xi, kt, m_t


def _resting_grain(dim, *, law="hertz_mindlin", convention="paper", rotation=True, tangential="history", ct=0.0,
                   ratio=2.0 / 7.0, kn=1e6, x0=None, damping=0.8, device="cpu"):
    """A grain resting on the flat at its reference equilibrium overlap, kicked sideways at V0 (no spin)."""
    xi, _, _ = _reference(law, convention, rotation, ratio, kn)
    dt = 5e-5  # 0.1 d sqrt(rho / E): the scene default
    contact = dict(tangential_stiffness=convention, rotation=rotation, viscous_friction=ct)
    if law == "linear":
        contact.update(linear_stiffness=kn, linear_tangential_ratio=ratio, linear_damping=0.0)
    scene = verify.impact_scene(MAT, radius=R, dim=dim, dt=dt, friction=MU, damping=damping, law=law,
                                tangential=tangential, **contact).replace(gravity={"g": G})
    L = scene.box.length * scene.diameter
    x = 0.5 * L if x0 is None else x0
    z = [0.0] * (dim - 2) if x0 is None else [x0] * (dim - 2)
    pos = [[x, R - xi, *z], [x, -RW, *z]]  # the flat's centre right below the grain
    vel = [[V0, 0.0, *([0.0] * (dim - 2))], [0.0] * dim]
    if dim == 3:  # kick along x and z: the 3D history is a vector
        vel[0][2] = 0.5 * V0
    model, state = from_grains(scene, position=pos, radius=[R, RW], velocity=vel, fixed=[False, True], device=device)
    control = make_control(model)
    solver = Solver(model, height_hint=4 * R)
    solver.initialize(state, control)
    return model, state, control, solver


def _run(sim, steps, *, every_step_rebuild=False):
    model, state, control, solver = sim
    if every_step_rebuild:
        solver.segment = solver.max_segment = 1
    f, v, w = [], [], []
    for _ in range(steps):
        solver.step(state, control, 1)
        f.append(state.force.numpy()[0].copy())
        v.append(state.velocity.numpy()[0].copy())
        w.append(state.angular_velocity.numpy()[0].copy())
    solver.check(state)
    return np.array(f), np.array(v), np.array(w), solver


def _period(signal, dt):
    """Mean period [s] from the upward zero crossings (linear interpolation)."""
    s = signal - signal.mean()
    k = np.nonzero((s[:-1] < 0) & (s[1:] >= 0))[0]
    t = (k + s[k] / (s[k] - s[k + 1])) * dt
    assert len(t) >= 3, "fewer than two whole oscillations"
    return float(np.mean(np.diff(t)))


CASES = [  # dim, law, tangential_stiffness convention, rotation, linear k_t/k_n
    (2, "hertz_mindlin", "paper", True, None),
    (2, "hertz_mindlin", "mindlin", True, None),
    (2, "hertz_mindlin", "paper", False, None),
    (2, "linear", "paper", True, 0.5),
    (3, "hertz_mindlin", "paper", True, None),
    (3, "hertz_mindlin", "mindlin", True, None),
]


@pytest.mark.parametrize("dim,law,convention,rotation,ratio", CASES)
def test_sticking_contact_oscillates_tangentially_at_the_closed_form_period(dim, law, convention, rotation, ratio,
                                                                           device):
    """The tangential force of a sticking contact oscillates at 2 pi sqrt(m_t / k_t): k_t of both
    ``tangential_stiffness`` conventions (a factor sqrt(2) apart in period), the linear law's k_t = ratio k_n,
    and m_t with rotation (2 m / 7) and without (m). Sticking: |F_t| stays below mu F_n."""
    kw = dict(law=law, convention=convention, rotation=rotation, ratio=ratio or 2.0 / 7.0)
    sim = _resting_grain(dim, device=device, **kw)
    _, kt, m_t = _reference(law, convention, rotation, ratio, 1e6)
    period = 2.0 * math.pi * math.sqrt(m_t / kt)
    dt = sim[0].dt
    steps = int(3.5 * period / dt)
    f, v, w, _ = _run(sim, steps)
    m, _ = _mass()
    assert np.abs(f[:, 0]).max() < 0.5 * MU * m * G  # sticking, well below Coulomb
    assert np.abs(f[:, 0]).max() > 0.5 * kt * V0 * math.sqrt(m_t / kt)  # and the spring really loaded
    assert _period(f[:, 0], dt) == pytest.approx(period, rel=0.01)
    if not rotation:
        assert np.all(w == 0.0)  # rotation = false: no spin, however large the torque
    if dim == 3:
        assert _period(f[:, 2], dt) == pytest.approx(period, rel=0.01)


@pytest.mark.parametrize("dim", [2, 3])
def test_sticking_contact_keeps_its_history_through_rebuilds_and_periodic_wraps(dim, device):
    """The grain sits on the periodic boundary (x = 0, and z = 0 in 3D) and drifts across it as it rolls; with a
    neighbour rebuild at every step the contact's shear history is carried each time: the tangential force is the
    closed-form oscillation, and equal, bit for bit, to the run with the solver's own (rare) rebuilds."""
    _, kt, m_t = _reference("hertz_mindlin", "paper", True)
    period = 2.0 * math.pi * math.sqrt(m_t / kt)
    sim = _resting_grain(dim, x0=-2e-6, device=device)
    steps = int(2.5 * period / sim[0].dt)
    f, v, w, solver = _run(sim, steps, every_step_rebuild=True)  # one step, one rebuild, per call
    assert solver.rebuilds == steps
    md, state = sim[0], sim[1]
    x = state.position.numpy()[0]
    assert x[0] < 1e-3 * md.box[0]  # crossed x = 0 (started at L - 2e-6 m)
    if dim == 3:
        assert x[2] < 1e-3 * md.box[2]
    assert _period(f[:, 0], md.dt) == pytest.approx(period, rel=0.01)
    other = _resting_grain(dim, x0=-2e-6, device=device)
    other[3].step(other[1], other[2], steps)  # all at once: the solver's own segments
    assert other[3].rebuilds < steps / 8
    for name in ("position", "velocity", "angular_velocity", "force", "nbr_hist"):
        assert np.array_equal(getattr(state, name).numpy(), getattr(other[1], name).numpy()), name


def test_viscous_tangential_friction_damps_the_slip_at_rate_ct_over_mt(device):
    """tangential = "viscous" with c_t [N s/m]: F_t = -c_t u while below mu F_n, so the slip of the contact point
    u = v_x + l omega decays as exp(-t c_t / m_t) (m_t = 2 m / 7 with rotation)."""
    _, _, m_t = _reference("hertz_mindlin", "paper", True)
    tau = 200 * 5e-5  # 200 steps
    ct = m_t / tau
    sim = _resting_grain(2, tangential="viscous", ct=ct, device=device)
    f, v, w, _ = _run(sim, 200)
    lever = R - 0.5 * _reference("hertz_mindlin", "paper", True)[0]
    u = v[:, 0] + lever * w
    assert u[-1] / V0 == pytest.approx(math.exp(-1.0), rel=0.01)
    m, _ = _mass()
    assert np.abs(f[:, 0]).max() < MU * m * G  # below Coulomb: the viscous branch


@pytest.mark.parametrize("factor, bounded", [(0.97, True), (1.03, False)])
def test_stable_dt_is_the_velocity_verlet_limit_of_the_stiffest_contact(factor, bounded):
    """contact.stable_dt: a grain squeezed between two glued grains on linear springs (no damping, no friction)
    oscillates at omega = sqrt(2 k / m), the stiffest contact of equal grains (k on m/2); velocity Verlet is stable
    for omega dt < 2. Just below the bound the oscillation stays bounded, just above it grows without bound."""
    from warpgran.contact import stable_dt

    k = 1e6
    scene = verify.impact_scene(MAT, radius=R, dim=2, dt=1e-6, law="linear", tangential="none",
                                linear_stiffness=k).replace(grains={"size_min": 1.0, "size_max": 1.0})
    bound = stable_dt(scene)
    m, _ = _mass()
    assert bound == pytest.approx(2.0 / math.sqrt(2.0 * k / m), rel=1e-12)
    pre = 0.01 * R  # static overlap of both contacts, 100 times the oscillation's amplitude
    x0 = 10.0
    pos = [[x0 + 1e-4 * R, 0.0], [x0 - 2 * R + pre, 0.0], [x0 + 2 * R - pre, 0.0]]
    model, state = from_grains(scene, position=pos, radius=[R, R, R], fixed=[False, True, True])
    model.dt = factor * bound  # past the scene's own check (it refuses dt above the bound)
    control = make_control(model)
    solver = Solver(model, height_hint=4 * R)
    solver.initialize(state, control)
    solver.step(state, control, 400)
    x = state.position.numpy()[0, 0]
    assert (abs(x - x0) < 2e-4 * R) == bounded


@pytest.mark.parametrize("dim", [2, 3])
def test_sliding_contact_decelerates_at_mu_g_then_rolls_at_five_sevenths(dim, device):
    """Kicked fast (0.5 m/s, no spin) the grain slides: Coulomb friction mu m g slows it at mu g and spins it up
    at omega l = (5/2) mu g t, until the slip u = v + l omega vanishes at t* = V / (mu g (1 + m l^2/I)); then it
    rolls at (5/7) V (angular momentum about the contact point is conserved)."""
    V = 0.5
    sim = _resting_grain(dim, device=device)
    md, state = sim[0], sim[1]
    vel = state.velocity.numpy()
    vel[0, :] = 0.0
    vel[0, 0] = V
    state.velocity.assign(vel)
    sim[3].initialize(state, sim[2])
    m, inertia = _mass()
    lever = R - 0.5 * _reference("hertz_mindlin", "paper", True)[0]
    t_star = V / (MU * G * (1.0 + m * lever**2 / inertia))
    half = int(0.5 * t_star / md.dt)
    _, kt, m_t = _reference("hertz_mindlin", "paper", True)
    period = int(round(2.0 * math.pi * math.sqrt(m_t / kt) / md.dt))  # of the sticking oscillation after t*
    f, v, w, _ = _run(sim, int(t_star / md.dt) + 4 * period)
    t = (half + 1) * md.dt
    assert v[half, 0] == pytest.approx(V - MU * G * t, rel=0.01)
    spin = abs(w[half] if dim == 2 else w[half][2])
    assert spin * lever == pytest.approx(2.5 * MU * G * t, rel=0.01)
    rolling = v[-2 * period:, 0].mean()  # over two periods of the oscillation left by the stick
    assert rolling == pytest.approx(V / (1.0 + inertia / (m * lever**2)), rel=0.01)  # 5/7 V
