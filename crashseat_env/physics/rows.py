"""Updating a built model's systems in place: the environments' reset path.

This module owns the row storage's writes: :func:`update_systems` (new parameters for some systems, their
propagators built or copied), :func:`update_systems_from` (rows copied from other built models, the row library's,
and the per-episode fields, :data:`EPISODE_FIELDS`, set: one plan of array copies per layout, cached on the
model), and the bookkeeping of the shared ``*_u`` propagator buffers.  The equations, the step and the step's
cache are :mod:`crashseat_env.physics.dynamics`'s; a write here marks the rows it rewrote stale in that cache,
and the next step refreshes them.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .dynamics import (_LABEL_FIELDS, _LEG_FIELDS, _MODEL_ROW_FIELDS, _NUMERIC_PARAM_FIELDS, _PARAM_FIELDS, _R_C0,
                       SimModel, _hot_set_coefficients, _is_packed, _row_constants, build_model)
from .params import SimParams

def update_systems(model: SimModel, idx, new_params: SimParams | None = None, *, source: SimModel | None = None,
                   source_rows=None) -> None:
    """Replace the parameters of systems ``idx`` by ``new_params`` (one row each), **in place**.

    This is the environment's reset path: only the changed systems' propagators are computed.  Or they are
    copied from ``source``, a model built earlier (for instance of a batch of next episodes), rows
    ``source_rows`` (default: all of it), in which case ``new_params`` is not needed.  The caller resets the
    systems' states afterwards (:func:`reset_systems`).
    """
    idx = np.atleast_1d(np.asarray(idx, dtype=np.intp))
    _check_indices(idx, model.n)
    if source is None:
        if new_params is None:
            raise ValueError("update_systems needs new_params or a prebuilt source model")
        if new_params.n != idx.size:
            raise ValueError(f"update_systems: {idx.size} indices but {new_params.n} parameter rows")
        if idx.size == 0:
            return
        if float(new_params.pulse_table_dt_s.min()) <= 0:
            raise ValueError("pulse table step must be positive")
        source = build_model(new_params, model.dt)
    update_systems_from(model, [(idx, source, np.arange(source.n) if source_rows is None else source_rows)])


#: The per-episode parameters: the pulse and the MR lag.  They shape no propagator, so a reset may copy a
#: system's other rows from a model built for another pulse and lag, and then set these
#: (:func:`update_systems_from` with ``episode``).
EPISODE_FIELDS = ("pulse_name", "pulse_table", "pulse_table_dt_s", "pulse_dv_mps", "pulse_peak_g", "pulse_duration_s",
                  "mr_lag_s")


def update_systems_from(model: SimModel, parts, episode=(), copy=None) -> None:
    """:func:`update_systems` for several prebuilt sources at once: ``parts`` is a list of
    ``(idx, source, source_rows)``; the rows are copied part by part and the model's batch-wide caches are
    refreshed once.  ``episode`` is a list of ``(idx, fields, rows)``: after the copies, systems ``idx`` take
    rows ``rows`` of ``fields``, a mapping (or a :class:`SimParams`) holding every name of
    :data:`EPISODE_FIELDS` (their pulse and MR lag).

    ``copy``, a compiled row copy (``crashseat_env.physics.kernel.ROW_COPY``, which the env of the compiled backend
    passes), writes the rows' numbers in one call per layout instead of one NumPy operation per array, and
    the batch-wide flags in one pass (:func:`_copy_arrays`): the same values, bit for bit (a copy)."""
    touched = []
    fast = copy is not None
    labels = {}                             # label field -> [(systems, values)], applied once per field
    for idx, source, rows in parts:
        idx = np.atleast_1d(np.asarray(idx, dtype=np.intp))
        rows = np.atleast_1d(np.asarray(rows, dtype=np.intp))
        _check_indices(idx, model.n)
        if rows.size != idx.size:
            raise ValueError(f"update_systems: {idx.size} indices but {rows.size} source rows")
        if idx.size:
            fast &= _copy_rows(model, idx, source, rows, labels, copy)
            touched.append(idx)
    for idx, fields, rows in episode:
        idx = np.atleast_1d(np.asarray(idx, dtype=np.intp))
        if idx.size:
            _set_episode_rows(model, idx, fields, np.atleast_1d(np.asarray(rows, dtype=np.intp)), labels, copy)
            touched.append(idx)
    relabelled = {}
    for name, updates in labels.items():
        current = getattr(model.params, name)
        if all(current[i] == v for systems, new in updates for i, v in zip(systems, new)):
            continue                        # no label of this field changes: the tuple stays as it is
        values = list(current)
        for systems, new in updates:
            for i, v in zip(systems, new):
                values[i] = v
        relabelled[name] = tuple(values)
    if relabelled:                          # SimParams is frozen: the model gets a new one (same arrays)
        model.params = _replace_fields(model.params, relabelled)
    if not touched:
        return
    idx = touched[0] if all(t is touched[0] for t in touched) else np.concatenate(touched)
    p, g = model.params, model.leg_geometry
    if fast:                                # the leg's constants were copied with the rows; the flags in one pass
        any_visc = None
        (model.any_lag, model.any_suspension, model.any_offstate, all_held, any_visc) = copy.flags(
            model.is_mrea, p.mr_lag_s, p.mr_offstate_yield_N, p.suspension_stiffness_N_per_m, g.exact, g.sliding,
            _row_constants(model)[_R_C0])
        object.__setattr__(g, "_all_exact_held", bool(all_held))
        if model._hot:
            model._hot["stale"][idx] = True
            if "k3" in model._hot:
                model._hot["any_viscous"] = bool(any_visc)
            else:
                _hot_set_coefficients(model, model._hot, idx)
        return
    g.refresh(idx)                          # the touched rows' constants only
    model.any_lag = bool(np.any(model.is_mrea & (p.mr_lag_s > 0)))
    model.any_suspension = bool(np.any(p.suspension_stiffness_N_per_m > 0))
    model.any_offstate = bool(np.any(model.is_mrea & (p.mr_offstate_yield_N > 0)))
    if model._hot:                          # the next step gives these rows their new propagators
        model._hot["stale"][idx] = True
        _hot_set_coefficients(model, model._hot, idx)


def _check_indices(idx: np.ndarray, n: int) -> None:
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"update_systems: indices must be in [0, {n}), got {idx.tolist()}")


def _replace_fields(p: SimParams, changes: dict) -> SimParams:
    """``dataclasses.replace(p, **changes)`` without its ``__init__`` of every field (a sixth of the cost): a
    shallow copy of ``p`` with ``changes`` set.  SimParams has no ``__post_init__`` and only fields in its
    ``__dict__``, so the two are the same object (made here as ``copy.copy`` makes it, without its protocol)."""
    new = object.__new__(type(p))
    new.__dict__.update(p.__dict__)
    new.__dict__.update(changes)
    return new


def _c_float(a) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous


def _copy_plan(copy, pairs: list) -> tuple:
    """``(batch_last, system_major, others)`` of the ``(d, s, layout)`` of ``pairs`` (see :func:`_copy_arrays`):
    the C-contiguous float64 ones grouped by layout and packed for ``copy``'s compiled loops (an (N,) row as a
    (1, N) view), the others left for NumPy."""
    last_d, last_s, major_d, major_s, others = [], [], [], [], []
    for d, s, layout in pairs:
        if _c_float(d) and _c_float(s):
            if layout == "major":
                major_d.append(d)
                major_s.append(s)
            else:
                last_d.append(d[None] if layout == "row" else d)
                last_s.append(s[None] if layout == "row" else s)
        else:
            others.append((d, s, layout))
    return copy.pack(last_d, last_s), copy.pack(major_d, major_s), others


def _copy_arrays(copy, plan: tuple, idx: np.ndarray, rows: np.ndarray) -> None:
    """``d[idx] = s[rows]`` for every pair of a :func:`_copy_plan`: layout ``"row"`` for (N,) arrays, ``"last"``
    for (K, N), ``"major"`` for (N, K) (a narrower source's missing entries set to 0); the grouped ones through
    ``copy``'s compiled loops, the others in NumPy."""
    last, major, others = plan
    for d, s, layout in others:
        if layout == "last":
            d[:, idx] = s[:, rows]
        elif layout == "major" and s.shape[1] < d.shape[1]:
            d[idx] = 0.0
            d[idx, :s.shape[1]] = s[rows]
        else:
            d[idx] = s[rows]
    if last:
        copy.batch_last(last, idx, rows)
    if major:
        copy.system_major(major, idx, rows)


def _held_plan(model: SimModel, slot: str, key: tuple):
    """The copy plan cached in ``model._alloc[slot]`` for the objects of ``key`` (compared by identity), or None."""
    held = model._alloc.get(slot)
    if held is not None and len(held[0]) == len(key) and all(a is b for a, b in zip(held[0], key)):
        return held[1]
    return None


def _cached_plan(model: SimModel, slot: str, key: tuple, make) -> tuple:
    """The copy plan ``make()`` of ``model._alloc[slot]``, made again when an array of ``key`` was replaced (the
    plan holds the arrays themselves: a model's rows are rewritten in place, and replaced only when they grow)."""
    plan = _held_plan(model, slot, key)
    if plan is not None:
        return plan
    plan = make()
    model._alloc[slot] = (key, plan)
    return plan


_LEG_CONSTANTS = ("_sum_sq", "_diff_sq", "_inv_2ll", "_inv_2lt", "_ll", "_rsat_sq")   # LegGeometry.refresh's


def _rows_plan(model: SimModel, source: SimModel, copy) -> tuple:
    """The copy plan of a reset's rows from ``source`` into ``model`` (both packed): parameters, row constants,
    the model's per-system arrays, the leg's arrays and constants, the propagator, the pulse table."""
    g, g_src = model.leg_geometry, source.leg_geometry
    pairs = [(model.param_rows, source.param_rows, "last"), (_row_constants(model), _row_constants(source), "last")]
    pairs += [(getattr(model, name), getattr(source, name), "row")
              for name in ("absorber_static_N", "leg_k0", "leg_c0", "mr_viscous")]
    pairs += [(getattr(g, name), getattr(g_src, name), "row") for name in _LEG_FIELDS + _LEG_CONSTANTS]
    pairs += [(getattr(model, name), getattr(source, name), "major") for name in ("masses", "static_load_N", "vs_row")]
    pairs.append((model.prop.reshape(model.n, -1), source.prop.reshape(source.n, -1), "major"))
    pairs.append((model.params.pulse_table, source.params.pulse_table, "major"))
    return _copy_plan(copy, pairs)


def _copy_rows(model: SimModel, idx: np.ndarray, source: SimModel, rows: np.ndarray, labels: dict,
               copy=None) -> bool:
    """Copy systems ``rows`` of ``source`` into systems ``idx`` of ``model`` (not its batch-wide caches; the
    label fields' updates are added to ``labels``).  With ``copy`` (see :func:`update_systems_from`), and both
    models packed, the leg's constants are copied too; returns whether they were (else the caller refreshes
    them)."""
    if source.dt != model.dt:
        raise ValueError(f"update_systems: the source model's dt {source.dt!r} is not the model's {model.dt!r}")
    g, g_src = model.leg_geometry, source.leg_geometry
    p, p_src = model.params, source.params
    fast = copy is not None and source is not model
    if fast:
        # what the fast path's conditions read: a plan cached for the same arrays was made under them
        key = (source, model.param_rows, source.param_rows, model.row_constants, source.row_constants, model.prop,
               source.prop, g, g_src, p.pulse_table, p_src.pulse_table, getattr(p, _FIRST_NUMERIC),
               getattr(p, _LAST_NUMERIC), getattr(p_src, _FIRST_NUMERIC), getattr(p_src, _LAST_NUMERIC))
        if _held_plan(model, "rows_plan", key) is None:
            fast = (_is_packed(model) and _is_packed(source) and "_sum_sq" in g.__dict__
                    and "_sum_sq" in g_src.__dict__ and model.prop.flags.c_contiguous
                    and source.prop.flags.c_contiguous and p_src.pulse_table.shape[1] <= p.pulse_table.shape[1])
    if fast:
        _copy_arrays(copy, _cached_plan(model, "rows_plan", key, lambda: _rows_plan(model, source, copy)), idx, rows)
        _label_rows(p_src, _LABEL_FIELDS, idx, rows, labels)
        model.is_mrea[idx] = source.is_mrea[rows]
    else:
        if _is_packed(model) and _is_packed(source):
            model.param_rows[:, idx] = source.param_rows[:, rows]
            _set_param_rows(model, idx, source.params, rows, _LABEL_FIELDS + ("pulse_table",), labels)
        else:
            _set_param_rows(model, idx, source.params, rows, _PARAM_FIELDS, labels)
        for name in _MODEL_ROW_FIELDS:
            getattr(model, name)[idx] = getattr(source, name)[rows]
        _row_constants(model)[:, idx] = _row_constants(source)[:, rows]
        for name in _LEG_FIELDS:
            getattr(g, name)[idx] = getattr(g_src, name)[rows]
    # the rows' rare propagators (the *_u buffers): a source row already copied into this model since the source's
    # buffers last moved is shared, not copied again (a library's rows are copied once, then only indexed); new
    # ones go into free rows (amortised O(1)), and when the buffers are full the rows still in use are compacted
    # into buffers twice as large
    names = ("prop_contact_u", "prop_fine_u", "prop_fine_contact_u")
    token = source._alloc.setdefault("layout", object())   # replaced when the source's buffers move
    if model.prop_ride_u is not None or source.prop_ride_u is not None:
        # the suspension's ride propagators go with the others; a model or source without them has none in
        # use (rows without a spring never take them), and zeros stand in
        names += ("prop_ride_u", "prop_fine_ride_u")
        if model.prop_ride_u is None:
            model.prop_ride_u = np.zeros_like(model.prop_contact_u)
            model.prop_fine_ride_u = np.zeros_like(model.prop_contact_u)
        if source.prop_ride_u is None:
            source = dataclasses.replace(source, prop_ride_u=np.zeros_like(source.prop_contact_u),
                                         prop_fine_ride_u=np.zeros_like(source.prop_contact_u))
    n_source_u = source.prop_contact_u.shape[0]
    shared = model._alloc.get("shared")     # (source's layout token, its u row -> this model's, -1: not here)
    if shared is None or shared[0] is not token or shared[1].size != n_source_u:
        shared = model._alloc["shared"] = (token, np.full(n_source_u, -1, dtype=np.intp))
    here = shared[1]
    src_u = source.unique_index[rows]
    mapped = here[src_u]
    if mapped.min() >= 0:                   # every row's buffers already here (a filled library): only indexed
        model.unique_index[idx] = mapped
        return fast
    distinct = src_u if src_u.size == 1 else np.unique(src_u)
    new_u = distinct[here[distinct] < 0]
    fill = model._alloc.get("fill", model.prop_contact_u.shape[0])
    if fill + new_u.size > model.prop_contact_u.shape[0]:
        model.unique_index[idx] = -1                      # these rows are being replaced
        kept = np.unique(model.unique_index[model.unique_index >= 0])
        remap = np.full(max(fill, 1), -1, dtype=np.intp)
        remap[kept] = np.arange(kept.size)
        # room for every row of the source too: a library's rows are then copied here once each, not compacted
        # away and copied again as the systems draw them back (a move makes the kernel gather its blocks again)
        cap = max(2 * (kept.size + distinct.size), 64, kept.size + n_source_u)
        for name in names:
            old = getattr(model, name)
            new = np.empty((cap,) + old.shape[1:])
            new[:kept.size] = old[kept]
            setattr(model, name, new)
        keep = model.unique_index >= 0
        model.unique_index[keep] = remap[model.unique_index[keep]]
        model._alloc["layout"] = object()                 # rows shared from this model's buffers are stale
        np.copyto(here, remap[here], where=here >= 0)     # -1 for the shared rows no longer kept
        new_u = distinct[here[distinct] < 0]
        fill = kept.size
    k = new_u.size
    if k:                                   # (a library's rows are copied once, then only indexed)
        for name in names:
            getattr(model, name)[fill:fill + k] = getattr(source, name)[new_u]
        here[new_u] = np.arange(fill, fill + k)
    model._alloc["fill"] = fill + k
    model.unique_index[idx] = here[src_u]
    return fast


_FIRST_NUMERIC, _LAST_NUMERIC = _NUMERIC_PARAM_FIELDS[0], _NUMERIC_PARAM_FIELDS[-1]     # what _is_packed reads


def _label_rows(source, names, idx: np.ndarray, rows: np.ndarray, labels: dict) -> None:
    """Add to ``labels`` the updates of label (tuple) fields ``names``: systems ``idx`` take rows ``rows`` of
    ``source``'s (a SimParams or a mapping)."""
    systems, rs = idx.tolist(), rows.tolist()
    get = source.__getitem__ if isinstance(source, dict) else (lambda name: getattr(source, name))
    for name in names:
        new = get(name)
        labels.setdefault(name, []).append((systems, [new[j] for j in rs]))


def _set_param_rows(model: SimModel, idx: np.ndarray, source, rows: np.ndarray, names, labels: dict) -> None:
    """Set parameter fields ``names`` of systems ``idx`` to rows ``rows`` of ``source`` (a SimParams or a mapping);
    the pulse table is widened when the source's is wider, and label (tuple) fields are added to ``labels``."""
    p = model.params
    get = source.__getitem__ if isinstance(source, dict) else (lambda name: getattr(source, name))
    for name in names:
        new = get(name)
        if isinstance(new, (tuple, list)):
            _label_rows(source, (name,), idx, rows, labels)
        elif name == "pulse_table":
            k_model, k_src = p.pulse_table.shape[1], new.shape[1]
            if k_src > k_model:
                wide = np.zeros((p.n, k_src))
                wide[:, :k_model] = p.pulse_table
                model.params = p = dataclasses.replace(p, pulse_table=wide)
                model.pulse_flat = wide.ravel()
                model.pulse_row_offset = np.arange(p.n) * k_src
            p.pulse_table[idx] = 0.0
            p.pulse_table[idx, :k_src] = new[rows]
        else:
            getattr(p, name)[idx] = new[rows]


def _set_episode_rows(model: SimModel, idx: np.ndarray, fields, rows: np.ndarray, labels: dict,
                      copy=None) -> None:
    """Give systems ``idx`` the pulse and MR lag of rows ``rows`` of ``fields`` (checked like make_params'); with
    ``copy`` (see :func:`update_systems_from`) the numbers in one compiled call."""
    get = fields.__getitem__ if isinstance(fields, dict) else (lambda name: getattr(fields, name))
    missing = [name for name in EPISODE_FIELDS if (name not in fields if isinstance(fields, dict)
                                                   else not hasattr(fields, name))]
    if missing:
        raise ValueError(f"update_systems_from: episode fields lack {missing}")
    if rows.size != idx.size:
        raise ValueError(f"update_systems: {idx.size} indices but {rows.size} episode rows")
    if not np.all(get("pulse_table_dt_s")[rows] > 0):       # (a NaN step too)
        raise ValueError("pulse table step must be positive")
    lag = np.asarray(get("mr_lag_s"), dtype=np.float64)[rows]
    if not np.all(np.isfinite(lag) & (lag >= 0)):
        raise ValueError(f"mr_lag_s must be finite and non-negative, got {lag.tolist()!r}")
    p = model.params
    table = get("pulse_table")
    numbers = ("pulse_table_dt_s", "pulse_dv_mps", "pulse_peak_g", "pulse_duration_s", "mr_lag_s")
    if copy is None or not isinstance(fields, dict) or not isinstance(table, np.ndarray) \
            or table.shape[1] > p.pulse_table.shape[1] or not all(isinstance(fields[k], np.ndarray) for k in numbers):
        _set_param_rows(model, idx, fields, rows, EPISODE_FIELDS, labels)     # (the plan holds the arrays themselves)
        return
    key = (fields, p.pulse_table, table, *(getattr(p, name) for name in numbers), *(fields[name] for name in numbers))
    plan = _cached_plan(model, "episode_plan", key, lambda: _copy_plan(copy, [(p.pulse_table, table, "major")] + [
        (getattr(p, name), np.asarray(fields[name]), "row") for name in numbers]))
    _copy_arrays(copy, plan, idx, rows)
    _label_rows(fields, ("pulse_name",), idx, rows, labels)
