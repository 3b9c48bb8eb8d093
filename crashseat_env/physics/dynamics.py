"""The vectorised seat-occupant model and its integrator.

This module owns the equations of motion and the time stepping; it knows
nothing of Gymnasium, RNGs or episodes.  The in-place updates of a built
model's systems (the environments' reset path) are
:mod:`crashseat_env.physics.rows`'s.  ``build_model(params, dt)`` turns a
batch of :class:`~crashseat_env.physics.params.SimParams` into per-system discrete
propagators; ``initial_state`` gives the 1 g equilibrium; ``step`` advances
every system by one control step for a batch of force commands.

Equations (floor frame, z up, displacements from the 1 g equilibrium):
six bodies -- head, thorax(+equipment), abdomen, pelvis+thighs, calf+foot,
seat -- joined by the linear Table 2 elements, the leg (see ``leg.py``), the
energy absorber (Coulomb force with stick, plus the MR off-state viscous
term) and the end-stop.  Every linear part, the floor pulse (first-order hold)
and the DRI oscillator are integrated exactly with a matrix exponential per
system; the absorber's Coulomb force is applied per step as the force that
would stop the stroke, clipped to the device's capacity (velocity-level
stick/slip); the leg's nonlinear remainder is held over a step; steps that
touch the end-stop are re-run in ``FINE_SUBSTEPS`` sub-steps with the stop's
spring and damper in the exact propagator.  See docs/MODEL.md.

The flight suspension (off by default: ``suspension_stiffness_N_per_m`` 0) is a spring between seat and
floor, preloaded to carry the static weight at the ride position (stroke 0), linear over the ride travel
(stroke <= ``suspension_travel_m``) and held at its value there beyond it.  Its linear part is a Table 2-like
element in a third set of propagators ("ride"), its preload and held force constant seat forces; a step that
enters or leaves the ride travel is re-run in sub-steps like an end-stop step, each sub-step taking the
propagator of the region where it starts.  The model-wide flag ``SimModel.any_suspension`` gates all of it, so
a batch without a suspended system takes exactly the crash-only path.

Every system's arithmetic is independent of the batch it is in (which systems,
how many): the products are taken per system, a handful of systems re-run in
sub-steps take their forces in Python floats with the same IEEE operations as
the array path (tests/test_fine_steps.py), and sums over sub-steps run in
sequence whatever the batch.
"""
from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm
from threadpoolctl import ThreadpoolController

from . import leg as leg_mod
from crashseat_env.common.checks import finite_number
from .params import SimParams
from .pulses import G, pulse_accel

try:        # the C function that np.einsum calls when not optimising (its default), without the Python wrapper
    from numpy._core.multiarray import c_einsum as _einsum
except ImportError:                         # pragma: no cover - numpy < 2
    try:
        from numpy.core.multiarray import c_einsum as _einsum
    except ImportError:
        _einsum = np.einsum

HEAD, THORAX, ABDOMEN, PELVIS, FOOT, SEAT = range(6)
NDOF = 6
NX = 16                # 6 positions, 6 velocities, two DRI oscillators (deflection and rate each)
DRI_X, DRI_V = 12, 13  # DRI driven by the seat pan's acceleration (MIL-S-9479 form)
DRI_PELVIS_X, DRI_PELVIS_V = 14, 15   # DRI driven by the pelvis acceleration (STANAG 4569 / AEP-55 form)
VS = NDOF + SEAT       # index of the seat's relative velocity
COL_A0, COL_FSEAT, COL_FLEG, COL_DA0, COL_DFLEG = NX, NX + 1, NX + 2, NX + 3, NX + 4
NCOL = NX + 5
DRI_OMEGA = 52.9       # rad/s
DRI_ZETA = 0.224
FINE_SUBSTEPS = 8
DEFAULT_DT = 1e-3

#: Element table: name, upper body, lower body (-1 = floor).
ELEMENTS = (
    ("cervical", HEAD, THORAX),
    ("thoracic", THORAX, ABDOMEN),
    ("lumbar", ABDOMEN, PELVIS),
    ("buttocks", PELVIS, SEAT),
    ("boot", FOOT, -1),
)


class NonFiniteStateError(FloatingPointError):
    """Raised when a system's state stops being finite."""


@dataclass
class SimModel:
    """Discrete model of a batch: parameters plus per-system propagators for step ``dt``.

    Built by :func:`build_model` and changed afterwards only by :func:`crashseat_env.physics.rows.update_systems` (the
    env's reset path), which rewrites the rows of the systems it is given in place: their parameters (the arrays of
    ``params``; a changed label or a wider pulse table gives the model a new, frozen ``params``), masses, loads, leg
    coefficients, propagators and ``row_constants``, and may widen the pulse tables (``pulse_flat``,
    ``pulse_row_offset``), grow the ``*_u`` buffers and reset ``any_lag``.  ``_hot`` caches the step's batch-last
    arrays; the same function marks the rows it rewrote ``stale`` there, and the next :func:`step` refreshes them
    (:func:`_hot_arrays`).
    """

    params: SimParams
    dt: float
    masses: np.ndarray           # (N, 6)
    static_load_N: np.ndarray    # (N, 4): weights carried by cervical, thoracic, lumbar, buttocks
    absorber_static_N: np.ndarray
    leg_geometry: leg_mod.LegGeometry
    leg_k0: np.ndarray
    leg_c0: np.ndarray
    mr_viscous: np.ndarray       # 0 for the passive absorber
    is_mrea: np.ndarray
    prop: np.ndarray             # (N, NX, NCOL) free propagator for dt
    vs_row: np.ndarray           # (N, NCOL) its seat-velocity row (contiguous copy)
    unique_index: np.ndarray     # (N,) row of each system in the unique propagators below
    prop_contact_u: np.ndarray   # (U, NX, NCOL) end-stop engaged, dt
    prop_fine_u: np.ndarray      # (U, NX, NCOL) free, dt / FINE_SUBSTEPS
    prop_fine_contact_u: np.ndarray
    any_lag: bool
    pulse_flat: np.ndarray       # pulse tables flattened, for O(N) lookups
    pulse_row_offset: np.ndarray
    param_rows: np.ndarray | None = field(default=None, repr=False, compare=False)  # (F, N): params' numbers
    # (R, N): per-system constants the step reads batch last (the _R_* rows), made with the rows and copied with them
    row_constants: np.ndarray | None = field(default=None, repr=False, compare=False)
    # the *_u buffers' bookkeeping (rows._copy_rows): "fill" (rows in use), "layout" (a token replaced when they move)
    # and "shared" (which rows of a source's buffers are already copied here)
    _alloc: dict = field(default_factory=dict, repr=False, compare=False)
    _hot: dict = field(default_factory=dict, repr=False, compare=False)     # batch-last step arrays
    # the flight suspension: any system with a spring; the ride propagators (U, NX, NCOL), dt and
    # dt / FINE_SUBSTEPS (the spring in the linear part), indexed like prop_contact_u; None when none was built
    any_suspension: bool = False
    # an MREA with an off-state yield force (mr_offstate_yield_N > 0): its command is floored there
    any_offstate: bool = False
    prop_ride_u: np.ndarray | None = field(default=None, repr=False, compare=False)
    prop_fine_ride_u: np.ndarray | None = field(default=None, repr=False, compare=False)

    @property
    def n(self) -> int:
        return self.params.n


@dataclass(frozen=True)
class SimState:
    """State of every system: x (N, NX), time (N,), MR yield force, leg force and the leg's
    nonlinear remainder at the previous step (for its first-order hold), and the energy the absorber
    has dissipated so far in its two parts (N,): the yield (Coulomb) force's and the viscous term's.

    ``x`` made by this module is the transpose of a C-contiguous (NX, N) array (batch last), so
    that a column ``x[:, k]`` is contiguous; any (N, NX) array is accepted."""

    x: np.ndarray
    t: np.ndarray
    mr_force_N: np.ndarray
    leg_force_N: np.ndarray
    leg_residual_prev_N: np.ndarray
    ea_yield_energy_J: np.ndarray
    ea_viscous_energy_J: np.ndarray
    floor_acc_mps2: np.ndarray
    floor_vel_mps: np.ndarray
    foot_x_m: np.ndarray          # ankle ahead of hip (moves only with a sliding foot)
    step_count: int = 0


