"""The compiled (Numba) backend of the simulator step (``backend="numba"``).

This module owns the compiled kernel and :func:`step`, a drop-in for :func:`crashseat_env.physics.dynamics.step` that
returns the same state and outputs, bit for bit (tests/test_kernel.py).  ``dynamics.step`` stays the readable
reference; this module only reads the model's arrays (its batch-last propagators ``_hot``, row constants, pulse
tables) and writes nothing there but what ``dynamics`` itself would (the rows of systems whose region changed; the
reference's batch-last ``A`` of those rows it marks ``behind`` instead).  It also owns the compiled pieces of an
env's reset: :data:`ROW_COPY`, the row copy that ``rows.update_systems_from`` takes as ``copy`` (a reset's
rows written in one call per layout), and :func:`restart_rows`, the restarted systems' state rows put back at the
1 g equilibrium and their first outputs in one call (tests/test_reset_copy.py).
It also owns the oracle's schedule rollout on this backend (:func:`rollout_loads`, behind
``rollout.rollout_loads``): :func:`step_loads`, a step that computes only four outputs (the per-step lumbar maximum,
stroke, end-stop force and impact speed), and, for models without MR lag, off-state yield or a flight suspension
whose legs are all exact and held, each step after the first as two compiled calls (:func:`_loads_pre`,
:func:`_loads_post`: the step's kernels in its order, the record and the summary's folds) around NumPy's
``arccos``, ``arctan2`` and ``expm1`` of the held leg, with the state in two buffers swapped between steps
(tests/test_oracle_fast.py: bit for bit ``rollout.rollout`` with a controller).
The states it returns hold ``x`` system-major, (N, NX) C-contiguous (a system's 16 numbers together; the
reference's are a view of a batch-last array): the same values, and either layout is accepted by both steps.

What the kernel does (:func:`_step_kernel`, three loops over the batch), in place into arrays made once per model
(``_kernel`` buffers in ``model._hot``) or once per step (the new state's arrays, which the caller keeps):

* the floor acceleration at the end of the step (the pulse table's linear interpolation, as ``pulse_accel``);
* the step's inputs: the floor acceleration and its change, the leg's held remainder and its change, the
  constant seat force (also into the rows ``NX:`` of the batch-last ``z``, for the sub-steps);
* the exact propagation ``A z`` per system, free or engaged (the end-stop's spring in it) as the system starts,
  each entry's sum written out term by term over the propagator's columns, from 0, in ``np.einsum``'s order (the
  loop over the 16 entries is SIMD; the systems' chains overlap in a loop of their own); systems that share a
  unique parameter row share one propagator block (:func:`_propagators`), so a batch of few occupants reads a
  few kilobytes of propagators per step instead of 2.7 kB per system;
* the Coulomb force that would stop the stroke, clipped to the capacity and, where the batch has an MR viscous
  term, to the device limit at both ends of the step (:func:`device_limit_scalar`: ``dynamics.device_limit``'s
  law, its operations in its order), and the stick (stroke rate exactly 0; a seat already stuck keeps its
  stroke);
* the absorber's yield and viscous work, the floor velocity, and whether the step enters or leaves the end-stop.

Before it, compiled too: which systems changed region or were rewritten (:func:`_changed_rows`) and their rows
of the step cache (:func:`_set_rows_kernel`: ``dynamics._hot_set_rows`` but for its batch-last ``A``, which the
kernel does not read: the rows are marked ``behind`` there, and the reference step sets them before it reads
them), and the blocks of the rewritten systems (:func:`_stale_blocks_kernel`).
After it, compiled too: the end-stop sub-steps of the systems whose step enters or leaves the stop
(:func:`_fine_kernel`: ``dynamics._fine_steps``' arithmetic, per system, with the step's use of its results), the
held leg's force (:func:`_held_force`: ``leg.held_force``'s arithmetic in three
passes around NumPy's own ``arccos``, ``arctan2`` and ``expm1``, which Numba's, libm's, differ from by one ulp on
8-10 % of random arguments on the project's machine), the finiteness check (:func:`_all_below`: every number
below a bound at which any sum of them is finite; else the reference's sums decide), and the step's outputs
(:func:`_outputs_kernel`: ``dynamics._outputs``' arithmetic).

What it hands back to the NumPy reference, the same functions ``dynamics.step`` calls:

* the MR command clip and lag where the batch has MR lag (``dynamics._capacity``; without lag the clip is
  compiled, :func:`_capacity_plain`), before the kernel;
* the sliding or small-angle leg (``leg.response``), and the folding of the sub-steps' maxima into the step
  maxima of the systems re-run;
* a whole step of a model with a flight suspension (``any_suspension``): ``dynamics.step`` itself.

Numba is imported when this module is; ``import crashseat_env`` and ``backend="numpy"`` never import it.  The
kernels are compiled on first use and cached on disk (``cache=True``, in ``__pycache__`` or ``NUMBA_CACHE_DIR``).
They run on one thread, so ``NUMBA_NUM_THREADS`` and threadpoolctl do not change them: a ``prange`` over the
systems of the three loops (``parallel=True``, N = 4096, two threads) gave the same bits and a best time of
0.13 ms against 0.20 ms serial, but a median of 24 ms against 0.34 ms on the project's shared 2-core machine
(a development measurement, not a BENCHMARKS row); an earlier ``parallel=True`` version ran 2 to 5 times slower.
"""
from __future__ import annotations

import numba
import numpy as np

from . import dynamics as dyn
from . import leg as leg_mod
from .pulses import G

NX, NCOL, VS, SEAT = dyn.NX, dyn.NCOL, dyn.VS, dyn.SEAT
_G = G
_PELVIS, _FOOT, _NDOF = dyn.PELVIS, dyn.FOOT, dyn.NDOF
_DRI_X, _DRI_PELVIS_X = dyn.DRI_X, dyn.DRI_PELVIS_X
_COL_A0, _COL_FSEAT, _COL_FLEG, _COL_DA0, _COL_DFLEG = dyn.COL_A0, dyn.COL_FSEAT, dyn.COL_FLEG, dyn.COL_DA0, \
    dyn.COL_DFLEG
# the kernel's product is written out for this layout: 16 state entries, then the five inputs in this order
assert (NX, NCOL, _COL_A0, _COL_FSEAT, _COL_FLEG, _COL_DA0, _COL_DFLEG) == (16, 21, 16, 17, 18, 19, 20)
#: the end of step's numbers each below this bound over their count: every sum of them finite, in any order
_FINITE_BOUND = 1e308


@numba.njit(cache=True, inline="always")
def _np_max(a, b):
    """``np.maximum(a, b)``: the second operand of a tie (-0.0 against 0.0), a NaN of either."""
    if a > b or a != a:
        return a
    return b


@numba.njit(cache=True, inline="always")
def _np_min(a, b):
    """``np.minimum(a, b)``: the second operand of a tie, a NaN of either."""
    if a < b or a != a:
        return a
    return b


@numba.njit(cache=True, inline="always")
def device_limit_scalar(f_coulomb, f_req, k, denom, c0, fmax, rate0):
    """:func:`crashseat_env.physics.dynamics.device_limit` for one system, its operations in its order (``k`` is
    ``c0 * bvs``, ``denom`` ``1 - k``): the Coulomb part clipped so that the delivered force (Coulomb +
    ``c0`` x stroke rate) stays within +-``fmax`` at the step's start (stroke rate ``rate0``) and at its end."""
    kf = k * f_req
    hi = _np_min((fmax - kf) / denom, fmax - c0 * rate0)
    lo = _np_max((-fmax - kf) / denom, -fmax - c0 * rate0)
    return _np_min(_np_max(f_coulomb, lo), hi)


@numba.njit(cache=True)
def _capacity_plain(force_cmd, mr_max, is_mrea, flea_load, cmd, cap):
    """``dynamics._capacity`` of a model without MR lag, its operations: the command clipped to [0, the device's
    cap] (``cmd``, also the new MR force) and the Coulomb capacity (``cap``: the command, or a passive row's
    load limit)."""
    for s in range(force_cmd.shape[0]):
        c = _np_min(_np_max(force_cmd[s], 0.0), mr_max[s])
        cmd[s] = c
        cap[s] = c if is_mrea[s] else flea_load[s]


@numba.njit(cache=True)
def _changed_rows(x, limit, contact, stale, rows, start):
    """The systems whose region at the step's start (beyond the stroke limit or not) differs from their rows in
    ``model._hot`` or whose rows are stale: their indices into ``rows`` and their regions into ``start``, in
    order; returns how many."""
    k = 0
    for s in range(x.shape[0]):
        st = -x[s, SEAT] > limit[s]
        if st != contact[s] or stale[s]:
            rows[k] = s
            start[k] = st
            k += 1
    return k


