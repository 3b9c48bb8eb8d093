"""The end-stop sub-steps (dynamics._fine_steps): batch independence and agreement with the straightforward path.

Steps that enter or leave the end-stop are re-run in FINE_SUBSTEPS sub-steps for the systems involved only.  The
fast implementation lays the sub-steps' inputs out once, gives each system its own propagator (free or engaged)
within one product, and, for a few systems, takes the Coulomb force in Python floats; all of that must give
each system, bit for bit, what the straightforward loop below gives it, whatever batch it is in.
"""
import dataclasses

import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems
from crashseat_env.physics.dynamics import COL_A0, COL_DFLEG, COL_FLEG, COL_FSEAT, NCOL, NX, SEAT, VS
from crashseat_env.physics.params import make_params

OCCUPANTS = ("5F", "50M", "95M", 120.0)
PULSES = ("paper", "severe", "far27", "sled")
N_TWINS = 10                 # identical systems that reach the stop together: more than _SCALAR_MAX_SYSTEMS
N_STEPS = 150


def _batch_params():
    """Every occupant x pulse x absorber (the passive ones mostly never reach the stop), then twins."""
    combos = [(o, p, a) for o in OCCUPANTS for p in PULSES for a in ("mrea", "passive")]
    combos += [("50M", "sled", "mrea")] * N_TWINS
    lag = [0.01 if i % 5 == 0 and i < len(combos) - N_TWINS else 0.0 for i in range(len(combos))]
    return make_params(occupant=[c[0] for c in combos], pulse=[c[1] for c in combos],
                       absorber=[c[2] for c in combos], mr_lag_s=lag)


def _commands(n):
    gen = np.random.default_rng(3)
    cmd = gen.uniform(0.0, 12e3, (N_STEPS, n))
    cmd[gen.random((N_STEPS, n)) < 0.15] = 0.0
    cmd[:, n - N_TWINS:] = cmd[:, n - N_TWINS:n - N_TWINS + 1]      # the twins share their commands
    return cmd


def _run(params, cmd):
    model = dyn.build_model(params)
    state = dyn.initial_state(model)
    outs = []
    for k in range(cmd.shape[0]):
        state, out = dyn.step(model, state, cmd[k])
        outs.append(np.stack([np.asarray(getattr(out, f.name), dtype=float) for f in dataclasses.fields(out)]))
    return np.array(outs), np.asarray(state.x)


def _assert_bitwise(a, b, what=""):
    """Equal values, zeros of the same sign (a NaN's sign is not defined by IEEE arithmetic)."""
    np.testing.assert_array_equal(a, b, err_msg=what)
    number = ~np.isnan(a)
    assert np.array_equal(np.signbit(a)[number], np.signbit(b)[number]), f"signs of zeros differ {what}"


def test_batch_partly_at_the_stop_gives_each_system_its_trajectory_alone(monkeypatch):
    params = _batch_params()
    n = params.n
    cmd = _commands(n)
    sizes, mixed = [], []
    fine, product = dyn._fine_steps, dyn._product

    def count_fine(model, idx, *args):
        sizes.append(idx.size)
        return fine(model, idx, *args)

    def count_mixed(A, z, out=None):
        mixed.append(isinstance(A, tuple))
        return product(A, z, out)

    monkeypatch.setattr(dyn, "_fine_steps", count_fine)
    monkeypatch.setattr(dyn, "_product", count_mixed)
    outs, x = _run(params, cmd)
    # the batch exercised what it is meant to: steps with only some systems re-run, more of them than the
    # Python-float path takes, and sub-steps with some of those systems engaged and others free
    assert sizes and max(sizes) > dyn._SCALAR_MAX_SYSTEMS and min(sizes) < n
    assert any(mixed)
    sizes.clear()
    for i in range(n):
        alone, x_alone = _run(params.select(np.array([i])), cmd[:, i:i + 1])
        _assert_bitwise(outs[:, :, i:i + 1], alone, f"system {i}")
        _assert_bitwise(x[i:i + 1], x_alone, f"system {i}")
    assert max(sizes) == 1                  # alone, each system takes the Python-float path


# --- the straightforward path: the sub-step loop as it was first written (two exact steps per sub-step), its
# sums over the sub-steps taken in sequence ---

def _reference_exact_step(A, z, cap, bvs, c0=None, fmax=None):
    xn = np.einsum("jin,jn->in", A, z)
    f_req = xn[VS] / bvs
    np.negative(f_req, out=f_req)
    f_abs = np.minimum(np.maximum(f_req, -cap), cap)
    if c0 is not None:
        f_abs = dyn.device_limit(f_abs, f_req, bvs, c0, fmax, -z[VS])
    xn += A[COL_FSEAT] * f_abs
    stuck = f_abs == f_req
    xn[VS][stuck] = 0.0
    keep_stroke = stuck & (z[VS] == 0.0)
    if keep_stroke.any():
        np.copyto(xn[SEAT], z[SEAT], where=keep_stroke)
    return xn, f_abs