@dataclass(frozen=True)
class StepOutputs:
    """What a step reports, each (N,), SI units, z up; forces compression positive."""

    t_s: np.ndarray
    lumbar_N: np.ndarray
    lumbar_step_max_N: np.ndarray  # max over the step's sub-steps (end-stop steps) and its end
    cervical_N: np.ndarray
    thoracic_N: np.ndarray
    buttocks_N: np.ndarray
    boot_N: np.ndarray
    leg_N: np.ndarray
    ea_force_N: np.ndarray        # delivered absorber force at the end of the step (opposing the stroke);
    #                               an MREA's, yield plus viscous, is within +-mr_max_force_N
    ea_command_N: np.ndarray      # command after clipping to [0, max] (MREA) or the FLEA load
    end_stop_N: np.ndarray
    end_stop_impact_mps: np.ndarray  # stroke rate on entering the stop this step, else 0
    stroke_m: np.ndarray
    stroke_rate_mps: np.ndarray
    seat_acc_mps2: np.ndarray
    floor_acc_mps2: np.ndarray
    head_acc_mps2: np.ndarray
    seat_vel_mps: np.ndarray
    floor_vel_mps: np.ndarray
    ea_energy_J: np.ndarray          # all the absorber has dissipated so far: yield + viscous parts
    ea_yield_energy_J: np.ndarray    # its yield (Coulomb) force's work, exact
    ea_viscous_energy_J: np.ndarray  # its viscous term's, c0 * stroke rate**2 by the trapezoid rule (per sub-step)
    dri_deflection_m: np.ndarray     # DRI oscillator driven by the seat pan's acceleration
    dri_pelvis_deflection_m: np.ndarray  # the same oscillator driven by the pelvis acceleration
    # the absorber's Coulomb force averaged over the step (its impulse / dt); it differs from the Coulomb part
    # of ea_force_N only in steps re-run in sub-steps (end-stop), where the force changes within the step
    ea_coulomb_mean_N: np.ndarray
    end_stop_engaged_s: np.ndarray   # time within the step with the end-stop's spring and damper engaged
    # maxima over the step's end and, in steps re-run in sub-steps (end-stop), over every sub-step's end
    seat_acc_abs_step_max_mps2: np.ndarray
    head_acc_abs_step_max_mps2: np.ndarray
    dri_step_max_m: np.ndarray
    dri_pelvis_step_max_m: np.ndarray
    leg_over_centre: np.ndarray      # bool: the hip is below the ankle (delta > h0), outside the leg's valid range


_OUTPUT_FIELDS = frozenset(StepOutputs.__dataclass_fields__)


def outputs_of(**arrays) -> StepOutputs:
    """``StepOutputs(**arrays)`` without the frozen dataclass's ``__init__`` (an ``object.__setattr__`` a field: about
    7 us, a sixth of that here), for the compiled step's per-step outputs: the same object, every field required and no
    other taken.  StepOutputs has no ``__post_init__`` and keeps its fields in its ``__dict__``."""
    if arrays.keys() != _OUTPUT_FIELDS:
        missing, extra = sorted(_OUTPUT_FIELDS - arrays.keys()), sorted(arrays.keys() - _OUTPUT_FIELDS)
        raise TypeError(f"outputs_of: missing fields {missing}, unknown fields {extra}")
    out = object.__new__(StepOutputs)
    out.__dict__.update(arrays)
    return out


def masses(p: SimParams) -> np.ndarray:
    """(N, 6) body masses (kg): equipment split between thorax and seat, the thigh between pelvis and calf."""
    eq_thorax = p.equipment_kg * p.equipment_thorax_fraction
    eq_seat = p.equipment_kg - eq_thorax
    thigh_pelvis = p.m_thigh * p.thigh_pelvis_fraction
    return np.stack([p.m_head, p.m_thorax + eq_thorax, p.m_abdomen, p.m_pelvis + thigh_pelvis,
                     p.m_calf_foot + (p.m_thigh - thigh_pelvis), p.seat_mass_kg + eq_seat], axis=1)


def element_coefficients(p: SimParams) -> dict:
    """``{element name: (stiffness N/m, damping N s/m)}`` of the linear elements, per system."""
    return {
        "cervical": (p.k_cervical, p.c_cervical),
        "thoracic": (p.k_thoracic, p.c_thoracic),
        "lumbar": (p.k_lumbar, p.c_lumbar),
        "buttocks": (p.k_buttocks, p.c_buttocks),
        "boot": (p.k_boot, p.c_boot),
    }


def linear_system(p: SimParams, leg_k0, leg_c0, mr_viscous, contact: bool, ride: bool = False):
    """Continuous-time (A (N,NX,NX), B (N,NX,3)) for inputs [a0, F_seat, F_leg]; ``ride`` adds the flight
    suspension's spring (seat to floor) to the linear part (its preload is a constant seat force)."""
    n = p.n
    m = masses(p)
    A = np.zeros((n, NX, NX))
    B = np.zeros((n, NX, 3))
    for i in range(NDOF):
        A[:, i, NDOF + i] = 1.0
    links = [(u, l, *(element_coefficients(p)[name])) for name, u, l in ELEMENTS]
    links.append((PELVIS, FOOT, leg_k0, leg_c0))
    links.append((SEAT, -1, np.zeros(n), mr_viscous))
    if contact:
        links.append((SEAT, -1, p.end_stop_k, p.end_stop_c))
    if ride:
        links.append((SEAT, -1, p.suspension_stiffness_N_per_m, np.zeros(n)))
    for u, l, k, c in links:
        # force on upper = k (y_l - y_u) + c (v_l - v_u); the lower body gets the opposite
        A[:, NDOF + u, u] -= k / m[:, u]
        A[:, NDOF + u, NDOF + u] -= c / m[:, u]
        if l >= 0:
            A[:, NDOF + u, l] += k / m[:, u]
            A[:, NDOF + u, NDOF + l] += c / m[:, u]
            A[:, NDOF + l, l] -= k / m[:, l]
            A[:, NDOF + l, NDOF + l] -= c / m[:, l]
            A[:, NDOF + l, u] += k / m[:, l]
            A[:, NDOF + l, NDOF + u] += c / m[:, l]
    B[:, NDOF:2 * NDOF, 0] = -1.0
    B[:, VS, 1] = 1.0 / m[:, SEAT]
    B[:, NDOF + PELVIS, 2] = 1.0 / m[:, PELVIS]
    B[:, NDOF + FOOT, 2] = -1.0 / m[:, FOOT]
    # DRI oscillators driven by the seat's and the pelvis' absolute accelerations (a0 + relative)
    for dx, dv, body_v in ((DRI_X, DRI_V, VS), (DRI_PELVIS_X, DRI_PELVIS_V, NDOF + PELVIS)):
        A[:, dx, dv] = 1.0
        A[:, dv, dx] = -DRI_OMEGA ** 2
        A[:, dv, dv] = -2 * DRI_ZETA * DRI_OMEGA
        A[:, dv, :2 * NDOF] += A[:, body_v, :2 * NDOF]
        B[:, dv, :] = B[:, body_v, :]
        B[:, dv, 0] += 1.0
    return A, B