@numba.njit(cache=True)
def _set_rows_kernel(rows, start, count, prop, contact_u, unique_index, absorber_static, end_stop_k, limit, behind,
                     bvs, w_abs, fconst, contact, ride, stale):
    """``dynamics._hot_set_rows`` of a model without a flight suspension for systems ``rows[:count]`` (regions
    ``start``), but for the batch-last ``A`` (NCOL, NX, N), which the kernel does not read: the stroke rate's
    response ``bvs``, the seat forces ``w_abs`` and ``fconst`` (the stop's preload when engaged), and the flags;
    the rows are marked ``behind`` in ``A`` (the reference step, :func:`crashseat_env.physics.dynamics.step`, writes
    them there before it reads them: 336 writes a system, N apart, cost more than the rest of a reset)."""
    for q in range(count):
        s = rows[q]
        c = start[q]
        src = contact_u[unique_index[s]] if c else prop[s]
        behind[s] = True
        bvs[s] = src[VS, _COL_FSEAT]
        w = -absorber_static[s]
        w_abs[s] = w
        fconst[s] = w - end_stop_k[s] * limit[s] if c else w
        contact[s] = c
        ride[s] = False
        stale[s] = False


@numba.njit(cache=True)
def _stale_blocks_kernel(stale, unique_index, prop, contact_u, p_engaged, p_free, filled, shared):
    """``_propagators``' update of the blocks of systems ``stale`` (rewritten by ``update_systems``): their
    engaged block (where new: a unique row ``filled`` already has its blocks), and their free block, shared by the
    systems of one unique row (``shared``: filled where new, else checked equal) or one per system.  Returns
    False where a shared free block differs from a system's free propagator (the caller then gives every system
    its own block)."""
    for q in range(stale.shape[0]):
        s = stale[q]
        u = unique_index[s]
        if shared and filled[u]:            # a unique row already gathered: its engaged block is current (the
            continue                        # unique buffers' rows are written once, until they move)
        for j in range(NCOL):
            for i in range(NX):
                p_engaged[u, j, i] = contact_u[u, i, j]
    if not shared:
        for q in range(stale.shape[0]):
            s = stale[q]
            for j in range(NCOL):
                for i in range(NX):
                    p_free[s, j, i] = prop[s, i, j]
        return True
    ok = True
    for q in range(stale.shape[0]):
        s = stale[q]
        u = unique_index[s]
        if not filled[u]:
            filled[u] = True
            for j in range(NCOL):
                for i in range(NX):
                    p_free[u, j, i] = prop[s, i, j]
        else:
            for j in range(NCOL):
                for i in range(NX):
                    if p_free[u, j, i] != prop[s, i, j]:
                        ok = False
    return ok


@numba.njit(cache=True)
def _step_kernel(p_all, n_free, i_free, i_engaged, x, t, a0, leg_force, leg_res_prev, fconst, bvs, c0, fmax,
                 cap, leg_k0, leg_c0, limit, pulse_flat, pulse_offset, pulse_dt, k_last, h, viscous, floor_vel,
                 yield_energy, visc_energy,
                 z, xn, t_new, a1, f_abs, yield_new, visc_new, floor_vel_new, engaged, involved):
    """One step of every system (see the module docstring); inputs first, then the arrays it fills.

    The state ``x`` and the end state ``xn`` are system-major (N, NX): a system's 16 numbers are contiguous.
    System ``s`` takes the propagator ``P = p_all[i_free[s]]``, or ``p_all[n_free + i_engaged[s]]`` when it
    starts beyond the stroke limit, each (NCOL, NX), and its end state is ``xn[s, i] = sum_j P[j, i] z[j]``,
    written out term by term, summed from 0 over the columns in order as ``np.einsum`` sums it; the loop over
    ``i`` reads rows of ``P`` with the inputs fixed (SIMD across the state's entries).  The inputs
    beyond the state (floor acceleration, seat force, the leg's remainder, their changes) are also written into
    the rows ``NX:`` of the batch-last ``z`` (NCOL, N), for the end-stop sub-steps and the leg's remainder.
    Arrays are indexed directly, not through per-system views (a view's reference count costs more than the
    system's arithmetic)."""
    n = x.shape[0]
    blk = np.empty(n, dtype=np.intp)        # each system's block of p_all
    for s in range(n):                      # the inputs
        tn = t[s] + h
        t_new[s] = tn
        # pulse_accel: linear between samples, 0 outside the table
        pos = tn / pulse_dt[s]
        i0 = np.intp(_np_min(_np_max(pos, 0.0), k_last - 1.0))
        frac = pos - i0
        at = i0 + pulse_offset[s]
        ac = pulse_flat[at] * (1.0 - frac) + pulse_flat[at + 1] * frac
        acc1 = ac if (pos >= 0) and (pos < k_last) else 0.0
        a1[s] = acc1
        d = (x[s, _FOOT] - x[s, _PELVIS]) * leg_k0[s]
        dd = (x[s, _NDOF + _FOOT] - x[s, _NDOF + _PELVIS]) * leg_c0[s]
        res = leg_force[s] - (d + dd)
        z16 = a0[s]                         # COL_A0, COL_FSEAT, COL_FLEG, COL_DA0, COL_DFLEG
        z17 = fconst[s]
        z18 = res
        z19 = acc1 - z16
        z20 = res - leg_res_prev[s]
        z[_COL_A0, s] = z16
        z[_COL_FSEAT, s] = z17
        z[_COL_FLEG, s] = z18
        z[_COL_DA0, s] = z19
        z[_COL_DFLEG, s] = z20
        blk[s] = n_free + i_engaged[s] if -x[s, SEAT] > limit[s] else i_free[s]
    for s in range(n):                      # the product: each system's sums are one chain, systems overlap
        b = blk[s]
        z16, z17, z18, z19, z20 = z[_COL_A0, s], z[_COL_FSEAT, s], z[_COL_FLEG, s], z[_COL_DA0, s], z[_COL_DFLEG, s]
        z0, z1, z2, z3, z4, z5, z6, z7 = x[s, 0], x[s, 1], x[s, 2], x[s, 3], x[s, 4], x[s, 5], x[s, 6], x[s, 7]
        z8, z9, z10, z11, z12, z13, z14, z15 = x[s, 8], x[s, 9], x[s, 10], x[s, 11], x[s, 12], x[s, 13], \
            x[s, 14], x[s, 15]
        for i in range(NX):                 # sum_j P[j, i] z_j, from 0 over j in order (as np.einsum)
            v = 0.0 + p_all[b, 0, i] * z0
            v = v + p_all[b, 1, i] * z1
            v = v + p_all[b, 2, i] * z2
            v = v + p_all[b, 3, i] * z3
            v = v + p_all[b, 4, i] * z4
            v = v + p_all[b, 5, i] * z5
            v = v + p_all[b, 6, i] * z6
            v = v + p_all[b, 7, i] * z7
            v = v + p_all[b, 8, i] * z8
            v = v + p_all[b, 9, i] * z9
            v = v + p_all[b, 10, i] * z10
            v = v + p_all[b, 11, i] * z11
            v = v + p_all[b, 12, i] * z12
            v = v + p_all[b, 13, i] * z13
            v = v + p_all[b, 14, i] * z14
            v = v + p_all[b, 15, i] * z15
            v = v + p_all[b, 16, i] * z16
            v = v + p_all[b, 17, i] * z17
            v = v + p_all[b, 18, i] * z18
            v = v + p_all[b, 19, i] * z19
            v = v + p_all[b, 20, i] * z20
            xn[s, i] = v
    for s in range(n):
        b = blk[s]
        stroke0 = -x[s, SEAT]
        start = b >= n_free
        bv = bvs[s]
        f_req = xn[s, VS] / (-bv)
        cp = cap[s]
        f = _np_min(_np_max(f_req, -cp), cp)
        v0 = x[s, VS]
        if viscous:                         # the device limit: dynamics.device_limit's law and operations
            k = c0[s] * bv
            f = device_limit_scalar(f, f_req, k, 1.0 - k, c0[s], fmax[s], -v0)
        f_abs[s] = f
        for i in range(NX):                 # the absorber's force through its column of the propagator
            xn[s, i] += p_all[b, _COL_FSEAT, i] * f
        if f == f_req:                      # stuck: the stroke rate exactly 0; a seat already stuck keeps its stroke
            xn[s, VS] = 0.0
            if v0 == 0.0:
                xn[s, SEAT] = x[s, SEAT]
        stroke1 = -xn[s, SEAT]
        yield_new[s] = yield_energy[s] + f * (stroke1 - stroke0)
        if viscous:
            r0 = -v0
            v1 = xn[s, VS]
            visc_new[s] = visc_energy[s] + (0.5 * h) * c0[s] * (r0 * r0 + v1 * v1)
        else:
            visc_new[s] = visc_energy[s] + 0.0
        floor_vel_new[s] = floor_vel[s] + 0.5 * h * (a0[s] + a1[s])
        engaged[s] = h if start else 0.0
        involved[s] = start != (stroke1 > limit[s])


_FINE = dyn.FINE_SUBSTEPS
_HEAD, _THORAX, _ABDOMEN = dyn.HEAD, dyn.THORAX, dyn.ABDOMEN
_R_FREE, _R_ENGAGED = dyn._R_FREE, dyn._R_ENGAGED
_R_C0, _R_FMAX, _R_W = dyn._R_C0, dyn._R_FMAX, dyn._R_W
_R_LIMIT, _R_NEG_LIMIT, _R_K_ES, _R_C_ES, _R_KB, _R_CB = dyn._R_LIMIT, dyn._R_NEG_LIMIT, dyn._R_K_ES, dyn._R_C_ES, \
    dyn._R_KB, dyn._R_CB