def _sum_in_sequence(rows):
    """Sum over the sub-steps (axis 0), one after the other from 0.  (``rows.sum(axis=0)``, as first written,
    sums a lone system's sub-steps pairwise and a batch's in sequence: a system alone and in a batch could
    differ in the last bit of its impulse and works, as the first test here found.)"""
    total = np.zeros(rows.shape[1:])
    for row in rows:
        total += row
    return total


def _reference_fine_steps(model, idx, z_step, a1, cap, w_abs, c0, fmax):
    p = model.params
    limit = p.stroke_limit_m[idx]
    k_es, c_es = p.end_stop_k[idx], p.end_stop_c[idx]
    u = model.unique_index[idx]
    free, engaged_prop = (np.ascontiguousarray(q[u].transpose(2, 1, 0))
                          for q in (model.prop_fine_u, model.prop_fine_contact_u))
    h_sub = model.dt / dyn.FINE_SUBSTEPS
    m_sys = idx.size
    k3, c3 = p.k_lumbar[idx], p.c_lumbar[idx]
    k1, c1 = p.k_cervical[idx], p.c_cervical[idx]
    kb, cb = p.k_buttocks[idx], p.c_buttocks[idx]
    m = model.masses[idx]
    a0, da = z_step[COL_A0], a1 - z_step[COL_A0]
    fleg_res, dl = z_step[COL_FLEG], z_step[COL_DFLEG]
    z = z_step.copy()
    x = z_step[:NX]
    xs = np.empty((dyn.FINE_SUBSTEPS + 1, NX, m_sys))
    forces = np.empty((dyn.FINE_SUBSTEPS, m_sys))
    contacts = np.empty((dyn.FINE_SUBSTEPS, m_sys), dtype=bool)
    xs[0] = x
    for j in range(dyn.FINE_SUBSTEPS):
        z[:NX] = x
        z[COL_A0] = a0 + da * (j / dyn.FINE_SUBSTEPS)
        z[COL_FLEG] = fleg_res + dl * (j / dyn.FINE_SUBSTEPS)
        z[COL_FSEAT] = w_abs
        contact = -x[SEAT] > limit
        xn, f_abs = _reference_exact_step(free, z, cap, free[COL_FSEAT, VS], c0, fmax)
        if contact.any():
            z[COL_FSEAT] = w_abs - k_es * limit
            xc, fc = _reference_exact_step(engaged_prop, z, cap, engaged_prop[COL_FSEAT, VS], c0, fmax)
            xn = np.where(contact, xc, xn)
            f_abs = np.where(contact, fc, f_abs)
        xs[j + 1] = xn
        forces[j] = f_abs
        contacts[j] = contact
        x = xn
    ends = xs[1:]
    strokes = -xs[:, SEAT]
    work = _sum_in_sequence(forces * (strokes[1:] - strokes[:-1]))
    vs = xs[:, VS]
    visc_work = _sum_in_sequence((0.5 * h_sub) * c0 * (vs[:-1] ** 2 + vs[1:] ** 2))
    impulse = _sum_in_sequence(forces)
    engaged = contacts.sum(axis=0).astype(np.float64)
    entering = (~contacts) & (strokes[1:] > limit)
    first = np.argmax(entering, axis=0)
    impact = np.where(entering.any(axis=0), -vs[1:][first, np.arange(m_sys)], 0.0)
    pen = strokes[1:] - limit
    v_end = vs[1:]
    f_es = np.where(pen > 0, np.maximum(k_es * pen - c_es * v_end, 0.0), 0.0)
    f_butt = kb * (ends[:, SEAT] - ends[:, dyn.PELVIS]) + cb * (v_end - ends[:, dyn.NDOF + dyn.PELVIS])
    seat_acc = (-f_butt + forces - c0 * v_end + w_abs + f_es) / m[:, SEAT]
    head_acc = (k1 * (ends[:, dyn.THORAX] - ends[:, dyn.HEAD])
                + c1 * (ends[:, dyn.NDOF + dyn.THORAX] - ends[:, dyn.NDOF + dyn.HEAD])) / m[:, dyn.HEAD]
    lumbar = (k3 * (ends[:, dyn.PELVIS] - ends[:, dyn.ABDOMEN])
              + c3 * (ends[:, dyn.NDOF + dyn.PELVIS] - ends[:, dyn.NDOF + dyn.ABDOMEN]))
    maxima = np.stack([lumbar.max(axis=0), np.abs(seat_acc).max(axis=0), np.abs(head_acc).max(axis=0),
                       ends[:, dyn.DRI_X].max(axis=0), ends[:, dyn.DRI_PELVIS_X].max(axis=0)])
    maxima[0] += model.static_load_N[idx, 2]
    return x, impulse / dyn.FINE_SUBSTEPS, forces[-1], work, visc_work, impact, maxima, engaged * h_sub


