"""The randomised autoreset path's batch work: triangles drawn as one array operation, and library rows
shared (not copied again) in the env model's rare-propagator buffers, each bitwise what it replaces."""
import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics.rows import update_systems_from
from crashseat_env.common import rng
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.physics.pulses import FT, make_pulse, stack_tables, triangle, triangle_tables
from crashseat_env.tasks.scenarios import draw, episode_fields


def test_triangle_tables_equal_stacked_triangles():
    peak = np.random.default_rng(0).uniform(5.0, 80.0, 50)
    dv = np.random.default_rng(1).uniform(1.0, 18.0, 50)
    table, dt_s, duration_s = triangle_tables(peak, dv)
    pulses = [triangle(peak_g=g, dv_mps=v) for g, v in zip(peak.tolist(), dv.tolist())]
    ref_table, ref_dt = stack_tables(pulses)
    assert table.tobytes() == ref_table.tobytes() and dt_s.tobytes() == ref_dt.tobytes()
    assert duration_s.tobytes() == np.array([p.duration_s for p in pulses]).tobytes()


@pytest.mark.parametrize("ranges", [{"peak_g": (27.0, 51.0), "dv_ftps": (27.0, 50.0)}, {"peak_g": (27.0, 51.0)},
                                    {"dv_ftps": (27.0, 50.0)}])
def test_drawn_pulse_fields_equal_the_pulses_of_the_specs(ranges):
    n = 20
    specs = [{"pulse": ("paper", "sled", "severe", "far27")[i % 4], "mr_lag_s": 0.0} for i in range(n)]
    seeds, episodes = rng.system_keys(4, n), np.arange(n, dtype=np.int64)
    fields = episode_fields(specs, draw(specs, seeds, episodes, ranges, "uniform"))
    ref = episode_fields([dict(s) for s in specs])       # every pulse made from its spec (a pulse dict)
    assert fields.keys() == ref.keys()
    for name, value in ref.items():
        assert fields[name] == value if name == "pulse_name" else fields[name].tobytes() == value.tobytes(), name
    made = make_pulse(specs[3]["pulse"])
    assert made.shape == "triangle" and made.name == fields["pulse_name"][3]
    if "dv_ftps" not in ranges:                          # the velocity change kept from the system's own pulse
        assert abs(made.dv_mps / FT - make_pulse("far27").dv_mps / FT) < 1e-12


def test_library_rows_are_shared_once_in_the_model_buffers():
    env = CrashSeatVectorEnv(24, randomize=True)
    env.reset(seed=2)
    a = np.zeros((24, 1), dtype=np.float32)
    for _ in range(500):
        env.step(a)
    model, library = env.model, env._scenarios.library
    token, here = model._alloc["shared"]
    assert token is library.model._alloc["layout"]
    used = here[here >= 0]
    assert np.unique(used).size == used.size               # each library row at most once in the model
    lib_u = library.model.unique_index
    for i in range(24):                                    # every system's rows are its library row's
        u = model.unique_index[i]
        rows = np.nonzero(here == u)[0]
        assert rows.size == 1
        src = rows[0]
        for name in ("prop_contact_u", "prop_fine_u", "prop_fine_contact_u"):
            assert getattr(model, name)[u].tobytes() == getattr(library.model, name)[src].tobytes()
        assert src in lib_u


def test_compaction_keeps_the_shared_rows_right():
    """A model whose buffers fill and compact while it shares rows from its sources gives every system its row.
    The buffers take every row of the source they copy from (a library's rows are copied once), so here two
    sources take turns: each turn copies its rows anew, and the buffers fill and compact on the way."""
    from crashseat_env.physics.params import make_params

    sources = [dyn.build_model(make_params(occupant=[45.0 + i + 0.5 * k for i in range(85)], pulse="paper"))
               for k in range(2)]
    model = dyn.build_model(make_params(occupant=[60.0] * 8, pulse="paper"))
    picks = np.random.default_rng(3).integers(0, 85, (80, 3))
    last = {}
    layouts = []                                           # kept alive, so that identities stay distinct
    for step, rows in enumerate(picks):
        source = sources[(step // 4) % 2]
        idx = np.random.default_rng(step).choice(8, 3, replace=False)
        update_systems_from(model, [(idx, source, rows)])
        last.update((i, (source, r)) for i, r in zip(idx.tolist(), rows.tolist()))
        if not layouts or layouts[-1] is not model._alloc["layout"]:
            layouts.append(model._alloc["layout"])
        for i, (src, r) in last.items():                   # every system updated so far carries its source row
            u, s_u = model.unique_index[i], src.unique_index[r]
            for name in ("prop_contact_u", "prop_fine_u", "prop_fine_contact_u"):
                assert getattr(model, name)[u].tobytes() == getattr(src, name)[s_u].tobytes()
    assert len(layouts) > 1                                # the buffers did compact on the way