_R_K_CERVICAL, _R_K_LUMBAR, _R_C_CERVICAL, _R_C_LUMBAR = dyn._R_K_CERVICAL, dyn._R_K_LUMBAR, dyn._R_C_CERVICAL, \
    dyn._R_C_LUMBAR
_R_STATIC_LUMBAR, _R_M_HEAD, _R_M_SEAT = dyn._R_STATIC_LUMBAR, dyn._R_M_HEAD, dyn._R_M_SEAT
assert dyn._R_BLOCK == 5 and np.array_equal(dyn._SUBSTEP_FRACTIONS, np.arange(_FINE) / _FINE)


@numba.njit(cache=True, error_model="numpy")
def _fine_kernel(idx, x, z, a1, cap, unique_index, pf, pfc, rc, dt, viscous, yield_energy, visc_energy,
                 xn, f_abs, f_mean, yield_new, visc_new, impact, engaged, maxima):
    """``dynamics._fine_steps`` for systems ``idx`` of a model without a flight suspension, its operations in
    its order, and what ``step`` then does with its results: the systems' end states into ``xn`` (N, NX), their
    last sub-step's and mean Coulomb force into ``f_abs`` and ``f_mean``, their work into ``yield_new`` and
    ``visc_new`` (from ``yield_energy``, ``visc_energy``; the viscous only where ``viscous``), the impact speed
    and the time engaged into ``impact`` and ``engaged``, and the sub-steps' maxima into ``maxima`` (5, m).

    Each system's FINE_SUBSTEPS sub-steps are exact steps with its fine propagator, free (``pf``) or engaged
    (``pfc``, rows ``unique_index``, (U, NX, NCOL)) as the sub-step starts, the product summed from 0 over the
    columns in order (``np.einsum``'s order, checked bitwise by tests/test_kernel.py), the Coulomb force clipped
    to the capacity and the device limit (``_exact_step``'s arithmetic: passive rows carry c0 = 0 and an
    infinite fmax), the stick; then the step's sums over the sub-steps from 0 in sequence, and the maxima."""
    hs = (0.5 * dt / _FINE)                 # the viscous work's factor, as (0.5 * model.dt / FINE_SUBSTEPS)
    eng_dt = dt / _FINE
    st = np.empty((_FINE + 1, NX))
    forces = np.empty(_FINE)
    contacts = np.empty(_FINE, dtype=np.bool_)
    for k in range(idx.shape[0]):
        s = idx[k]
        u = unique_index[s]
        for i in range(NX):
            st[0, i] = x[s, i]
        a0 = z[_COL_A0, s]
        da = a1[s] - a0
        fleg0 = z[_COL_FLEG, s]
        dfleg = z[_COL_DFLEG, s]
        z19 = z[_COL_DA0, s]
        cp = cap[s]
        ncp = -cp
        c0 = rc[_R_C0, s]
        fmax = rc[_R_FMAX, s]
        neg_limit = rc[_R_NEG_LIMIT, s]
        for j in range(_FINE):
            frac = j / _FINE
            z16 = a0 + da * frac
            z18 = fleg0 + dfleg * frac
            contact = st[j, SEAT] < neg_limit
            contacts[j] = contact
            b = _R_ENGAGED if contact else _R_FREE
            neg_bvs, kk, denom, z17 = rc[b + 1, s], rc[b + 2, s], rc[b + 3, s], rc[b + 4, s]
            P = pfc[u] if contact else pf[u]
            for i in range(NX):
                v = 0.0 + P[i, 0] * st[j, 0]
                for c in range(1, NX):
                    v = v + P[i, c] * st[j, c]
                v = v + P[i, 16] * z16
                v = v + P[i, 17] * z17
                v = v + P[i, 18] * z18
                v = v + P[i, 19] * z19
                v = v + P[i, 20] * dfleg
                st[j + 1, i] = v
            f_req = st[j + 1, VS] / neg_bvs
            v0 = st[j, VS]
            # the device limit (dynamics._exact_step's; with -c0 v0 as c0 (-v0), exact)
            f = device_limit_scalar(_np_min(_np_max(f_req, ncp), cp), f_req, kk, denom, c0, fmax, -v0)
            for i in range(NX):
                st[j + 1, i] += P[i, _COL_FSEAT] * f
            if f == f_req:
                st[j + 1, VS] = 0.0
                if v0 == 0.0:
                    st[j + 1, SEAT] = st[j, SEAT]
            forces[j] = f
        # the sums over the sub-steps, from 0 in sequence
        limit = rc[_R_LIMIT, s]
        work = forces[0] * (-st[1, SEAT] - -st[0, SEAT]) + 0.0
        impulse = forces[0] + 0.0
        cv = hs * c0
        visc = cv * (st[0, VS] ** 2 + st[1, VS] ** 2) + 0.0
        for j in range(1, _FINE):
            work += forces[j] * (-st[j + 1, SEAT] - -st[j, SEAT])
            impulse += forces[j]
            visc += cv * (st[j, VS] ** 2 + st[j + 1, VS] ** 2)
        n_eng = 0.0
        imp = 0.0
        found = False
        k_es, c_es, kb, cb, w_abs = rc[_R_K_ES, s], rc[_R_C_ES, s], rc[_R_KB, s], rc[_R_CB, s], rc[_R_W, s]
        m_seat, m_head = rc[_R_M_SEAT, s], rc[_R_M_HEAD, s]
        kc, cc, kl, cl = rc[_R_K_CERVICAL, s], rc[_R_C_CERVICAL, s], rc[_R_K_LUMBAR, s], rc[_R_C_LUMBAR, s]
        for j in range(_FINE):
            e = st[j + 1]
            stroke1 = -e[SEAT]
            if contacts[j]:
                n_eng += 1.0
            elif not found and stroke1 > limit:
                found = True
                imp = -e[VS]
            pen = stroke1 - limit
            v_end = e[VS]
            f_es = _np_max(k_es * pen - c_es * v_end, 0.0) if pen > 0 else 0.0
            f_butt = kb * (e[SEAT] - e[_PELVIS]) + cb * (v_end - e[_NDOF + _PELVIS])
            seat_force = -f_butt + forces[j] - c0 * v_end + w_abs + f_es
            sa = abs(seat_force / m_seat)
            ha = abs((kc * (e[_THORAX] - e[_HEAD]) + cc * (e[_NDOF + _THORAX] - e[_NDOF + _HEAD])) / m_head)
            lum = kl * (e[_PELVIS] - e[_ABDOMEN]) + cl * (e[_NDOF + _PELVIS] - e[_NDOF + _ABDOMEN])
            if j == 0:
                m0, m1, m2, m3, m4 = lum, sa, ha, e[_DRI_X], e[_DRI_PELVIS_X]
            else:
                m0, m1, m2 = _np_max(m0, lum), _np_max(m1, sa), _np_max(m2, ha)
                m3, m4 = _np_max(m3, e[_DRI_X]), _np_max(m4, e[_DRI_PELVIS_X])
        maxima[0, k] = m0 + rc[_R_STATIC_LUMBAR, s]
        maxima[1, k], maxima[2, k], maxima[3, k], maxima[4, k] = m1, m2, m3, m4
        for i in range(NX):
            xn[s, i] = st[_FINE, i]
        f_mean[s] = impulse / _FINE
        f_abs[s] = forces[_FINE - 1]
        yield_new[s] = yield_energy[s] + work
        if viscous:
            visc_new[s] = visc_energy[s] + visc
        impact[s] = imp
        engaged[s] = n_eng * eng_dt


# the held leg's scratch arrays (buf["w"], 1-D rows of one block), between the kernels and NumPy's arccos,
# arctan2, expm1; the compiled passes take them as separate 1-D arrays, so that LLVM vectorises their loops
_W_CPHI, _W_CPSI, _W_H, _W_R2, _W_R, _W_DDOT, _W_PHI, _W_PSI, _W_AT, _W_E1, _W_E2, _W_JH, _W_JK, _W_TN, \
    _W_FLEX, _W_DELTA, _W_DELTA_DOT = range(17)
_W_ROWS = 17
_HIP_A, _HIP_B = leg_mod.HIP_FLEX
_HIP_LIN = leg_mod.HIP_EXT_LINEAR
_KNEE_AF, _KNEE_BF = leg_mod.KNEE_FLEX
_KNEE_AE, _KNEE_BE = leg_mod.KNEE_EXT
_COS_KNEE_MIN, _COS_KNEE_MAX = leg_mod._COS_KNEE_MIN, leg_mod._COS_KNEE_MAX
_CPSI_LO, _CPSI_HI = -1 + leg_mod._EPS, 1 - leg_mod._EPS