@pytest.mark.parametrize("scalar_max", [0, None, 10 ** 6], ids=["arrays", "default", "python-floats"])
def test_fine_steps_equal_the_straightforward_path(monkeypatch, scalar_max):
    """Every re-run step of a mixed batch, with resets to other scenarios midway, equals the reference's."""
    if scalar_max is not None:
        monkeypatch.setattr(dyn, "_SCALAR_MAX_SYSTEMS", scalar_max)
    params = _batch_params()
    n = params.n
    cmd = _commands(n)
    fine = dyn._fine_steps
    checked = []

    def checked_fine(model, idx, z, a1, cap):
        hot = model._hot
        ref = _reference_fine_steps(model, idx, z[:, idx], a1, cap, hot["w_abs"][idx], hot["c0"][idx],
                                    hot["fmax"][idx])
        got = fine(model, idx, z, a1, cap)
        for k, (r, g) in enumerate(zip(ref, got)):
            if g is not None:               # the viscous work is left out of a batch without viscous terms
                _assert_bitwise(r, g, f"output {k} of the sub-steps of systems {idx.tolist()}")
        checked.append(idx.size)
        return got

    monkeypatch.setattr(dyn, "_fine_steps", checked_fine)
    model = dyn.build_model(params)
    state = dyn.initial_state(model)
    others = dyn.build_model(params.select(np.arange(n)[::-1]))
    for k in range(N_STEPS):
        if k == 90:                         # a third of the systems start again as other scenarios
            idx = np.arange(0, n, 3)
            update_systems(model, idx, source=others, source_rows=idx)
            mask = np.zeros(n, dtype=bool)
            mask[idx] = True
            state = dyn.reset_systems(model, state, mask)
        state, _ = dyn.step(model, state, cmd[k])
    assert len(checked) >= 15 and max(checked) > 8


def _random_exact_step_case(gen, n):
    """Propagators and states with the special values the force's clipping meets: zero capacity, stuck
    seats (zero stroke rate), passive rows (no viscous term, no force cap), forces right at the limits."""
    A = gen.normal(0.0, 0.3, (NCOL, NX, n))
    bvs = gen.uniform(1e-5, 1e-3, n)
    A[COL_FSEAT, VS] = bvs
    z = gen.normal(0.0, 1.0, (NCOL, n))
    z[VS, gen.random(n) < 0.3] = 0.0
    cap = gen.uniform(0.0, 3e3, n)
    cap[gen.random(n) < 0.3] = 0.0
    c0 = np.where(gen.random(n) < 0.3, 0.0, gen.uniform(500.0, 3e3, n))
    fmax = np.where(c0 > 0, gen.uniform(1e3, 2e4, n), np.inf)
    return A, z, cap, bvs, c0, fmax


@pytest.mark.parametrize("seed", range(4))
def test_exact_step_python_floats_equal_the_array_path(seed):
    gen = np.random.default_rng(seed)
    n = 7
    A, z, cap, bvs, c0, fmax = _random_exact_step_case(gen, n)
    z[:, 2] = 0.0                           # at rest: a stuck seat that keeps its stroke
    cap[2] = 0.0
    if seed == 3:
        z[VS, 5] = np.nan                   # a non-finite state: the Python-float path hands over to the arrays
        z[SEAT, 6] = np.inf
    with np.errstate(invalid="ignore"):
        ref = _reference_exact_step(A, z, cap, bvs, c0, fmax)
    k = c0 * bvs
    limits = (-bvs, -cap, k, 1.0 - k, np.stack([fmax, -fmax]), -c0)
    consts = [(-b, -cp, cp, kk, 1.0 - kk, fm, -fm, -c) for b, cp, kk, fm, c in zip(bvs, cap, k, fmax, c0)]
    for lim in (limits, limits + (consts,)):
        with np.errstate(invalid="ignore"):
            got = dyn._exact_step(A, z, cap, bvs, c0, fmax, lim, (np.empty((NX, n)), np.empty(n)))
        for r, g in zip(ref, got):
            _assert_bitwise(r, g)
    assert np.any(ref[0][VS] == 0.0)        # the case did exercise sticking