def discretise(A: np.ndarray, B: np.ndarray, h: float, substeps: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Exact propagators (N, NX, NCOL) over ``h`` and over ``h / substeps`` for
    x' = A x + B [a0(t), F_seat, F_leg(t)], a0 and F_leg linear in time, F_seat constant.

    Columns: x (NX), a0 at the start, F_seat, F_leg at the start, and the
    changes of a0 and F_leg over the *full* step h (so a sub-step receives
    the full-step change and advances it by 1/substeps).  One matrix
    exponential over the sub-step, squared up to the full step (Van Loan).
    """
    n = A.shape[0]
    # augmented state: x, a0, F_seat, F_leg, ramp_a, slope_a, ramp_leg, slope_leg
    a0_, fseat_, fleg_, ramp_a, slope_a, ramp_leg, slope_leg = range(NX, NX + 7)
    M = np.zeros((n, NX + 7, NX + 7))
    M[:, :NX, :NX] = A
    M[:, :NX, a0_] = B[:, :, 0]
    M[:, :NX, fseat_] = B[:, :, 1]
    M[:, :NX, fleg_] = B[:, :, 2]
    M[:, :NX, ramp_a] = B[:, :, 0]
    M[:, ramp_a, slope_a] = 1.0 / h
    M[:, :NX, ramp_leg] = B[:, :, 2]
    M[:, ramp_leg, slope_leg] = 1.0 / h
    cols = [*range(NX), a0_, fseat_, fleg_, slope_a, slope_leg]
    if substeps < 1 or substeps & (substeps - 1):
        raise ValueError(f"substeps must be a power of 2, got {substeps}")
    # small matrices: BLAS threads only add overhead (and contention with a trainer's threads)
    with _blas_controller().limit(limits=1, user_api="blas"):
        E_sub = expm(M * (h / substeps))
        E = E_sub
        k = substeps
        while k > 1:
            E = E @ E
            k //= 2
    return (np.ascontiguousarray(E[:, :NX, cols]), np.ascontiguousarray(E_sub[:, :NX, cols]))


@functools.cache
def _blas_controller() -> ThreadpoolController:
    """The process's BLAS thread pools (threadpoolctl), found once."""
    return ThreadpoolController()


def _dedupe_rows(p: SimParams):
    """Indices of unique parameter rows that shape A and B, and the inverse map."""
    cols = [p.m_head, p.m_thorax, p.m_abdomen, p.m_pelvis, p.m_thigh, p.m_calf_foot, p.equipment_kg,
            p.equipment_thorax_fraction, p.thigh_pelvis_fraction, p.seat_mass_kg, p.k_cervical, p.c_cervical, p.k_thoracic,
            p.c_thoracic, p.k_lumbar, p.c_lumbar, p.k_buttocks, p.c_buttocks, p.k_boot, p.c_boot,
            p.leg_coupled, p.leg_sliding, p.leg_exact, p.leg_count, p.thigh_length_m, p.shank_length_m, p.thigh_angle_rad,
            p.knee_angle_rad, p.hip_damping, p.knee_damping, p.end_stop_k, p.end_stop_c, p.absorber_kind,
            p.mr_viscous]
    if np.any(p.suspension_stiffness_N_per_m > 0):     # the spring shapes the ride propagators
        cols.append(p.suspension_stiffness_N_per_m)
    key = np.stack(cols, axis=1)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return first, inverse.ravel()


def build_model(params: SimParams, dt: float = DEFAULT_DT) -> SimModel:
    """Precompute the propagators of every system for control step ``dt`` (s)."""
    dt = finite_number("dt", dt)
    if not 1e-6 <= dt <= 0.01:
        raise ValueError(f"dt must be between 1e-6 and 0.01 s, got {dt!r}")
    p, param_rows = _packed(params)
    m = masses(p)
    static = np.stack([m[:, HEAD], m[:, :THORAX + 1].sum(1), m[:, :ABDOMEN + 1].sum(1),
                       m[:, :PELVIS + 1].sum(1)], axis=1) * G
    absorber_static = (m[:, :PELVIS + 1].sum(1) + m[:, SEAT]) * G
    geo = leg_mod.geometry(p)
    k0, c0 = leg_mod.leg_linearisation(geo)
    is_mrea = p.absorber_kind > 0.5
    mr_visc = np.where(is_mrea, p.mr_viscous, 0.0)

    first, inverse = _dedupe_rows(p)
    sub = p.select(first)
    props = {}
    for contact in (False, True):
        A, B = linear_system(sub, k0[first], c0[first], mr_visc[first], contact)
        props[contact] = discretise(A, B, dt, FINE_SUBSTEPS)
    ride = None
    if np.any(p.suspension_stiffness_N_per_m > 0):
        A, B = linear_system(sub, k0[first], c0[first], mr_visc[first], False, ride=True)
        ride = discretise(A, B, dt, FINE_SUBSTEPS)
    prop = np.ascontiguousarray(props[False][0][inverse])
    vs_row = np.ascontiguousarray(prop[:, VS, :])
    any_lag = bool(np.any(is_mrea & (p.mr_lag_s > 0)))
    k = p.pulse_table.shape[1]
    model = SimModel(p, dt, m, static, absorber_static, geo, k0, c0, mr_visc, is_mrea,
                     prop, vs_row, inverse, props[True][0], props[False][1], props[True][1], any_lag,
                     np.ascontiguousarray(p.pulse_table).ravel(), np.arange(p.n) * k, param_rows)
    if ride is not None:
        model.any_suspension = True
        model.prop_ride_u, model.prop_fine_ride_u = ride
    model.any_offstate = bool(np.any(is_mrea & (p.mr_offstate_yield_N > 0)))
    model.row_constants = _make_row_constants(model)
    return model


#: Rows of :attr:`SimModel.row_constants`: the spinal elements' stiffnesses and dampings (cervical, thoracic,
#: lumbar), the static loads (cervical, thoracic, lumbar, buttocks), the masses (batch last copies for the
#: step's outputs); the device limit's c0 (MR viscous term), fmax, -fmax, -c0; the seat force (weight), the
#: stroke limit and its negative, the end-stop's spring and damper, the buttocks' spring and damper; and, for the
#: end-stop sub-steps (:func:`_fine_steps`), a block of _R_BLOCK rows per fine propagator, free and engaged:
#: [bvs, -bvs, c0 bvs, 1 - c0 bvs, seat force (with the stop's preload when engaged)], bvs being the stroke
#: rate's response to the seat force over a sub-step.
_R_K3, _R_C3, _R_STATIC, _R_M = slice(0, 3), slice(3, 6), slice(6, 10), slice(10, 16)
(_R_K_CERVICAL, _R_K_LUMBAR, _R_C_CERVICAL, _R_C_LUMBAR, _R_STATIC_LUMBAR, _R_M_HEAD, _R_M_SEAT) = (
    0, 2, 3, 5, 8, 10 + HEAD, 10 + SEAT)
(_R_C0, _R_FMAX, _R_NEG_FMAX, _R_NEG_C0, _R_W, _R_LIMIT, _R_NEG_LIMIT, _R_K_ES, _R_C_ES, _R_KB, _R_CB) = range(16, 27)
_R_BLOCK = 5
_R_FREE, _R_ENGAGED = 27, 27 + _R_BLOCK
#: the flight suspension: a block for the ride propagator (fine, as the two above), then whether the system
#: has a spring (1/0), its ride travel and its negative, stiffness, preload and the force it holds beyond the travel
_R_RIDE = 27 + 2 * _R_BLOCK
_R_HAS_SUSP, _R_TRAVEL, _R_NEG_TRAVEL, _R_K_SUSP, _R_PRELOAD, _R_SUSP_HELD = range(_R_RIDE + _R_BLOCK,
                                                                                 _R_RIDE + _R_BLOCK + 6)
_R_ROWS = _R_RIDE + _R_BLOCK + 6
_R_DIVISORS = np.array([_R_FREE + 1, _R_FREE + 3, _R_ENGAGED + 1, _R_ENGAGED + 3])   # -bvs and 1 - c0 bvs


def _make_row_constants(model: SimModel) -> np.ndarray:
    """The model's :attr:`~SimModel.row_constants` (see the ``_R_*`` rows), from its rows."""
    p = model.params
    rc = np.empty((_R_ROWS, model.n))
    rc[_R_K3] = [p.k_cervical, p.k_thoracic, p.k_lumbar]
    rc[_R_C3] = [p.c_cervical, p.c_thoracic, p.c_lumbar]
    rc[_R_STATIC] = model.static_load_N.T
    rc[_R_M] = model.masses.T
    c0 = model.mr_viscous
    fmax = np.where(model.is_mrea, p.mr_max_force_N, np.inf)
    rc[_R_C0], rc[_R_FMAX], rc[_R_NEG_FMAX], rc[_R_NEG_C0] = c0, fmax, -fmax, -c0
    w = -model.absorber_static_N
    limit = p.stroke_limit_m
    rc[_R_W], rc[_R_LIMIT], rc[_R_NEG_LIMIT] = w, limit, -limit
    rc[_R_K_ES], rc[_R_C_ES], rc[_R_KB], rc[_R_CB] = p.end_stop_k, p.end_stop_c, p.k_buttocks, p.c_buttocks
    u = model.unique_index
    has, preload, held = suspension_forces(model)
    travel = p.suspension_travel_m
    rc[_R_HAS_SUSP], rc[_R_TRAVEL], rc[_R_NEG_TRAVEL] = has, travel, -travel
    rc[_R_K_SUSP], rc[_R_PRELOAD], rc[_R_SUSP_HELD] = p.suspension_stiffness_N_per_m, preload, held
    # a suspended system's seat force carries the spring's held force beyond the travel (free, engaged) and its
    # preload within it (ride); the others' are the crash-only model's, bit for bit
    w_free = np.where(has, w + held, w)
    ride_props = model.prop_fine_u if model.prop_fine_ride_u is None else model.prop_fine_ride_u
    for start, props, seat_force in ((_R_FREE, model.prop_fine_u, w_free),
                                     (_R_ENGAGED, model.prop_fine_contact_u,
                                      np.where(has, w_free - p.end_stop_k * limit, w - p.end_stop_k * limit)),
                                     (_R_RIDE, ride_props, np.where(has, w + preload, w))):
        bvs = props[u, VS, COL_FSEAT]
        k = c0 * bvs
        rc[start:start + _R_BLOCK] = [bvs, -bvs, k, 1.0 - k, seat_force]
    return rc


def suspension_forces(model: SimModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The flight suspension of each system: whether it has a spring (bool (N,)), the spring's preload at
    the ride position (N, ``suspension_preload_fraction`` of the static weight on the seat's absorber) and the
    force it holds beyond the ride travel (preload + stiffness x travel); 0 without a spring."""
    p = model.params
    has = p.suspension_stiffness_N_per_m > 0
    preload = np.where(has, p.suspension_preload_fraction * model.absorber_static_N, 0.0)
    held = np.where(has, preload + p.suspension_stiffness_N_per_m * p.suspension_travel_m, 0.0)
    return has, preload, held


def suspension_force_N(model: SimModel, stroke_m) -> np.ndarray:
    """The suspension spring's force on the seat (N, upward, (N,)) at stroke ``stroke_m`` (N,): preload plus
    stiffness x stroke within the ride travel (above the ride position too), held beyond it; 0 without one."""
    p = model.params
    has, preload, held = suspension_forces(model)
    s = np.asarray(stroke_m, dtype=float)
    return np.where(has, np.where(s <= p.suspension_travel_m, preload + p.suspension_stiffness_N_per_m * s, held),
                    0.0)


def _row_constants(model: SimModel) -> np.ndarray:
    """:attr:`SimModel.row_constants`, made on first use for a model that :func:`build_model` did not make."""
    if model.row_constants is None:
        model.row_constants = _make_row_constants(model)
    return model.row_constants


def _packed(p: SimParams) -> tuple[SimParams, np.ndarray]:
    """A copy of ``p`` whose numeric (N,) fields are the rows of one (F, N) array, also returned: a reset then
    copies a system's parameters in one operation (:func:`crashseat_env.physics.rows.update_systems_from`).  The pulse
    table is copied too, so that the resets, which write the model's in place, leave the caller's ``p`` as it was."""
    rows = np.empty((len(_NUMERIC_PARAM_FIELDS), p.n))
    for j, name in enumerate(_NUMERIC_PARAM_FIELDS):
        rows[j] = getattr(p, name)
    return dataclasses.replace(p, pulse_table=np.array(p.pulse_table, order="C"),
                               **{name: rows[j] for j, name in enumerate(_NUMERIC_PARAM_FIELDS)}), rows


def _is_packed(model: SimModel) -> bool:
    """Whether the model's parameters are still the views :func:`_packed` made (its first and last field tell)."""
    rows, p = model.param_rows, model.params
    return rows is not None and getattr(p, _NUMERIC_PARAM_FIELDS[0]).base is rows \
        and getattr(p, _NUMERIC_PARAM_FIELDS[-1]).base is rows


def initial_state(model: SimModel) -> SimState:
    """The 1 g static equilibrium: every body at rest relative to the floor, t = 0."""
    n = model.n
    z = np.zeros(n)
    p = model.params
    return SimState(np.zeros((NX, n)).T, z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(),
                    pulse_accel(z, p.pulse_table, p.pulse_table_dt_s), -p.pulse_dv_mps.copy(),
                    model.leg_geometry.horiz_m.copy(), 0)


def reset_systems(model: SimModel, state: SimState, mask: np.ndarray) -> SimState:
    """Return ``state`` with the systems in boolean ``mask`` put back to the 1 g equilibrium."""
    mask = np.asarray(mask)
    if mask.dtype != np.bool_ or mask.shape != (model.n,):
        raise ValueError(f"reset mask must be a bool array of shape ({model.n},), got dtype {mask.dtype} "
                         f"shape {mask.shape}")
    idx = np.nonzero(mask)[0]
    p = model.params
    x = state.x.copy(order="K")             # (N, NX) view of a batch-last array: the copy keeps that layout
    x[idx] = 0.0
    def pick(name, fresh=0.0):
        out = getattr(state, name).copy()
        out[idx] = fresh
        return out
    t0 = np.zeros(idx.size)
    # at t = 0 only the tables' first two samples are read: the same arithmetic as on the whole tables
    floor_acc = pulse_accel(t0, p.pulse_table[idx, :2], p.pulse_table_dt_s[idx])
    return SimState(x, pick("t"), pick("mr_force_N"), pick("leg_force_N"), pick("leg_residual_prev_N"),
                    pick("ea_yield_energy_J"), pick("ea_viscous_energy_J"), pick("floor_acc_mps2", floor_acc),
                    pick("floor_vel_mps", -p.pulse_dv_mps[idx]), pick("foot_x_m", model.leg_geometry.horiz_m[idx]),
                    state.step_count)


def reset_system_rows(model: SimModel, state: SimState, idx) -> None:
    """Put systems ``idx`` (indices) of ``state`` back to the 1 g equilibrium **in place**: their rows become
    :func:`reset_systems`'s, the others are not touched.  For a state whose arrays the caller owns (the env's:
    every step makes new ones); O(len(idx)) where :func:`reset_systems` copies every array."""
    idx = np.atleast_1d(np.asarray(idx, dtype=np.intp))
    if idx.size == 0:
        return
    p = model.params
    state.x[idx] = 0.0
    for name in ("t", "mr_force_N", "leg_force_N", "leg_residual_prev_N", "ea_yield_energy_J",
                 "ea_viscous_energy_J"):
        getattr(state, name)[idx] = 0.0
    # at t = 0 only the tables' first two samples are read: the same arithmetic as on the whole tables
    state.floor_acc_mps2[idx] = pulse_accel(np.zeros(idx.size), p.pulse_table[idx, :2], p.pulse_table_dt_s[idx])
    state.floor_vel_mps[idx] = -p.pulse_dv_mps[idx]
    state.foot_x_m[idx] = model.leg_geometry.horiz_m[idx]


def restart_rows(model: SimModel, state: SimState, rows) -> tuple[SimState, StepOutputs]:
    """Start systems ``rows`` (indices) of ``state`` again: :func:`reset_system_rows` (in place), then their state and
    first outputs, ``(state_rows(state, rows), initial_outputs(model, state, rows))``: what an autoreset observes.
    The reference of ``crashseat_env.physics.kernel.restart_rows`` (compiled, the same arrays)."""
    reset_system_rows(model, state, rows)
    rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
    return state_rows(state, rows), initial_outputs(model, state, rows)


def _capacity(model: SimModel, state: SimState, force_cmd, h_total: float):
    """Coulomb capacity over the step and the new MR yield force (first-order lag, exact average)."""
    p = model.params
    cmd = np.minimum(np.maximum(force_cmd, 0.0), p.mr_max_force_N)
    if model.any_lag:
        lag = p.mr_lag_s
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            decay = np.where(lag > 0, np.exp(-h_total / np.where(lag > 0, lag, 1.0)), 0.0)
            avg_gap = np.where(lag > 0, lag / h_total * (1.0 - decay), 0.0)
        gap = state.mr_force_N - cmd
        mr_avg = cmd + gap * avg_gap
        mr_new = cmd + gap * decay
    else:
        mr_avg = mr_new = cmd
    cap = np.where(model.is_mrea, mr_avg, p.flea_load_N)
    cmd_report = np.where(model.is_mrea, cmd, p.flea_load_N) if model.any_lag else cap   # equal without lag
    return cap, mr_new, cmd_report


def limit_law(f, f_req, k, denom, fmax, neg_fmax, neg_c0, v0, minimum=np.minimum, maximum=np.maximum):
    """The device limit, the one place its law is written: the Coulomb part ``f`` clipped so that the delivered
    force (Coulomb + ``c0`` x stroke rate) stays within +-``fmax`` at the end of the step and at its start.

    ``f_req`` is the force that would stop the stroke at the end of the step, ``k`` is ``c0 bvs`` (``bvs`` the
    stroke rate's response to the seat force over the step) and ``denom`` is ``1 - k``, so the end-of-step force
    is ``f + k (f_req - f)``; ``v0`` is the relative seat velocity at the start (the stroke rate is ``-v0``), and
    ``neg_fmax``, ``neg_c0`` are ``-fmax``, ``-c0``.  Arrays or floats: ``minimum`` and ``maximum`` are NumPy's
    (or, for floats, :func:`_fmin` and :func:`_fmax`, the same results: the second operand of a tie, a NaN of
    either).  Where the viscous part alone would exceed ``fmax`` the Coulomb part turns negative and the device
    delivers the cap; passive rows carry ``c0 = 0`` and ``fmax = inf`` and are left as they are.  The compiled
    step's twin is ``crashseat_env.physics.kernel.device_limit_scalar``, the same operations (tests/test_kernel.py)."""
    kf = k * f_req
    hi = minimum((fmax - kf) / denom, fmax - neg_c0 * v0)
    lo = maximum((neg_fmax - kf) / denom, neg_fmax - neg_c0 * v0)
    return minimum(maximum(f, lo), hi)


def _fmin(a, b):
    """``np.minimum`` of two floats: the second operand of a tie, a NaN of either."""
    return a if a < b or a != a else b


def _fmax(a, b):
    """``np.maximum`` of two floats: the second operand of a tie, a NaN of either."""
    return a if a > b or a != a else b


def device_limit(f_coulomb, f_req, bvs, c0, fmax, rate0):
    """The Coulomb part, clipped so that the delivered device force (Coulomb + ``c0`` x stroke rate) stays
    within +-``fmax`` at the start of the step (stroke rate ``rate0``) and at its end: :func:`limit_law`
    (``c0 * rate0`` as ``-c0 * -rate0``, exact)."""
    k = c0 * bvs
    return limit_law(f_coulomb, f_req, k, 1.0 - k, fmax, -fmax, -c0, -rate0)


def _exact_step(A, z, cap, bvs, c0=None, fmax=None, limits=None, out=None):
    """One exact step of a batch (batch last) with the absorber's Coulomb force chosen to stop the stroke,
    within ``cap`` and, given ``c0`` and ``fmax``, within the device limit (:func:`device_limit`).

    ``A`` (NCOL, NX, n) is each system's propagator, ``z`` (NCOL, n) the state and inputs with the constant seat
    force only in ``COL_FSEAT``, and ``bvs`` (n,) the stroke rate's response to the seat force, ``A[COL_FSEAT, VS]``.
    The product is taken once; the clipped absorber force is then added through its column, so that each
    system's arithmetic is independent of the batch it is in.  Returns the end state (NX, n) and the force.
    ``A`` may also be ``(A_free, A_engaged, engaged)``, two propagators and a mask (n,): each system then
    takes the product and the force column of its own (:func:`_product`).

    A caller that takes many steps with the same systems (:func:`_fine_steps`) passes their constants in
    ``limits``, ``(-bvs, -cap, c0 * bvs, 1 - c0 * bvs, [fmax, -fmax] (2, n), -c0)``, and ``out``, ``(state
    (NX, n), force (n,))``, C-contiguous arrays that receive the results.  Neither changes the arithmetic:
    it is that of :func:`device_limit` (with ``-(a / b)`` as ``a / -b``, both exact): :func:`limit_law`.
    A seventh item of ``limits``, a list of per-system tuples (:func:`_exact_step_scalar`), takes the forces of a
    few systems in Python floats, with the same results.
    """
    if limits is not None and len(limits) > 6:
        done = _exact_step_scalar(A, z, limits[6], out)
        if done is not None:
            return done
        limits = limits[:6]                 # a force is not finite: the array path, which propagates it
    if limits is None:
        neg_bvs, neg_cap = -bvs, -cap
        if c0 is not None:
            k = c0 * bvs
            limits = (neg_bvs, neg_cap, k, 1.0 - k, np.stack([fmax, -fmax]), -c0)
    else:
        neg_bvs, neg_cap = limits[:2]
    xn, f_abs = (None, None) if out is None else out
    xn, column = _product(A, z, xn)
    f_req = np.divide(xn[VS], neg_bvs)      # the Coulomb force that would stop the stroke at the end of the step
    f_abs = np.maximum(f_req, neg_cap, out=f_abs)
    np.minimum(f_abs, cap, out=f_abs)
    if c0 is not None:                      # the device limit (limit_law), its constants from ``limits``
        k, denom, pm_fmax, neg_c0 = limits[2:]
        f_abs[...] = limit_law(f_abs, f_req, k, denom, pm_fmax[0], pm_fmax[1], neg_c0, z[VS])
    kick = column * f_abs
    xn += kick
    # sticking: the stroke rate is exactly 0; a seat that was already stuck keeps its stroke
    stuck = f_abs == f_req
    if np.count_nonzero(stuck):
        np.copyto(xn[VS], 0.0, where=stuck)
        keep_stroke = stuck & (z[VS] == 0.0)
        if np.count_nonzero(keep_stroke):
            np.copyto(xn[SEAT], z[SEAT], where=keep_stroke)
    return xn, f_abs


def _product(A, z, out=None):
    """The propagation ``A z`` of each system (NX, n), into ``out`` when given, and the seat force's column
    of its propagator (NX, n).  ``A`` is (NCOL, NX, n), or ``(A_free, A_engaged, engaged)``: each system then
    takes its engaged propagator where ``engaged``, from two products (each system's arithmetic is that of
    its propagator alone, and one product costs less than gathering the propagators of a mixed batch)."""
    if isinstance(A, tuple):
        if len(A) == 5:                     # (A_free, A_engaged, engaged, A_ride, ride): the suspension's
            A, A_engaged, engaged, A_ride, ride = A
            xn, column = _product((A, A_engaged, engaged), z, out)
            np.copyto(xn, _einsum("jin,jn->in", A_ride, z), where=ride)
            return xn, np.where(ride, A_ride[COL_FSEAT], column)
        A, A_engaged, engaged = A
        xn = _einsum("jin,jn->in", A, z) if out is None else _einsum("jin,jn->in", A, z, out=out)
        np.copyto(xn, _einsum("jin,jn->in", A_engaged, z), where=engaged)
        return xn, np.where(engaged, A_engaged[COL_FSEAT], A[COL_FSEAT])
    xn = _einsum("jin,jn->in", A, z) if out is None else _einsum("jin,jn->in", A, z, out=out)
    return xn, A[COL_FSEAT]


def _exact_step_scalar(A, z, consts, out):
    """:func:`_exact_step` with the device limit for a few systems, the forces taken in Python floats.

    ``consts`` holds per system ``(-bvs, -cap, cap, c0 bvs, 1 - c0 bvs, fmax, -fmax, -c0)``, ``out`` the
    arrays that receive the state and the force.  Each operation is the array path's, in IEEE double
    arithmetic as numpy's, and ``np.maximum(a, b)`` / ``np.minimum(a, b)`` are ``a if a > b else b`` /
    ``a if a < b else b`` (numpy returns the second operand of a tie, and a NaN of either: here a NaN can only
    be the second, as ``a`` is checked finite); the device limit is :func:`limit_law` with :func:`_fmin` and
    :func:`_fmax`.  Returns None, having written only the product into the state, if the force that would stop
    the stroke is not finite (the caller then takes the array path)."""
    xn, f_abs = out
    xn, column = _product(A, z, xn)
    forces = []
    stuck = None
    for i, (x_vs, v0, (neg_bvs, neg_cap, cap, k, denom, fmax, neg_fmax, neg_c0)) in enumerate(
            zip(xn[VS].tolist(), z[VS].tolist(), consts)):
        f_req = x_vs / neg_bvs
        if f_req - f_req != 0.0:            # inf or nan
            return None
        # np.maximum / np.minimum, not max / min (those keep the first operand of a tie: -0.0 against 0.0)
        f = f_req if f_req > neg_cap else neg_cap  # noqa: FURB136
        f = f if f < cap else cap  # noqa: FURB136
        f = limit_law(f, f_req, k, denom, fmax, neg_fmax, neg_c0, v0, _fmin, _fmax)
        if f == f_req:
            stuck = [] if stuck is None else stuck
            stuck.append((i, v0))
        forces.append(f)
    f_abs[:] = forces
    kick = column * f_abs
    xn += kick
    if stuck is not None:                   # sticking: see _exact_step
        for i, v0 in stuck:
            xn[VS, i] = 0.0
            if v0 == 0.0:
                xn[SEAT, i] = z[SEAT, i]
    return xn, f_abs


def check_command(force_cmd, n) -> np.ndarray:
    """Force commands as a float array (n,) (a scalar or an (n, 1) array is accepted), or a ``ValueError``."""
    if force_cmd is None:
        return np.zeros(n)
    if np.iscomplexobj(force_cmd):
        raise ValueError(f"force_cmd must be real, got a complex value {np.ravel(force_cmd)[:1]!r}")
    try:
        cmd = np.asarray(force_cmd, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"force_cmd must be numeric, got {force_cmd!r}") from None
    if cmd.ndim == 0:
        cmd = np.full(n, float(cmd))
    elif cmd.shape == (n, 1):
        cmd = cmd[:, 0]
    elif cmd.shape != (n,):
        raise ValueError(f"force_cmd must have shape ({n},) (or ({n}, 1) or a scalar), got {cmd.shape}")
    if not np.isfinite(cmd).all():
        i = int(np.argmax(~np.isfinite(cmd)))
        raise ValueError(f"force_cmd must be finite, got {cmd[i]!r} (system {i})")
    return cmd


def offstate_command(model: SimModel, force_cmd: np.ndarray) -> np.ndarray:
    """The commands with each MREA's floored at its off-state yield force ``mr_offstate_yield_N``: the device
    yields at no less than that at 0 command (the field-off yield stress and seal friction; passive rows as given).
    Called by the steps only when ``model.any_offstate``, so a model without one keeps its arithmetic bit for bit."""
    return np.where(model.is_mrea, np.maximum(force_cmd, model.params.mr_offstate_yield_N), force_cmd)


def _hot_arrays(model: SimModel) -> dict:
    """Batch-last copies of the step's per-system arrays, built on the first step.

    ``A`` (NCOL, NX, N) is each system's active propagator, transposed so that the batch is the
    contiguous axis; a system resting on the end-stop at the start of a step carries its engaged
    propagator there (``contact``), with the stop's preload in its constant seat force ``fconst``. Rows change only
    when a system's region (free, engaged, ride) changes, or after :func:`crashseat_env.physics.rows.update_systems`
    gave it new propagators: that marks it ``stale`` and the next step sets it with the others. ``offsets`` (NCOL, NX,
    1) are where each row's entries start in ``A``'s buffer (:func:`_hot_set_rows`). The compiled step
    (``crashseat_env.physics.kernel``), which reads the propagators as blocks and not ``A``, sets
    the other arrays of the rows it changes and marks them ``behind`` in ``A``: this step sets them first.
    """
    hot = model._hot
    if not hot:
        n = model.n
        hot["A"] = np.ascontiguousarray(model.prop.transpose(2, 1, 0))
        hot["offsets"] = (np.arange(NCOL * NX, dtype=np.intp) * n).reshape(NCOL, NX, 1)
        hot["stale"] = np.zeros(n, dtype=bool)
        hot["behind"] = np.zeros(n, dtype=bool)     # rows whose ``A`` the compiled step left as it was
        hot["bvs"] = hot["A"][COL_FSEAT, VS].copy()      # the stroke rate's response to the seat force
        hot["w_abs"] = -model.absorber_static_N
        hot["fconst"] = hot["w_abs"].copy()
        hot["contact"] = np.zeros(n, dtype=bool)
        hot["ride"] = np.zeros(n, dtype=bool)    # within the flight suspension's ride travel
        _hot_set_coefficients(model, hot, slice(None))
    return hot


def _hot_set_coefficients(model: SimModel, hot: dict, rows) -> None:
    """Batch-last output coefficients (spinal elements stacked, static loads, masses) and the device limit's
    (MR viscous term, force cap; passive rows have neither): views of the model's row constants, which
    :func:`crashseat_env.physics.rows.update_systems_from` copies with the rows; only the batch-wide flag is
    refreshed here."""
    rc = _row_constants(model)
    if "k3" not in hot:
        hot["k3"], hot["c3"], hot["static"], hot["m"] = rc[_R_K3], rc[_R_C3], rc[_R_STATIC], rc[_R_M]
        hot["c0"], hot["fmax"] = rc[_R_C0], rc[_R_FMAX]
    hot["any_viscous"] = bool(np.any(hot["c0"] > 0))


def _hot_set_rows(model: SimModel, hot: dict, rows: np.ndarray, contact: np.ndarray, ride=None) -> None:
    """Give systems ``rows`` their free (``contact`` False) or engaged propagator in ``hot``, or, where ``ride``
    (the flight suspension's ride travel), their ride propagator; the rows are no longer ``stale``."""
    p = model.params
    P = model.prop[rows]
    if contact.any():
        P[contact] = model.prop_contact_u[model.unique_index[rows[contact]]]
    if ride is not None and ride.any():
        P[ride] = model.prop_ride_u[model.unique_index[rows[ride]]]
    # one 1-D scatter through the flat buffer (an index on A's last axis costs about twice as much)
    hot["A"].reshape(-1)[(hot["offsets"] + rows).ravel()] = P.transpose(2, 1, 0).ravel()
    hot["bvs"][rows] = P[:, VS, COL_FSEAT]
    w = -model.absorber_static_N[rows]
    hot["w_abs"][rows] = w
    if model.any_suspension:                # the seat forces of the three regions (_make_row_constants)
        rc = _row_constants(model)[:, rows]
        force = np.where(contact, rc[_R_ENGAGED + 4], rc[_R_FREE + 4])
        hot["fconst"][rows] = force if ride is None else np.where(ride, rc[_R_RIDE + 4], force)
    else:
        hot["fconst"][rows] = np.where(contact, w - p.end_stop_k[rows] * p.stroke_limit_m[rows], w)
    hot["contact"][rows] = contact
    hot["ride"][rows] = False if ride is None else ride
    hot["stale"][rows] = False
    hot["behind"][rows] = False


def step(model: SimModel, state: SimState, force_cmd=None) -> tuple[SimState, StepOutputs]:
    """Advance every system by ``model.dt`` under MREA force commands ``force_cmd`` (N,) in newtons.

    Commands are clipped to [0, mr_max_force_N] and realised semi-actively: the yield force follows the
    clipped command, and the delivered force (yield plus the viscous term) is held within
    +-mr_max_force_N (:func:`device_limit`); passive systems ignore commands.  Raises :class:`NonFiniteStateError` if a
    state stops being finite.
    """
    p = model.params
    n, h = model.n, model.dt
    if state.x.shape != (n, NX):
        raise ValueError(f"state has {state.x.shape[0]} systems but the model has {n}; "
                         "use the state from initial_state(model)")
    force_cmd = check_command(force_cmd, n)
    if model.any_offstate:
        force_cmd = offstate_command(model, force_cmd)
    t = state.t
    xt = state.x.T                          # (NX, N), batch last
    if not xt.flags.c_contiguous:
        xt = np.ascontiguousarray(xt)
    if not np.isfinite(t.sum()):
        _raise_non_finite(model, state, np.where(np.isfinite(t)[:, None], state.x, np.nan))
    cap, mr_new, cmd_report = _capacity(model, state, force_cmd, h)
    hot = _hot_arrays(model)
    limit = p.stroke_limit_m
    stroke0 = -xt[SEAT]
    start_contact = stroke0 > limit
    suspension = model.any_suspension
    if suspension:                          # systems within the ride travel take their ride propagator
        rc_s = _row_constants(model)
        has_susp, travel = rc_s[_R_HAS_SUSP] > 0, rc_s[_R_TRAVEL]
        start_ride = has_susp & (stroke0 <= travel)
        changed = (start_contact != hot["contact"]) | (start_ride != hot["ride"]) | hot["stale"] | hot["behind"]
        if changed.any():
            rows = np.nonzero(changed)[0]
            _hot_set_rows(model, hot, rows, start_contact[rows], start_ride[rows])
    else:
        changed = (start_contact != hot["contact"]) | hot["stale"] | hot["behind"]
        if changed.any():
            rows = np.nonzero(changed)[0]
            _hot_set_rows(model, hot, rows, start_contact[rows])
    # z = [x, a0, F_seat, F_leg remainder, a1 - a0, its change], batch last
    z = np.empty((NCOL, n))
    z[:NX] = xt
    a0 = state.floor_acc_mps2
    z[COL_A0] = a0
    t_new = t + h
    a1 = _floor_accel(model, t_new)
    np.subtract(a1, a0, out=z[COL_DA0])
    delta = xt[FOOT] - xt[PELVIS]
    ddelta = xt[NDOF + FOOT] - xt[NDOF + PELVIS]
    delta *= model.leg_k0
    ddelta *= model.leg_c0
    delta += ddelta
    fleg_res = z[COL_FLEG]
    np.subtract(state.leg_force_N, delta, out=fleg_res)
    # the leg's remainder is extrapolated linearly from the previous step (0 at the 1 g start)
    np.subtract(fleg_res, state.leg_residual_prev_N, out=z[COL_DFLEG])
    # one exact step with the absorber's Coulomb force chosen to stop the stroke, within cap:
    # the seat's velocity row gives the force that would stop it; the clipped force then enters
    # the full propagation once (systems resting on the stop take their engaged propagator)
    # (the product is taken with the constant seat force only, and the absorber's force column added
    # after it: each system's arithmetic is then independent of the batch it is in)
    z[COL_FSEAT] = hot["fconst"]
    viscous = hot["any_viscous"]
    if viscous:
        rc, bvs = _row_constants(model), hot["bvs"]
        k = hot["c0"] * bvs
        limits = (-bvs, -cap, k, 1.0 - k, rc[_R_FMAX:_R_NEG_FMAX + 1], rc[_R_NEG_C0])
        xnt, f_abs = _exact_step(hot["A"], z, cap, bvs, hot["c0"], hot["fmax"], limits)
    else:
        xnt, f_abs = _exact_step(hot["A"], z, cap, hot["bvs"])
    rate0 = -xt[VS]
    stroke1 = -xnt[SEAT]
    ea_work = f_abs * (stroke1 - stroke0)
    visc_work = (0.5 * h) * hot["c0"] * (rate0 * rate0 + xnt[VS] * xnt[VS]) if viscous else 0.0
    # steps that enter or leave the stop (a resting system that would leave it, a free one that
    # would enter it) are re-run in sub-steps
    involved = start_contact ^ (stroke1 > limit)
    if suspension:                          # and steps that enter or leave the ride travel
        involved |= start_ride ^ (has_susp & (stroke1 <= travel))
    impact = np.zeros(n)
    sub_max = None
    engaged = start_contact * h             # a system resting on the stop has it engaged all step
    f_mean = f_abs                          # the Coulomb force is constant over a step that is not re-run
    if involved.any():
        idx = np.nonzero(involved)[0]
        xs, fa_mean, fa_end, ea_w, v_w, imp, maxima, eng = _fine_steps(model, idx, z, a1[idx], cap[idx])
        xnt[:, idx] = xs
        # the force reported with the end-of-step state is the one acting then (the last sub-step's); its
        # step average (impulse / dt) can have the other sign when the stroke rate reverses within the step
        f_mean = f_abs.copy()
        f_mean[idx] = fa_mean
        f_abs[idx] = fa_end
        ea_work[idx] = ea_w
        if viscous:
            visc_work[idx] = v_w
        impact[idx] = imp
        engaged[idx] = eng
        sub_max = (idx, maxima)
    xn = xnt.T
    g = model.leg_geometry
    if g._all_exact_held:                   # the foot does not move: X stays as it is
        leg_force = leg_mod.held_force(g, xnt[FOOT] - xnt[PELVIS], xnt[NDOF + FOOT] - xnt[NDOF + PELVIS],
                                       state.foot_x_m)
        foot_x = state.foot_x_m.copy()
    else:
        leg = leg_mod.response(g, xnt[FOOT] - xnt[PELVIS], xnt[NDOF + FOOT] - xnt[NDOF + PELVIS],
                               state.foot_x_m, energy=False)
        leg_force = leg.force_N
        foot_x = state.foot_x_m + h * leg.foot_rate_mps
    new_state = SimState(xn, t_new, mr_new, leg_force, fleg_res, state.ea_yield_energy_J + ea_work,
                         state.ea_viscous_energy_J + visc_work, a1,
                         state.floor_vel_mps + 0.5 * h * (a0 + a1), foot_x, state.step_count + 1)
    if not np.isfinite(xnt.sum() + leg_force.sum() + new_state.ea_yield_energy_J.sum()
                       + new_state.ea_viscous_energy_J.sum() + foot_x.sum()
                       + new_state.floor_vel_mps.sum() + mr_new.sum() + state.mr_force_N.sum()):
        extra = np.stack([leg_force, new_state.ea_yield_energy_J, new_state.ea_viscous_energy_J, new_state.foot_x_m,
                          new_state.floor_vel_mps, mr_new, state.mr_force_N], axis=1)
        _raise_non_finite(model, state, np.concatenate([xn, extra], axis=1))
    return new_state, _outputs(model, new_state, f_abs, cmd_report, impact, sub_max, f_mean, engaged)


def _floor_accel(model: SimModel, t: np.ndarray) -> np.ndarray:
    p = model.params
    return pulse_accel(t, p.pulse_table, p.pulse_table_dt_s, model.pulse_flat, model.pulse_row_offset)


def _fine_steps(model, idx, z, a1, cap):
    """Re-run one step for systems ``idx`` entering or leaving the end-stop in FINE_SUBSTEPS sub-steps.

    ``z`` (NCOL, N) is the step's state and inputs of every system (batch last, as in :func:`step`), ``a1`` and
    ``cap`` (m,) the floor acceleration at the end of the step and the Coulomb capacity of systems ``idx``.
    Returns the end state (NX, m), the Coulomb force averaged over the step and the one of its last sub-step,
    the absorber's yield and viscous work, the impact speed, the maxima over the sub-steps' ends of (lumbar
    load, |seat acceleration|, |head acceleration|, seat DRI deflection, pelvis DRI deflection), and the time
    during which the stop was engaged (a sub-step engages it when it starts beyond the limit).

    Each sub-step is one exact step (:func:`_exact_step`) of all the systems, each with its propagator then:
    free, or engaged (the stop's spring and damper in it, and its preload in the seat force) when it starts
    beyond the limit.  The systems' constants come from one gather of the model's row constants
    (:func:`_make_row_constants`) and the inputs of all the sub-steps are laid out beforehand, so that a
    sub-step costs one product and a few vector operations; what the step reports is computed afterwards
    from the sub-steps' stacked ends."""
    hot = _hot_arrays(model)
    m_sys = idx.size
    cf = _row_constants(model)[:, idx]
    limit, neg_limit, c0, neg_c0, w_abs = cf[_R_LIMIT], cf[_R_NEG_LIMIT], cf[_R_C0], cf[_R_NEG_C0], cf[_R_W]
    pm_fmax = cf[_R_FMAX:_R_FMAX + 2]
    u = model.unique_index[idx]
    # the fine propagators, batch last; they take the full-step changes and advance them by 1 / FINE_SUBSTEPS
    free, engaged_prop = (np.ascontiguousarray(q[u].transpose(2, 1, 0))
                          for q in (model.prop_fine_u, model.prop_fine_contact_u))
    suspension = model.any_suspension
    if suspension:                          # the ride propagators, and where each system's ride travel ends
        ride_prop = np.ascontiguousarray(model.prop_fine_ride_u[u].transpose(2, 1, 0))
        has_susp, neg_travel = cf[_R_HAS_SUSP] > 0, cf[_R_NEG_TRAVEL]
        ride_block = cf[_R_RIDE:_R_RIDE + _R_BLOCK]
    # zs[j] is sub-step j's state and inputs; each sub-step writes its end state into the next one's
    zs = np.empty((FINE_SUBSTEPS + 1, NCOL, m_sys))
    z0 = zs[0]
    np.take(z, idx, axis=1, out=z0)
    zs[1:, NX:] = z0[NX:]
    a0, fleg_res = z0[COL_A0].copy(), z0[COL_FLEG].copy()
    frac = _SUBSTEP_FRACTIONS[:, None]
    np.add(a0, (a1 - a0) * frac, out=zs[:FINE_SUBSTEPS, COL_A0])
    np.add(fleg_res, z0[COL_DFLEG] * frac, out=zs[:FINE_SUBSTEPS, COL_FLEG])
    neg_cap = -cap
    # per propagator: (A, its rows [bvs, -bvs, c0 bvs, 1 - c0 bvs, seat force]); see _exact_step's limits
    blocks = (cf[_R_FREE:_R_FREE + _R_BLOCK], cf[_R_ENGAGED:_R_ENGAGED + _R_BLOCK])
    # a few systems: their forces in Python floats (_exact_step_scalar), given no division by 0 there (not with a
    # suspension in the batch: the array path then, with the same results)
    scalar = not suspension and m_sys <= _SCALAR_MAX_SYSTEMS \
        and np.count_nonzero(cf[_R_DIVISORS]) == _R_DIVISORS.size * m_sys
    if scalar:
        shared = list(zip(neg_cap.tolist(), cap.tolist(), cf[_R_FMAX:_R_NEG_C0 + 1].T.tolist()))
        per_system = [[(b[1], nc, c, b[2], b[3], *s) for b, (nc, c, s) in zip(rows.T.tolist(), shared)]
                      for rows in blocks]
        seat, neg_limits = z0[SEAT].tolist(), neg_limit.tolist()
    # (A, [bvs, -bvs, c0 bvs, 1 - c0 bvs, seat force], per-system tuples or None): all free, all engaged
    free_all, engaged_all = ((P, tuple(rows), per_system[c] if scalar else None)
                             for c, (P, rows) in enumerate(zip((free, engaged_prop), blocks)))
    forces = np.empty((FINE_SUBSTEPS, m_sys))
    contacts = np.empty((FINE_SUBSTEPS, m_sys), dtype=bool)
    exact_step = _exact_step
    for j in range(FINE_SUBSTEPS):
        zj = zs[j]
        contact = contacts[j]
        if scalar:
            in_contact = [s < lim for s, lim in zip(seat, neg_limits)]   # the stroke, -x[SEAT], beyond the limit
            contact[:] = in_contact
            n_contact = sum(in_contact)
        else:
            np.less(zj[SEAT], neg_limit, out=contact)
            n_contact = np.count_nonzero(contact)
        n_ride = 0
        if suspension:
            ride = has_susp & (zj[SEAT] >= neg_travel)    # the stroke, -x[SEAT], within the ride travel
            n_ride = np.count_nonzero(ride)
        if n_ride:
            if n_ride == m_sys:
                choice = (ride_prop, tuple(ride_block), None)
            else:                           # some within the ride travel, the others free or engaged
                rows3 = np.where(ride, ride_block, np.where(contact, blocks[1], blocks[0]))
                choice = ((free, engaged_prop, contact, ride_prop, ride), tuple(rows3), None)
        elif n_contact == 0:
            choice = free_all
        elif n_contact == m_sys:
            choice = engaged_all
        else:                               # some systems engaged, the others free
            choice = ((free, engaged_prop, contact), tuple(np.where(contact, blocks[1], blocks[0])),
                      [e if c else f for c, f, e in zip(in_contact, *per_system)] if scalar else None)
        P, (bvs, neg_bvs, k, denom, w), consts = choice
        zj[COL_FSEAT] = w
        lim = (neg_bvs, neg_cap, k, denom, pm_fmax, neg_c0) if consts is None else \
            (neg_bvs, neg_cap, k, denom, pm_fmax, neg_c0, consts)
        exact_step(P, zj, cap, bvs, c0, pm_fmax[0], lim, (zs[j + 1, :NX], forces[j]))
        if scalar:
            seat = zs[j + 1, SEAT].tolist()
    xs = zs[:, :NX]
    ends = xs[1:]
    strokes = -xs[:, SEAT]
    vs = xs[:, VS]
    # the sums over the sub-steps, in sequence from 0 for every batch (numpy's reduction over them sums a lone
    # system's pairwise): the yield work, the impulse and the viscous work (trapezoid rule per sub-step)
    terms = np.empty((FINE_SUBSTEPS, 3, m_sys))
    np.multiply(forces, strokes[1:] - strokes[:-1], out=terms[:, 0])
    terms[:, 1] = forces
    viscous = hot["any_viscous"]
    if viscous:
        np.multiply((0.5 * model.dt / FINE_SUBSTEPS) * c0, vs[:-1] ** 2 + vs[1:] ** 2, out=terms[:, 2])
    sums = terms[0] + 0.0
    for j in range(1, FINE_SUBSTEPS):
        sums += terms[j]
    work, impulse = sums[0], sums[1]
    visc_work = sums[2] if viscous else None
    biggest = np.maximum.reduce
    engaged = np.add.reduce(contacts, axis=0, dtype=np.float64)     # sub-steps engaged (exact counts)
    # the impact speed: the stroke rate at the end of the first sub-step that enters the stop
    entering = (~contacts) & (strokes[1:] > limit)
    if np.count_nonzero(entering):
        first = np.argmax(entering, axis=0)
        impact = np.where(np.logical_or.reduce(entering, axis=0), -vs[1:][first, np.arange(m_sys)], 0.0)
    else:
        impact = np.zeros(m_sys)
    pen = strokes[1:] - limit
    v_end = vs[1:]
    f_es = np.where(pen > 0, np.maximum(cf[_R_K_ES] * pen - cf[_R_C_ES] * v_end, 0.0), 0.0)
    f_butt = cf[_R_KB] * (ends[:, SEAT] - ends[:, PELVIS]) + cf[_R_CB] * (v_end - ends[:, NDOF + PELVIS])
    seat_force = -f_butt + forces - c0 * v_end + w_abs + f_es
    if suspension:                          # the spring's force, on the suspended systems only
        s_end = strokes[1:]
        f_susp = np.where(s_end <= cf[_R_TRAVEL], cf[_R_PRELOAD] + cf[_R_K_SUSP] * s_end, cf[_R_SUSP_HELD])
        seat_force = np.where(has_susp, seat_force + f_susp, seat_force)
    seat_acc = seat_force / cf[_R_M_SEAT]
    head_acc = (cf[_R_K_CERVICAL] * (ends[:, THORAX] - ends[:, HEAD])
                + cf[_R_C_CERVICAL] * (ends[:, NDOF + THORAX] - ends[:, NDOF + HEAD])) / cf[_R_M_HEAD]
    lumbar = (cf[_R_K_LUMBAR] * (ends[:, PELVIS] - ends[:, ABDOMEN])
              + cf[_R_C_LUMBAR] * (ends[:, NDOF + PELVIS] - ends[:, NDOF + ABDOMEN]))
    maxima = np.empty((5, m_sys))
    biggest(lumbar, axis=0, out=maxima[0])
    biggest(np.abs(seat_acc), axis=0, out=maxima[1])
    biggest(np.abs(head_acc), axis=0, out=maxima[2])
    biggest(ends[:, DRI_X], axis=0, out=maxima[3])
    biggest(ends[:, DRI_PELVIS_X], axis=0, out=maxima[4])
    maxima[0] += cf[_R_STATIC_LUMBAR]
    return (zs[FINE_SUBSTEPS, :NX], impulse / FINE_SUBSTEPS, forces[-1], work, visc_work, impact, maxima,
            engaged * (model.dt / FINE_SUBSTEPS))


_SUBSTEP_FRACTIONS = np.arange(FINE_SUBSTEPS) / FINE_SUBSTEPS   # j / FINE_SUBSTEPS: where sub-step j starts
#: Up to this many systems, a sub-step takes its forces in Python floats (:func:`_exact_step_scalar`): a
#: handful of float operations per system cost less than the two dozen array operations of the array path.
_SCALAR_MAX_SYSTEMS = 8


def _raise_non_finite(model: SimModel, state: SimState, xn: np.ndarray):
    bad = ~np.all(np.isfinite(xn), axis=1)
    i = int(np.argmax(bad))
    raise NonFiniteStateError(
        f"state became non-finite at step {state.step_count + 1} (t={state.t[i] + model.dt:.6f} s) "
        f"in system {i} ({int(bad.sum())} systems affected); scenario: {model.params.scenario(i)}"
    )


def initial_outputs(model: SimModel, state: SimState, rows=None) -> StepOutputs:
    """The outputs of a system at rest at its 1 g equilibrium (what an env observes at reset).  With ``rows``
    (indices), those of systems ``rows`` only, each array (len(rows),): bitwise the same rows as the full call."""
    if rows is not None:
        view = model_rows(model, rows)
        return initial_outputs(view, state_rows(state, view.rows))
    z = np.zeros(model.n)
    if model.any_suspension:                # the spring carries its preload; the absorber the rest
        has, preload, _ = suspension_forces(model)
        return _outputs(model, state, np.where(has, model.absorber_static_N - preload, model.absorber_static_N), z, z)
    return _outputs(model, state, model.absorber_static_N, z, z)


class _Rows:
    """Systems ``rows`` of a batch object (a model, its parameters, its leg geometry, a state): each (N, ...)
    array attribute read is that array's rows, taken when read; other attributes are the object's own."""

    def __init__(self, obj, rows: np.ndarray, n: int):
        self._obj, self.rows, self._n = obj, rows, n

    @property
    def n(self) -> int:
        return self.rows.size

    def __getattr__(self, name):
        value = getattr(self._obj, name)
        if isinstance(value, np.ndarray) and value.ndim and value.shape[0] == self._n:
            value = value[self.rows]
        elif isinstance(value, (SimParams, leg_mod.LegGeometry)):
            value = _Rows(value, self.rows, self._n)
        self.__dict__[name] = value
        return value


def model_rows(model: SimModel, rows) -> SimModel:
    """A read-only view of systems ``rows`` of ``model`` for the array functions of a batch (outputs,
    observations, task state): array attributes (of the model, its ``params`` and ``leg_geometry``) give those
    rows, and the step's batch-last output coefficients (``_hot``) are the rows of its row constants, so that
    each row computed through the view is bitwise the full batch's (elementwise arithmetic).  Not for
    :func:`step` or :func:`crashseat_env.physics.rows.update_systems`."""
    rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
    view = _Rows(model, rows, model.n)
    rc = _row_constants(model)[:, rows]
    view.__dict__["_hot"] = {"k3": rc[_R_K3], "c3": rc[_R_C3], "static": rc[_R_STATIC], "m": rc[_R_M]}
    return view


def state_rows(state: SimState, rows) -> SimState:
    """The state of systems ``rows`` only (copies)."""
    rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
    return SimState(*(getattr(state, name)[rows] for name in _STATE_ARRAYS), state.step_count)


#: The (N,...) arrays of a :class:`SimState`, in order (all its fields but ``step_count``).
_STATE_ARRAYS = tuple(f.name for f in dataclasses.fields(SimState) if f.name != "step_count")


def _outputs(model: SimModel, s: SimState, f_abs, cmd_report, impact, sub_max=None, f_mean=None,
             engaged=None) -> StepOutputs:
    """The step's outputs from the end-of-step state; ``sub_max`` is ``(idx, maxima)`` of the systems
    re-run in sub-steps (see :func:`_fine_steps`), folded into the step maxima."""
    p = model.params
    hot = _hot_arrays(model)
    x = s.x
    xt = x.T
    if not xt.flags.c_contiguous:
        xt = np.ascontiguousarray(xt)
    m = hot["m"]
    # cervical, thoracic, lumbar: k (y_lower - y_upper) + c (v_lower - v_upper), stacked
    f3 = xt[THORAX:PELVIS + 1] - xt[HEAD:ABDOMEN + 1]
    f3 *= hot["k3"]
    dv3 = xt[NDOF + THORAX:NDOF + PELVIS + 1] - xt[NDOF + HEAD:NDOF + ABDOMEN + 1]
    dv3 *= hot["c3"]
    f3 += dv3
    f_butt = p.k_buttocks * (xt[SEAT] - xt[PELVIS]) + p.c_buttocks * (xt[VS] - xt[NDOF + PELVIS])
    f_boot = p.k_boot * (0.0 - xt[FOOT]) + p.c_boot * (0.0 - xt[NDOF + FOOT])
    stroke = -xt[SEAT]
    stroke_rate = -xt[VS]
    pen = stroke - p.stroke_limit_m
    on_stop = pen > 0
    if on_stop.any():
        f_es = np.where(on_stop, np.maximum(p.end_stop_k * pen - p.end_stop_c * xt[VS], 0.0), 0.0)
    else:
        f_es = np.zeros(model.n)
    ea = f_abs + model.mr_viscous * stroke_rate
    seat_force = -f_butt + ea - model.absorber_static_N + f_es
    if model.any_suspension:                # the spring's force, on the suspended systems only
        has = p.suspension_stiffness_N_per_m > 0
        seat_force = np.where(has, seat_force + suspension_force_N(model, stroke), seat_force)
    seat_acc = seat_force / m[SEAT]
    head_acc = f3[0] / m[HEAD]
    static = hot["static"]
    floor_v = s.floor_vel_mps
    lumbar = static[2] + f3[2]
    step_max = [lumbar, np.abs(seat_acc), np.abs(head_acc), xt[DRI_X], xt[DRI_PELVIS_X]]
    if sub_max is not None:
        idx, maxima = sub_max
        step_max = [v.copy() for v in step_max]
        for v, mx in zip(step_max, maxima):
            v[idx] = np.maximum(v[idx], mx)
    ea_yield, ea_visc = s.ea_yield_energy_J, s.ea_viscous_energy_J
    return StepOutputs(
        t_s=s.t,
        lumbar_N=lumbar,
        lumbar_step_max_N=step_max[0],
        cervical_N=static[0] + f3[0],
        thoracic_N=static[1] + f3[1],
        buttocks_N=static[3] + f_butt,
        boot_N=m[FOOT] * G + f_boot,
        leg_N=s.leg_force_N,
        ea_force_N=ea,
        ea_command_N=cmd_report,
        end_stop_N=f_es,
        end_stop_impact_mps=impact,
        stroke_m=stroke,
        stroke_rate_mps=stroke_rate,
        seat_acc_mps2=seat_acc,
        floor_acc_mps2=s.floor_acc_mps2,
        head_acc_mps2=head_acc,
        seat_vel_mps=floor_v + xt[VS],
        floor_vel_mps=floor_v,
        ea_energy_J=ea_yield + ea_visc,
        ea_yield_energy_J=ea_yield,
        ea_viscous_energy_J=ea_visc,
        dri_deflection_m=xt[DRI_X],
        dri_pelvis_deflection_m=xt[DRI_PELVIS_X],
        ea_coulomb_mean_N=f_abs if f_mean is None else f_mean,
        end_stop_engaged_s=np.zeros(model.n) if engaged is None else engaged,
        seat_acc_abs_step_max_mps2=step_max[1],
        head_acc_abs_step_max_mps2=step_max[2],
        dri_step_max_m=step_max[3],
        dri_pelvis_step_max_m=step_max[4],
        leg_over_centre=(xt[FOOT] - xt[PELVIS]) > model.leg_geometry.height0_m,
    )


_PARAM_FIELDS = tuple(f.name for f in dataclasses.fields(SimParams))
_LABEL_FIELDS = ("occupant_label", "pulse_name", "absorber_name", "leg_name")
_NUMERIC_PARAM_FIELDS = tuple(name for name in _PARAM_FIELDS if name not in _LABEL_FIELDS + ("pulse_table",))
_LEG_FIELDS = tuple(f.name for f in dataclasses.fields(leg_mod.LegGeometry))
_MODEL_ROW_FIELDS = ("masses", "static_load_N", "absorber_static_N", "leg_k0", "leg_c0", "mr_viscous", "is_mrea",
                     "prop", "vs_row")