@numba.njit(cache=True, error_model="numpy")
def _held_leg_pre(x, foot_x, rsat_sq, height0, sum_sq, inv_2ll, diff_sq, inv_2lt, delta_a, ddot_a,
                  cphi_o, cpsi_o, h_o, r2_o, r_o, dd_o):
    """``leg.held_force`` up to its ``arccos`` and ``arctan2`` arguments, its operations in its order, from the
    end-of-step state ``x`` (N, NX) (the compression and its rate: foot less pelvis, taken first)."""
    for s in range(x.shape[0]):
        delta_a[s] = x[s, _FOOT] - x[s, _PELVIS]
        ddot_a[s] = x[s, _NDOF + _FOOT] - x[s, _NDOF + _PELVIS]
    for s in range(x.shape[0]):
        delta = delta_a[s]
        d = foot_x[s]
        r2 = d * d
        hl = np.sqrt(_np_max(rsat_sq[s] - r2, 0.0))
        h_free = height0[s] - delta
        h = _np_max(_np_min(h_free, hl), -hl)
        dd_o[s] = ddot_a[s] * (1.0 if h == h_free else 0.0)
        r2 += h * h
        r = np.sqrt(r2)
        cphi_o[s] = _np_min(_np_max((sum_sq[s] - r2) * inv_2ll[s], _COS_KNEE_MAX), _COS_KNEE_MIN)
        cpsi_o[s] = _np_min(_np_max((diff_sq[s] + r2) * inv_2lt[s] / r, _CPSI_LO), _CPSI_HI)
        h_o[s] = h
        r2_o[s] = r2
        r_o[s] = r


@numba.njit(cache=True, error_model="numpy")
def _held_leg_mid(foot_x, alpha0, phi0, diff_sq, inv_2lt, ll, h_a, r2_a, r_a, cphi_a, cpsi_a, at_a, psi_a, phi_a,
                  jh_o, jk_o, e1_o, tn_o, e2_o, flex_o):
    """``leg.held_force`` from NumPy's ``arccos``/``arctan2`` (``phi_a``, ``psi_a``, ``at_a``) to its ``expm1``
    arguments (``e1_o``, ``e2_o``), with the Jacobians and the hip's linear extension term."""
    for s in range(foot_x.shape[0]):
        d = foot_x[s]
        h, r2, r, cphi, cpsi = h_a[s], r2_a[s], r_a[s], cphi_a[s], cpsi_a[s]
        theta_hip = alpha0[s] - (at_a[s] - psi_a[s])
        theta_knee = phi0[s] - phi_a[s]
        spsi = np.sqrt(1.0 - cpsi * cpsi)
        q = (1.0 - diff_sq[s] / r2) * inv_2lt[s] / spsi * h / r
        jh_o[s] = d / r2 + q
        jk_o[s] = h / (np.sqrt(1.0 - cphi * cphi) * ll[s])
        e1_o[s] = _np_max(theta_hip, 0.0) * _HIP_B
        tn_o[s] = _np_min(theta_hip, 0.0) * _HIP_LIN
        e2_o[s] = _np_max(theta_knee, 0.0) * _KNEE_BF + _np_max(-theta_knee, 0.0) * _KNEE_BE
        flex_o[s] = 1.0 if theta_knee >= 0 else 0.0


@numba.njit(cache=True, error_model="numpy")
def _held_leg_post(c_hip, c_knee, scale, dd_a, jh_a, jk_a, e1_a, tn_a, e2_a, flex_a, force):
    """``leg.held_force``'s torques and force from NumPy's ``expm1`` (``e1_a``, ``e2_a``), into ``force``."""
    for s in range(force.shape[0]):
        dd, jh, jk = dd_a[s], jh_a[s], jk_a[s]
        tau_h = e1_a[s] * _HIP_A + tn_a[s]
        tau_k = e2_a[s] * (_KNEE_AF if flex_a[s] != 0.0 else -_KNEE_AE)
        tau_h = (tau_h + jh * dd * c_hip[s]) * jh
        tau_k = (tau_k + jk * dd * c_knee[s]) * jk
        force[s] = (tau_h + tau_k) * scale[s]


def _held_force(g, x, foot_x, w) -> np.ndarray:
    """``leg.held_force(g, foot - pelvis, their rate, foot_x)`` of the end-of-step state ``x`` (N, NX), bit for
    bit: its arithmetic compiled in three passes, its ``arccos``, ``arctan2`` and ``expm1`` NumPy's own; ``w``
    the list of _W_ROWS scratch arrays (N,)."""
    _held_leg_pre(x, foot_x, g._rsat_sq, g.height0_m, g._sum_sq, g._inv_2ll, g._diff_sq, g._inv_2lt,
                  w[_W_DELTA], w[_W_DELTA_DOT], w[_W_CPHI], w[_W_CPSI], w[_W_H], w[_W_R2], w[_W_R], w[_W_DDOT])
    np.arccos(w[_W_CPHI], out=w[_W_PHI])
    np.arccos(w[_W_CPSI], out=w[_W_PSI])
    np.arctan2(w[_W_H], foot_x, out=w[_W_AT])
    _held_leg_mid(foot_x, g.alpha0, g.phi0, g._diff_sq, g._inv_2lt, g._ll, w[_W_H], w[_W_R2], w[_W_R], w[_W_CPHI],
                  w[_W_CPSI], w[_W_AT], w[_W_PSI], w[_W_PHI], w[_W_JH], w[_W_JK], w[_W_E1], w[_W_TN], w[_W_E2],
                  w[_W_FLEX])
    np.expm1(w[_W_E1], out=w[_W_E1])
    np.expm1(w[_W_E2], out=w[_W_E2])
    force = np.empty(x.shape[0])
    _held_leg_post(g.c_hip, g.c_knee, g.scale, w[_W_DDOT], w[_W_JH], w[_W_JK], w[_W_E1], w[_W_TN], w[_W_E2],
                   w[_W_FLEX], force)
    return force


@numba.njit(cache=True)
def _outputs_kernel(x, f_abs, mr_viscous, absorber_static, k3, c3, static, m, k_butt, c_butt, k_boot, c_boot,
                    limit, k_es, c_es, floor_v, height0, yield_energy, visc_energy,
                    f3, f_butt, stroke, stroke_rate, f_es, ea, seat_acc, head_acc, lumbar, buttocks, boot,
                    seat_vel, ea_energy, seat_acc_abs, head_acc_abs, over_centre, dri, dri_pelvis):
    """``dynamics._outputs`` of the end-of-step state ``x`` (N, NX) for a model without a flight suspension:
    its operations in its order, into the given arrays (``f3`` (3, N): cervical, thoracic, lumbar, their
    static loads added; ``dri``, ``dri_pelvis``: the two DRI deflections, as contiguous arrays)."""
    n = x.shape[0]
    for s in range(n):
        for r in range(3):                  # cervical, thoracic, lumbar: k (y_lower - y_upper) + c (v_lower - v_upper)
            f = (x[s, r + 1] - x[s, r]) * k3[r, s]
            f += (x[s, _NDOF + r + 1] - x[s, _NDOF + r]) * c3[r, s]
            f3[r, s] = f
    for s in range(n):                      # the rest (two loops: fewer arrays in flight at once)
        vs = x[s, VS]
        fb = k_butt[s] * (x[s, SEAT] - x[s, _PELVIS]) + c_butt[s] * (vs - x[s, _NDOF + _PELVIS])
        f_butt[s] = fb
        boot[s] = m[_FOOT, s] * _G + (k_boot[s] * (0.0 - x[s, _FOOT]) + c_boot[s] * (0.0 - x[s, _NDOF + _FOOT]))
        st = -x[s, SEAT]
        rate = -vs
        stroke[s] = st
        stroke_rate[s] = rate
        pen = st - limit[s]
        fe = _np_max(k_es[s] * pen - c_es[s] * vs, 0.0) if pen > 0 else 0.0
        f_es[s] = fe
        e = f_abs[s] + mr_viscous[s] * rate
        ea[s] = e
        sa = (-fb + e - absorber_static[s] + fe) / m[SEAT, s]
        seat_acc[s] = sa
        ha = f3[0, s] / m[0, s]
        head_acc[s] = ha
        seat_acc_abs[s] = abs(sa)
        head_acc_abs[s] = abs(ha)
        lumbar[s] = static[2, s] + f3[2, s]
        f3[0, s] = static[0, s] + f3[0, s]
        f3[1, s] = static[1, s] + f3[1, s]
        buttocks[s] = static[3, s] + fb
        seat_vel[s] = floor_v[s] + vs
        ea_energy[s] = yield_energy[s] + visc_energy[s]
        over_centre[s] = (x[s, _FOOT] - x[s, _PELVIS]) > height0[s]
        dri[s] = x[s, _DRI_X]
        dri_pelvis[s] = x[s, _DRI_PELVIS_X]


@numba.njit(cache=True)
def _loads_kernel(x, k3, c3, static, limit, k_es, c_es, lumbar, stroke, f_es):
    """Three of :func:`_outputs_kernel`'s outputs of the end-of-step state ``x`` (N, NX), its operations for them
    in its order: the lumbar load (static load added), the stroke and the end-stop's force."""
    for s in range(x.shape[0]):
        f = (x[s, 3] - x[s, 2]) * k3[2, s]
        f += (x[s, _NDOF + 3] - x[s, _NDOF + 2]) * c3[2, s]
        lumbar[s] = static[2, s] + f
        vs = x[s, VS]
        st = -x[s, SEAT]
        stroke[s] = st
        pen = st - limit[s]
        f_es[s] = _np_max(k_es[s] * pen - c_es[s] * vs, 0.0) if pen > 0 else 0.0


@numba.njit(cache=True)
def _all_below(bound, x, a, b, c, d, e, f, g):
    """Whether every number of ``x`` and ``a`` .. ``g`` is below ``bound`` in magnitude (not where one is NaN):
    a count of those below, an integer sum (which LLVM vectorises, where an early exit it would not)."""
    below = 0
    xf = x.ravel()
    for k in range(xf.size):
        below += abs(xf[k]) < bound
    total = xf.size
    for arr in (a, b, c, d, e, f, g):
        for k in range(arr.size):
            below += abs(arr[k]) < bound
        total += arr.size
    return below == total


def _padded(n: int) -> int:
    """A row length, n or more, whose rows are 192 bytes past a multiple of 4 kB apart (in different cache sets)."""
    return n + (24 - n) % 512


def _rows(k: int, n: int) -> list:
    """``k`` new float arrays (n,): rows of one block whose row stride is 192 bytes past a multiple of 4 kB, so
    that the k numbers of one system fall in different cache sets (rows a power of 2 apart would share one set
    and evict each other: the outputs' kernel ran 2.5 times slower on such rows at N = 4096 than on separate
    arrays; on these rows, as fast as on separate arrays, with one allocation instead of k)."""
    return list(np.empty((k, _padded(n)))[:, :n])


def _outputs(model: dyn.SimModel, s: dyn.SimState, x, f_abs, cmd_report, impact, sub_max, f_mean,
             engaged) -> dyn.StepOutputs:
    """:func:`crashseat_env.physics.dynamics._outputs` through :func:`_outputs_kernel` (a model without a
    suspension)."""
    p, hot, n = model.params, model._hot, model.n
    f3 = np.empty((3, _padded(n)))[:, :n]
    outs = _rows(16, n)
    over = np.empty(n, dtype=np.bool_)
    _outputs_kernel(x, f_abs, model.mr_viscous, model.absorber_static_N, hot["k3"], hot["c3"], hot["static"],
                    hot["m"], p.k_buttocks, p.c_buttocks, p.k_boot, p.c_boot, p.stroke_limit_m, p.end_stop_k,
                    p.end_stop_c, s.floor_vel_mps, model.leg_geometry.height0_m, s.ea_yield_energy_J,
                    s.ea_viscous_energy_J, f3, *outs[:14], over, *outs[14:])
    f_butt, stroke, stroke_rate, f_es, ea, seat_acc, head_acc, lumbar, buttocks, boot, seat_vel, ea_energy, \
        seat_abs, head_abs = outs[:14]
    dri, dri_pelvis = outs[14:]
    step_max = [lumbar, seat_abs, head_abs, dri, dri_pelvis]
    if sub_max is not None:                 # the sub-steps' maxima of the systems re-run (dynamics._outputs)
        idx, maxima = sub_max
        step_max = [v.copy() for v in step_max]
        for v, mx in zip(step_max, maxima):
            v[idx] = np.maximum(v[idx], mx)
    return dyn.outputs_of(
        t_s=s.t, lumbar_N=lumbar, lumbar_step_max_N=step_max[0], cervical_N=f3[0], thoracic_N=f3[1],
        buttocks_N=buttocks, boot_N=boot, leg_N=s.leg_force_N, ea_force_N=ea, ea_command_N=cmd_report,
        end_stop_N=f_es, end_stop_impact_mps=impact, stroke_m=stroke, stroke_rate_mps=stroke_rate,
        seat_acc_mps2=seat_acc, floor_acc_mps2=s.floor_acc_mps2, head_acc_mps2=head_acc, seat_vel_mps=seat_vel,
        floor_vel_mps=s.floor_vel_mps, ea_energy_J=ea_energy, ea_yield_energy_J=s.ea_yield_energy_J,
        ea_viscous_energy_J=s.ea_viscous_energy_J, dri_deflection_m=dri,
        dri_pelvis_deflection_m=dri_pelvis, ea_coulomb_mean_N=f_mean, end_stop_engaged_s=engaged,
        seat_acc_abs_step_max_mps2=step_max[1], head_acc_abs_step_max_mps2=step_max[2],
        dri_step_max_m=step_max[3], dri_pelvis_step_max_m=step_max[4], leg_over_centre=over)


def _buffers(model: dyn.SimModel) -> dict:
    """The kernel's arrays of a model, made on its first step: the step's inputs ``z`` (NCOL, N), scratch."""
    hot = model._hot
    buf = hot.get("_kernel")
    if buf is None or buf["z"].shape[1] != model.n:
        buf = {"z": np.empty((NCOL, model.n)), "involved": np.empty(model.n, dtype=np.bool_), "engaged_of": None,
               "w": _rows(_W_ROWS, model.n), "rows": np.empty(model.n, dtype=np.intp),
               "start": np.empty(model.n, dtype=np.bool_)}
        hot["_kernel"] = buf
    return buf


def _join(buf: dict) -> None:
    """``buf["p_free"]`` and ``buf["p_engaged"]`` made views of one array ``buf["p_all"]``, free blocks first."""
    p_all = np.concatenate([buf["p_free"], buf["p_engaged"]])
    nf = buf["p_free"].shape[0]
    buf["p_all"], buf["p_free"], buf["p_engaged"] = p_all, p_all[:nf], p_all[nf:]


def _propagators(model: dyn.SimModel, buf: dict, stale: np.ndarray) -> tuple:
    """``(p_all, n_free, i_free, i_engaged)`` for the kernel: each system's full-step propagators, free
    (``model.prop``) and engaged (``model.prop_contact_u[model.unique_index]``), as (NCOL, NX) blocks, the free
    ones ``p_all[:n_free]`` (``buf["p_free"]``) and the engaged ones ``p_all[n_free:]`` (``buf["p_engaged"]``), views
    of one array so that the kernel picks a system's block by one index.

    The engaged ones are the model's unique rows, transposed; so are the free ones while every system that
    shares a unique row has the same free propagator (checked when they are gathered, and for the rows that
    ``update_systems`` rewrote, ``stale``): systems of one occupant then share one block that stays in cache.
    Otherwise each system has its own.  The blocks are gathered again when the unique buffers move."""
    contact_u = model.prop_contact_u
    if buf["engaged_of"] is not contact_u:  # first step, or the buffers moved (update_systems compacted them)
        buf["engaged_of"] = contact_u
        buf["p_engaged"] = np.ascontiguousarray(contact_u.transpose(0, 2, 1))
        u = model.unique_index
        p_free = np.zeros_like(buf["p_engaged"])
        p_free[u] = model.prop.transpose(0, 2, 1)        # a later row wins where rows share u: checked next
        if np.array_equal(p_free[u], model.prop.transpose(0, 2, 1)):
            buf["p_free"], buf["i_free"], buf["filled"] = p_free, u, np.zeros(contact_u.shape[0], dtype=bool)
            buf["filled"][u] = True
        else:
            buf["p_free"], buf["i_free"] = np.ascontiguousarray(model.prop.transpose(0, 2, 1)), None
        _join(buf)
        stale = stale[:0]
    if stale.size:                          # compiled (_stale_blocks_kernel); shared blocks: the new filled,
        shared = buf["i_free"] is not None  # the others checked
        if not _stale_blocks_kernel(stale, model.unique_index, model.prop, contact_u, buf["p_engaged"],
                                    buf["p_free"], buf["filled"] if shared else buf["p_free"][:0, 0, 0] > 0,
                                    shared):
            buf["p_free"], buf["i_free"] = np.ascontiguousarray(model.prop.transpose(0, 2, 1)), None
            _join(buf)
    i_free = buf["i_free"]
    if i_free is None:
        i_free = buf.setdefault("arange", np.arange(model.n))
    return buf["p_all"], buf["p_free"].shape[0], i_free, model.unique_index


def step(model: dyn.SimModel, state: dyn.SimState, force_cmd=None) -> tuple[dyn.SimState, dyn.StepOutputs]:
    """:func:`crashseat_env.physics.dynamics.step` through the compiled kernel: the same arguments, checks, state and
    outputs (bit for bit); see the module docstring for what runs compiled and what in NumPy."""
    if model.any_suspension:                # the flight suspension's regions: the reference step
        return dyn.step(model, state, force_cmd)
    new_state, parts = _advance(model, state, force_cmd)
    return new_state, _outputs(model, new_state, *parts)


def step_loads(model: dyn.SimModel, state: dyn.SimState, force_cmd=None) -> tuple[dyn.SimState, tuple]:
    """:func:`step` with only four of its outputs, for callers that read no others (the oracle's schedules):
    ``(state, (lumbar_step_max_N, stroke_m, end_stop_N, end_stop_impact_mps))``, each the array ``step``'s
    outputs carry under that name, bit for bit (:func:`_loads_kernel`: ``_outputs_kernel``'s arithmetic for
    them); the state is ``step``'s.  A model with a flight suspension takes the reference step."""
    if model.any_suspension:
        new_state, out = dyn.step(model, state, force_cmd)
        return new_state, (out.lumbar_step_max_N, out.stroke_m, out.end_stop_N, out.end_stop_impact_mps)
    new_state, (x, _f_abs, _cmd, impact, sub_max, _f_mean, _engaged) = _advance(model, state, force_cmd)
    n = model.n
    lumbar, stroke, f_es = np.empty(n), np.empty(n), np.empty(n)
    p = model.params
    _loads_kernel(x, model._hot["k3"], model._hot["c3"], model._hot["static"], p.stroke_limit_m, p.end_stop_k,
                  p.end_stop_c, lumbar, stroke, f_es)
    if sub_max is not None:                 # the sub-steps' lumbar maxima of the systems re-run (as _outputs)
        idx, maxima = sub_max
        lumbar[idx] = np.maximum(lumbar[idx], maxima[0])
    return new_state, (lumbar, stroke, f_es, impact)


def _advance(model: dyn.SimModel, state: dyn.SimState, force_cmd) -> tuple[dyn.SimState, tuple]:
    """The state after one step of a model without a flight suspension, and the pieces :func:`_outputs` takes
    after the new state: ``(x, f_abs, cmd_report, impact, sub_max, f_mean, engaged)``."""
    p = model.params
    n, h = model.n, model.dt
    if state.x.shape != (n, NX):
        raise ValueError(f"state has {state.x.shape[0]} systems but the model has {n}; "
                         "use the state from initial_state(model)")
    force_cmd = dyn.check_command(force_cmd, n)
    if model.any_offstate:
        force_cmd = dyn.offstate_command(model, force_cmd)
    t = state.t
    x = state.x                             # system-major (N, NX), as the kernel's states are
    if not x.flags.c_contiguous:
        x = np.ascontiguousarray(x)
    if not np.isfinite(t.sum()):
        dyn._raise_non_finite(model, state, np.where(np.isfinite(t)[:, None], state.x, np.nan))
    if model.any_lag:
        cap, mr_new, cmd_report = dyn._capacity(model, state, force_cmd, h)
    else:                                   # without lag: the new MR force is the command, the report the capacity
        mr_new, cap = np.empty(n), np.empty(n)
        _capacity_plain(force_cmd, p.mr_max_force_N, model.is_mrea, p.flea_load_N, mr_new, cap)
        cmd_report = cap
    hot = dyn._hot_arrays(model)
    limit = p.stroke_limit_m
    buf = _buffers(model)
    stale = np.nonzero(hot["stale"])[0]     # rows update_systems rewrote since the last step
    count = _changed_rows(x, limit, hot["contact"], hot["stale"], buf["rows"], buf["start"])
    if count:                               # the seat force and the stroke rate's response of the region
        _set_rows_kernel(buf["rows"], buf["start"], count, model.prop, model.prop_contact_u, model.unique_index,
                         model.absorber_static_N, p.end_stop_k, limit, hot["behind"], hot["bvs"], hot["w_abs"],
                         hot["fconst"], hot["contact"], hot["ride"], hot["stale"])
    z, involved = buf["z"], buf["involved"]
    p_all, n_free, i_free, i_engaged = _propagators(model, buf, stale)
    xn = np.empty((n, NX))
    t_new, a1, f_abs, yield_new, visc_new, floor_vel, engaged = _rows(7, n)
    viscous = hot["any_viscous"]
    _step_kernel(p_all, n_free, i_free, i_engaged, x, t, state.floor_acc_mps2, state.leg_force_N,
                 state.leg_residual_prev_N,
                 hot["fconst"], hot["bvs"], hot["c0"], hot["fmax"], np.ascontiguousarray(cap, dtype=float),
                 model.leg_k0, model.leg_c0, limit, model.pulse_flat, model.pulse_row_offset,
                 p.pulse_table_dt_s, float(p.pulse_table.shape[1] - 1), h, viscous, state.floor_vel_mps,
                 state.ea_yield_energy_J, state.ea_viscous_energy_J,
                 z, xn, t_new, a1, f_abs, yield_new, visc_new, floor_vel, engaged, involved)
    impact = np.zeros(n)
    sub_max = None
    f_mean = f_abs
    if involved.any():                      # end-stop steps: their sub-steps, compiled (_fine_kernel)
        idx = np.nonzero(involved)[0]
        f_mean = f_abs.copy()
        maxima = np.empty((5, idx.size))
        _fine_kernel(idx, x, z, a1, np.ascontiguousarray(cap, dtype=float), model.unique_index, model.prop_fine_u,
                     model.prop_fine_contact_u, dyn._row_constants(model), h, viscous, state.ea_yield_energy_J,
                     state.ea_viscous_energy_J, xn, f_abs, f_mean, yield_new, visc_new, impact, engaged, maxima)
        sub_max = (idx, maxima)
    g = model.leg_geometry
    if g._all_exact_held:
        leg_force = _held_force(g, xn, state.foot_x_m, buf["w"])
        foot_x = state.foot_x_m.copy()
    else:
        leg = leg_mod.response(g, xn[:, _FOOT] - xn[:, _PELVIS], xn[:, _NDOF + _FOOT] - xn[:, _NDOF + _PELVIS],
                               state.foot_x_m, energy=False)
        leg_force = leg.force_N
        foot_x = state.foot_x_m + h * leg.foot_rate_mps
    fleg_res = z[_COL_FLEG].copy()
    new_state = dyn.SimState(xn, t_new, mr_new, leg_force, fleg_res, yield_new, visc_new, a1, floor_vel, foot_x,
                             state.step_count + 1)
    # the reference's check (every sum finite) where a number is not small enough for any sum to be finite
    if not _all_below(_FINITE_BOUND / (n * (NX + 7)), xn, leg_force, yield_new, visc_new, foot_x, floor_vel, mr_new,
                      state.mr_force_N) and \
            not np.isfinite(np.ascontiguousarray(xn.T).sum() + leg_force.sum() + yield_new.sum() + visc_new.sum() + foot_x.sum()
                       + floor_vel.sum() + mr_new.sum() + state.mr_force_N.sum()):
        extra = np.stack([leg_force, yield_new, visc_new, foot_x, floor_vel, mr_new, state.mr_force_N], axis=1)
        dyn._raise_non_finite(model, state, np.concatenate([xn, extra], axis=1))
    return new_state, (xn, f_abs, cmd_report, impact, sub_max, f_mean, engaged)


# ------------------------------------------------------------------------------------------- the row copy
@numba.njit(cache=True)
def _copy_batch_last(dst, src, idx, rows):
    """``d[:, idx] = s[:, rows]`` for each pair of (K, N) arrays of the tuples ``dst`` and ``src`` (a 1-D row is
    passed as a (1, N) view); the destination's systems ``idx`` are distinct and its arrays are not the source's."""
    for a in range(len(dst)):
        d = dst[a]
        s = src[a]
        for k in range(d.shape[0]):
            for q in range(idx.shape[0]):
                d[k, idx[q]] = s[k, rows[q]]


@numba.njit(cache=True)
def _copy_system_major(dst, src, idx, rows):
    """``d[idx] = s[rows]`` for each pair of (N, K) arrays of the tuples ``dst`` and ``src``, the entries past a
    narrower source's width set to 0 (a pulse table's, as ``rows._set_param_rows`` writes it)."""
    for a in range(len(dst)):
        d = dst[a]
        s = src[a]
        ks = s.shape[1]
        for q in range(idx.shape[0]):
            i = idx[q]
            r = rows[q]
            for k in range(d.shape[1]):
                d[i, k] = s[r, k] if k < ks else 0.0


@numba.njit(cache=True)
def _batch_flags(is_mrea, lag, offstate_yield, suspension_k, exact, sliding, c0):
    """The model's batch-wide flags in one pass: any MR lag, any suspension, any off-state yield, every leg exact
    with the foot held, any MR viscous term (``dynamics._refresh_flags``' tests, the same comparisons)."""
    any_lag = any_susp = any_off = any_visc = False
    all_held = True
    for s in range(is_mrea.shape[0]):
        m = is_mrea[s]
        any_lag |= m and lag[s] > 0
        any_off |= m and offstate_yield[s] > 0
        any_susp |= suspension_k[s] > 0
        all_held &= exact[s] >= 0.5 and not sliding[s] > 0.5
        any_visc |= c0[s] > 0
    return any_lag, any_susp, any_off, all_held, any_visc


class RowCopy:
    """The compiled row copy that :func:`crashseat_env.physics.rows.update_systems_from` takes as ``copy``: the
    model's per-system numbers of a reset written in one call per layout (batch-last rows, system-major blocks)
    and per :attr:`SLOTS` arrays, instead of one NumPy operation per array; the same values, bit for bit (a
    copy).  ``pack`` turns a plan's arrays into the calls' tuples once (the plan is cached); ``flags``
    recomputes the batch-wide flags in one pass."""

    #: the tuples' length: every call passes this many pairs (the rest empty (0, 0) arrays, which copy nothing), so
    #: that each loop compiles once (a tuple of another length is another signature, and a long tuple compiles
    #: slowly: 1.3 to 1.5 s at 32 against 0.4 to 0.7 s at 8)
    SLOTS = 8
    _EMPTY = np.empty((0, 0))

    def pack(self, dst: tuple, src: tuple) -> tuple:
        """``((dst chunk, src chunk), ...)``: the pairs in tuples of :attr:`SLOTS`, padded."""
        out = []
        for a in range(0, len(dst), self.SLOTS):
            pad = (self._EMPTY,) * (self.SLOTS - len(dst[a:a + self.SLOTS]))
            out.append((tuple(dst[a:a + self.SLOTS]) + pad, tuple(src[a:a + self.SLOTS]) + pad))
        return tuple(out)

    @staticmethod
    def batch_last(chunks: tuple, idx: np.ndarray, rows: np.ndarray) -> None:
        for d, s in chunks:
            _copy_batch_last(d, s, idx, rows)

    @staticmethod
    def system_major(chunks: tuple, idx: np.ndarray, rows: np.ndarray) -> None:
        for d, s in chunks:
            _copy_system_major(d, s, idx, rows)

    @staticmethod
    def flags(is_mrea, lag, offstate_yield, suspension_k, exact, sliding, c0) -> tuple:
        return _batch_flags(is_mrea, lag, offstate_yield, suspension_k, exact, sliding, c0)


#: The row copy of the compiled backend (``update_systems_from(..., copy=ROW_COPY)``).
ROW_COPY = RowCopy()


@numba.njit(cache=True)
def _restart_kernel(rows, x, t, mr_force, leg_force, leg_res_prev, yield_energy, visc_energy, floor_acc, floor_vel,
                    foot_x, pulse_table, pulse_dt, pulse_dv, horiz, absorber_static, rc, k_boot, c_boot, height0):
    """``dynamics.reset_system_rows`` of systems ``rows`` of the state arrays (in place), and what the rows' first
    outputs are computed from: ``(ok, kept, coefficients, zeros)``, ``kept`` (7, k) their floor acceleration and
    velocity, foot position, absorber force, boot stiffness and damping and leg height, ``coefficients`` their
    columns of the row constants ``rc`` (R, k), ``zeros`` (12 + NX, k): the state's and outputs' zero arrays (its
    first 12 rows) and the state's ``x`` (the other NX, transposed by the caller).  ``ok`` False, and nothing
    written, if a row is outside the batch."""
    k = rows.size
    n, nx = x.shape
    for j in range(k):
        if rows[j] < 0 or rows[j] >= n:
            return False, np.zeros((7, 0)), np.zeros((rc.shape[0], 0)), np.zeros((12 + nx, 0))
    kept = np.empty((7, k))
    g = np.empty((rc.shape[0], k))
    for j in range(k):
        s = rows[j]
        for c in range(nx):
            x[s, c] = 0.0
        t[s] = 0.0
        mr_force[s] = 0.0
        leg_force[s] = 0.0
        leg_res_prev[s] = 0.0
        yield_energy[s] = 0.0
        visc_energy[s] = 0.0
        # pulses.pulse_accel at t = 0 on the table's first two samples, its operations in its order
        pos = 0.0 / pulse_dt[s]
        i0 = int(min(max(pos, 0.0), 0.0))
        frac = pos - i0
        a = pulse_table[s, i0] * (1.0 - frac) + pulse_table[s, i0 + 1] * frac
        floor_acc[s] = kept[0, j] = a if (pos >= 0) & (pos < 1) else 0.0
        floor_vel[s] = kept[1, j] = -pulse_dv[s]
        foot_x[s] = kept[2, j] = horiz[s]
        kept[3, j] = absorber_static[s]
        kept[4, j] = k_boot[s]
        kept[5, j] = c_boot[s]
        kept[6, j] = height0[s]
        for r in range(rc.shape[0]):
            g[r, j] = rc[r, s]
    return True, kept, g, np.zeros((12 + nx, k))


def restart_rows(model: dyn.SimModel, state: dyn.SimState, rows) -> tuple:
    """:func:`crashseat_env.physics.dynamics.restart_rows` in two compiled calls: systems ``rows`` of ``state`` back at
    the 1 g equilibrium (in place) with what their first outputs need gathered, then those outputs through
    :func:`_outputs_kernel` (the step's outputs kernel, its arguments in the step's layouts: no compilation of its
    own); bit for bit the reference's state rows and outputs, no array shared between the two.  A model with a
    flight suspension, or a pulse table of fewer than two samples, takes the reference."""
    rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
    p = model.params
    if model.any_suspension or p.pulse_table.shape[1] < 2 or rows.size == 0:
        return dyn.restart_rows(model, state, rows)
    g = model.leg_geometry
    ok, kept, rc, z = _restart_kernel(
        rows, state.x, state.t, state.mr_force_N, state.leg_force_N, state.leg_residual_prev_N,
        state.ea_yield_energy_J, state.ea_viscous_energy_J, state.floor_acc_mps2, state.floor_vel_mps,
        state.foot_x_m, p.pulse_table, p.pulse_table_dt_s, p.pulse_dv_mps, g.horiz_m, model.absorber_static_N,
        dyn._row_constants(model), p.k_boot, p.c_boot, g.height0_m)
    if not ok:
        raise ValueError(f"restart_rows: indices must be in [0, {model.n}), got {rows.tolist()}")
    k = rows.size
    floor_acc, floor_vel, foot_x, f_abs, k_boot, c_boot, height0 = kept
    x = z[12:].T.copy()                     # (k, NX) C-contiguous zeros, as state_rows gives
    started = dyn.SimState(x, z[0], z[1], z[2], z[3], z[4], z[5], floor_acc, floor_vel, foot_x, state.step_count)
    f3 = np.empty((3, k + 1))[:, :k]        # the step's layout (rows of a wider block): its compiled kernel
    outs = list(np.empty((16, k)))
    over = np.empty(k, dtype=np.bool_)
    _outputs_kernel(x, f_abs, rc[dyn._R_C0], f_abs, rc[dyn._R_K3], rc[dyn._R_C3], rc[dyn._R_STATIC], rc[dyn._R_M],
                    rc[dyn._R_KB], rc[dyn._R_CB], k_boot, c_boot, rc[dyn._R_LIMIT], rc[dyn._R_K_ES],
                    rc[dyn._R_C_ES], floor_vel, height0, z[4], z[5], f3, *outs[:14], over, *outs[14:])
    f_butt, stroke, stroke_rate, f_es, ea, seat_acc, head_acc, lumbar, buttocks, boot, seat_vel, ea_energy, \
        seat_abs, head_abs, dri, dri_pelvis = outs
    out = dyn.outputs_of(
        t_s=z[6], lumbar_N=lumbar, lumbar_step_max_N=lumbar, cervical_N=f3[0], thoracic_N=f3[1],
        buttocks_N=buttocks, boot_N=boot, leg_N=z[7], ea_force_N=ea, ea_command_N=z[8],
        end_stop_N=f_es, end_stop_impact_mps=z[8], stroke_m=stroke, stroke_rate_mps=stroke_rate,
        seat_acc_mps2=seat_acc, floor_acc_mps2=floor_acc.copy(), head_acc_mps2=head_acc, seat_vel_mps=seat_vel,
        floor_vel_mps=floor_vel.copy(), ea_energy_J=ea_energy, ea_yield_energy_J=z[9],
        ea_viscous_energy_J=z[10], dri_deflection_m=dri,
        dri_pelvis_deflection_m=dri_pelvis, ea_coulomb_mean_N=f_abs.copy(), end_stop_engaged_s=z[11],
        seat_acc_abs_step_max_mps2=seat_abs, head_acc_abs_step_max_mps2=head_abs,
        dri_step_max_m=dri, dri_pelvis_step_max_m=dri_pelvis, leg_over_centre=over)
    return started, out


# ------------------------------------------------------------------------- the schedule rollout (the oracle's)
@numba.njit(cache=True)
def _loads_pre(force_cmd, mr_max, is_mrea, flea_load, mr_new, cap,
               limit, contact, stale, rows, start, prop, contact_u, unique_index, absorber_static, end_stop_k,
               behind, bvs, w_abs, fconst, ride,
               p_all, n_free, i_free, x, t, a0, leg_force, leg_res_prev, c0, fmax, leg_k0, leg_c0,
               pulse_flat, pulse_offset, pulse_dt, k_last, h, viscous, floor_vel, yield_energy, visc_energy,
               z, xn, t_new, a1, f_abs, yield_new, visc_new, floor_vel_new, engaged, involved,
               pf, pfc, rc, f_mean, impact, maxima, sub_idx,
               foot_x, rsat_sq, height0, sum_sq, inv_2ll, diff_sq, inv_2lt, delta_a, ddot_a,
               cphi_o, cpsi_o, h_o, r2_o, r_o, dd_o):
    """One step of :func:`step_loads` up to NumPy's ``arccos`` and ``arctan2`` of the held leg, for a model
    without MR lag, off-state yield or a flight suspension, with every leg exact and held and no stale rows:
    the same compiled kernels in the same order (``_capacity_plain``, ``_changed_rows``, ``_set_rows_kernel``,
    ``_step_kernel``, ``_fine_kernel`` of the systems involved, ``_held_leg_pre``); returns how many systems
    took sub-steps (their indices in ``sub_idx``, their maxima in ``maxima[:, :m]``)."""
    _capacity_plain(force_cmd, mr_max, is_mrea, flea_load, mr_new, cap)
    count = _changed_rows(x, limit, contact, stale, rows, start)
    if count:
        _set_rows_kernel(rows, start, count, prop, contact_u, unique_index, absorber_static, end_stop_k, limit,
                         behind, bvs, w_abs, fconst, contact, ride, stale)
    _step_kernel(p_all, n_free, i_free, unique_index, x, t, a0, leg_force, leg_res_prev, fconst, bvs, c0, fmax,
                 cap, leg_k0, leg_c0, limit, pulse_flat, pulse_offset, pulse_dt, k_last, h, viscous, floor_vel,
                 yield_energy, visc_energy, z, xn, t_new, a1, f_abs, yield_new, visc_new, floor_vel_new, engaged,
                 involved)
    m = 0
    for s in range(involved.shape[0]):
        impact[s] = 0.0
        if involved[s]:
            sub_idx[m] = s
            m += 1
    if m:
        _fine_kernel(sub_idx[:m], x, z, a1, cap, unique_index, pf, pfc, rc, h, viscous, yield_energy, visc_energy,
                     xn, f_abs, f_mean, yield_new, visc_new, impact, engaged, maxima[:, :m])
    _held_leg_pre(xn, foot_x, rsat_sq, height0, sum_sq, inv_2ll, diff_sq, inv_2lt, delta_a, ddot_a,
                  cphi_o, cpsi_o, h_o, r2_o, r_o, dd_o)
    return m


@numba.njit(cache=True)
def _loads_post(c_hip, c_knee, scale, dd_a, jh_a, jk_a, e1_a, tn_a, e2_a, flex_a, leg_force_new,
                bound, xn, yield_new, visc_new, foot_x, floor_vel_new, mr_new, mr_old,
                k3, c3, static, limit, k_es, c_es, lumbar, stroke, f_es, sub_idx, m, maxima, impact,
                z, leg_res_new, k, lumbar_rec, peak, stroke_max, hit, impact_max):
    """The rest of one step of :func:`step_loads` (``_held_leg_post``, the leg's remainder kept, the loads of
    ``_loads_kernel`` with the sub-steps' lumbar maxima) and ``rollout.rollout_loads``' record and folds of
    step ``k``; returns ``_all_below``'s verdict (False: the caller applies the reference's finiteness check)."""
    _held_leg_post(c_hip, c_knee, scale, dd_a, jh_a, jk_a, e1_a, tn_a, e2_a, flex_a, leg_force_new)
    ok = _all_below(bound, xn, leg_force_new, yield_new, visc_new, foot_x, floor_vel_new, mr_new, mr_old)
    n = xn.shape[0]
    for s in range(n):
        leg_res_new[s] = z[_COL_FLEG, s]
    _loads_kernel(xn, k3, c3, static, limit, k_es, c_es, lumbar, stroke, f_es)
    for q in range(m):
        s = sub_idx[q]
        lumbar[s] = _np_max(lumbar[s], maxima[0, q])
    for s in range(n):
        lum = lumbar[s]
        lumbar_rec[k, s] = lum
        if lum > peak[s]:
            peak[s] = lum
        stroke_max[s] = _np_max(stroke_max[s], stroke[s])
        hit[s] = hit[s] | (impact[s] > 0) | (f_es[s] > 0)
        impact_max[s] = _np_max(impact_max[s], impact[s])
    return ok


def fused_loads_ok(model: dyn.SimModel) -> bool:
    """Whether :func:`rollout_loads` runs ``model`` fused (no MR lag, off-state yield or flight suspension,
    every leg exact and held); else it steps :func:`step_loads`."""
    return not (model.any_suspension or model.any_lag or model.any_offstate) and \
        model.leg_geometry._all_exact_held


def rollout_loads(model: dyn.SimModel, cmds: np.ndarray, lumbar, peak, stroke_max, hit, impact_max) -> None:
    """``rollout.rollout_loads`` on this backend (``cmds`` (T, N) checked, C-contiguous floats): the first step
    by :func:`step_loads` (it builds the model's step cache), the others by two compiled calls around NumPy's
    ``arccos``, ``arctan2`` and ``expm1`` (:func:`_loads_pre`, :func:`_loads_post`): the same kernels on the
    same arrays in the same order as :func:`step_loads`, so the same numbers bit for bit
    (tests/test_oracle_fast.py).  Records ``lumbar`` (T, N) and folds the four summaries in place."""
    n_steps, n = cmds.shape
    state = dyn.initial_state(model)
    for k in range(n_steps):
        hot = model._hot
        if k and fused_loads_ok(model) and hot and not hot["stale"].any():
            break
        state, (lum, stroke, f_es, impact) = step_loads(model, state, cmds[k])
        lumbar[k] = lum
        np.copyto(peak, np.where(lum > peak, lum, peak))
        np.maximum(stroke_max, stroke, out=stroke_max)
        hit |= (impact > 0) | (f_es > 0)
        np.maximum(impact_max, impact, out=impact_max)
    else:
        return
    p, g = model.params, model.leg_geometry
    hot = dyn._hot_arrays(model)
    buf = _buffers(model)
    p_all, n_free, i_free, unique_index = _propagators(model, buf, np.empty(0, dtype=np.intp))
    rc = dyn._row_constants(model)
    w = buf["w"]
    cur = [np.ascontiguousarray(state.x), state.t, state.floor_acc_mps2, state.leg_force_N,
           state.leg_residual_prev_N, state.ea_yield_energy_J, state.ea_viscous_energy_J, state.floor_vel_mps,
           state.mr_force_N]
    nxt = [np.empty((n, NX))] + _rows(8, n)
    foot_x = state.foot_x_m.copy()
    cap, f_abs, f_mean, impact, engaged, lum, stroke, f_es = _rows(8, n)
    involved = buf["involved"]
    maxima = np.empty((5, n))
    sub_idx = np.empty(n, dtype=np.intp)
    bound = _FINITE_BOUND / (n * (NX + 7))
    k_last = float(p.pulse_table.shape[1] - 1)
    viscous = hot["any_viscous"]
    for k in range(k, n_steps):
        x, t, a0, leg_f, leg_res, y_e, v_e, fv, mr_old = cur
        xn, t_new, a1, leg_new, res_new, y_new, v_new, fv_new, mr_new = nxt
        m = _loads_pre(cmds[k], p.mr_max_force_N, model.is_mrea, p.flea_load_N, mr_new, cap,
                       p.stroke_limit_m, hot["contact"], hot["stale"], buf["rows"], buf["start"], model.prop,
                       model.prop_contact_u, unique_index, model.absorber_static_N, p.end_stop_k,
                       hot["behind"], hot["bvs"], hot["w_abs"], hot["fconst"], hot["ride"],
                       p_all, n_free, i_free, x, t, a0, leg_f, leg_res, hot["c0"], hot["fmax"], model.leg_k0,
                       model.leg_c0, model.pulse_flat, model.pulse_row_offset, p.pulse_table_dt_s, k_last,
                       model.dt, viscous, fv, y_e, v_e,
                       buf["z"], xn, t_new, a1, f_abs, y_new, v_new, fv_new, engaged, involved,
                       model.prop_fine_u, model.prop_fine_contact_u, rc, f_mean, impact, maxima, sub_idx,
                       foot_x, g._rsat_sq, g.height0_m, g._sum_sq, g._inv_2ll, g._diff_sq, g._inv_2lt,
                       w[_W_DELTA], w[_W_DELTA_DOT], w[_W_CPHI], w[_W_CPSI], w[_W_H], w[_W_R2], w[_W_R], w[_W_DDOT])
        np.arccos(w[_W_CPHI], out=w[_W_PHI])
        np.arccos(w[_W_CPSI], out=w[_W_PSI])
        np.arctan2(w[_W_H], foot_x, out=w[_W_AT])
        _held_leg_mid(foot_x, g.alpha0, g.phi0, g._diff_sq, g._inv_2lt, g._ll, w[_W_H], w[_W_R2], w[_W_R],
                      w[_W_CPHI], w[_W_CPSI], w[_W_AT], w[_W_PSI], w[_W_PHI], w[_W_JH], w[_W_JK], w[_W_E1],
                      w[_W_TN], w[_W_E2], w[_W_FLEX])
        np.expm1(w[_W_E1], out=w[_W_E1])
        np.expm1(w[_W_E2], out=w[_W_E2])
        ok = _loads_post(g.c_hip, g.c_knee, g.scale, w[_W_DDOT], w[_W_JH], w[_W_JK], w[_W_E1], w[_W_TN],
                         w[_W_E2], w[_W_FLEX], leg_new, bound, xn, y_new, v_new, foot_x, fv_new, mr_new, mr_old,
                         hot["k3"], hot["c3"], hot["static"], p.stroke_limit_m, p.end_stop_k, p.end_stop_c,
                         lum, stroke, f_es, sub_idx, m, maxima, impact, buf["z"], res_new, k, lumbar, peak,
                         stroke_max, hit, impact_max)
        if not ok and not np.isfinite(np.ascontiguousarray(xn.T).sum() + leg_new.sum() + y_new.sum()
                                      + v_new.sum() + foot_x.sum() + fv_new.sum() + mr_new.sum() + mr_old.sum()):
            old = dyn.SimState(x, t, mr_old, leg_f, leg_res, y_e, v_e, a0, fv, foot_x, state.step_count + k)
            extra = np.stack([leg_new, y_new, v_new, foot_x, fv_new, mr_new, mr_old], axis=1)
            dyn._raise_non_finite(model, old, np.concatenate([xn, extra], axis=1))
        cur, nxt = nxt, cur
