"""The oracle bounds the package ships (baselines/oracle_bounds, made by ``python -m
crashseat_env.baselines.ship_bounds``): they serve this physics, a fresh cache is served from them without a
solve, a tampered one is refused and recomputed, and entries made for other physics are solved with a note."""
import json
import shutil
import warnings

import numpy as np
import pytest

from crashseat_env.evaluation import suites as sv
from crashseat_env.baselines import oracle as orc
from crashseat_env.baselines import ship_bounds as sb
from crashseat_env.baselines.base import Policy
from crashseat_env.cli import main
from crashseat_env.evaluation.evaluate import run_policy


class _Rows(Policy):
    """Keeps the systems run_policy hands the oracle."""

    name = "rows"
    absorber = "mrea"
    uses_scenario = True

    def reset(self, scenario):
        self.params, self.dt = scenario.params, scenario.dt

    def act(self, obs, scenario):
        return np.zeros(obs.shape[0])


@pytest.fixture(scope="module")
def default_rows():
    """The default suite's systems, nominal condition, as the oracle is given them."""
    pol = _Rows()
    run_policy(pol, sv.suite("default"))
    return pol.params, pol.dt


class _Solve(Exception):
    """What the patched solver raises: a solve was asked for (of ``n`` systems)."""

    def __init__(self, n):
        super().__init__(f"no solve allowed here ({n} systems asked for)")
        self.n = n


def _forbid_solving(monkeypatch):
    def refuse(params, *a, **k):
        raise _Solve(params.n)
    monkeypatch.setattr(orc, "solve_batch", refuse)


@pytest.fixture
def shipped_copy(tmp_path):
    return shutil.copytree(orc.SHIPPED_DIR, tmp_path / "shipped")


def test_the_shipped_bounds_serve_this_physics():
    why = sb.stale()
    assert not why, f"the shipped oracle bounds are stale; run `{sb.COMMAND}`: " + "; ".join(why)


def test_an_empty_cache_is_served_every_suite_and_condition_from_the_shipped_bounds(tmp_path, monkeypatch):
    _forbid_solving(monkeypatch)
    cache = tmp_path / "cache"
    index = json.loads((orc.SHIPPED_DIR / sb.INDEX).read_text())
    before = {p.name: p.read_bytes() for p in orc.SHIPPED_DIR.iterdir()}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for cname in sv.CONDITIONS:
            for sname in sv.SUITE_NAMES:
                pol = orc.Oracle(cache_dir=cache, progress=False)
                records = run_policy(pol, sv.suite(sname), env_kwargs=sv.condition(cname) or None)["records"]
                assert pol.solve_calls == 0 and all(r["from_cache"] for r in pol.results)
                shipped = sorted(e["peak_lumbar_N"] for e in index["entries"].values()
                                 if e["suite"] == sname and e["condition"] == cname)
                # the played schedules give the shipped bounds
                assert sorted(r["peak_lumbar_N"] for r in records) == pytest.approx(shipped, rel=1e-6)
    assert not cache.exists() or not any(cache.iterdir())          # nothing written to the user's cache
    assert {p.name: p.read_bytes() for p in orc.SHIPPED_DIR.iterdir()} == before   # nor to the shipped one


def test_a_first_evaluate_solves_no_bound(tmp_path, monkeypatch, capsys):
    _forbid_solving(monkeypatch)
    monkeypatch.setenv(orc.CACHE_ENV_VAR, str(tmp_path / "cache"))
    assert main(["evaluate", "--policy", "passive"]) == 0
    out, err = capsys.readouterr()
    assert "note:" not in err and "mean/oracle" in out
    assert not (tmp_path / "cache").exists() or not any((tmp_path / "cache").iterdir())


def _tamper_first(shipped, rows, redigest):
    params, dt = rows
    path = orc.cache_path(shipped, params.select([0]), orc.OracleSettings(), dt)
    doc = json.loads(path.read_text())
    doc["schedule"]["forces_N"] = [3000.0] * len(doc["schedule"]["forces_N"])
    if redigest:
        doc["content_sha256"] = orc.content_digest(doc)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("redigest, reason", [(False, "do not match their digest"), (True, "re-simulates to a peak")])
def test_a_tampered_shipped_bound_is_refused_with_a_warning(shipped_copy, default_rows, tmp_path, monkeypatch,
                                                            redigest, reason):
    _forbid_solving(monkeypatch)
    _tamper_first(shipped_copy, default_rows, redigest)
    params, dt = default_rows
    with warnings.catch_warnings(record=True) as caught, pytest.raises(_Solve) as solve:
        warnings.simplefilter("always")
        orc.solve_cached(params, dt=dt, cache_dir=tmp_path / "cache", shipped_dir=shipped_copy)
    msgs = [str(w.message) for w in caught if issubclass(w.category, orc.OracleCacheWarning)]
    assert len(msgs) == 1 and "shipped oracle bound" in msgs[0] and reason in msgs[0]
    assert solve.value.n == 1                   # only the tampered scenario is solved again


@pytest.mark.slow
def test_a_tampered_shipped_bound_is_recomputed_into_the_user_cache(shipped_copy, default_rows, tmp_path):
    params, dt = default_rows
    one = params.select([0])
    good = orc.solve_cached(one, dt=dt, cache_dir=tmp_path / "unused")[0]
    assert good["from_cache"]
    path = _tamper_first(shipped_copy, default_rows, True)
    tampered = path.read_bytes()
    with pytest.warns(orc.OracleCacheWarning, match="re-simulates to a peak"):
        again = orc.solve_cached(one, dt=dt, cache_dir=tmp_path / "cache", shipped_dir=shipped_copy)[0]
    assert not again["from_cache"]
    # the same optimum (the shipped one may come from another machine's floating point, hence not bitwise)
    assert again["peak_lumbar_N"] == pytest.approx(good["peak_lumbar_N"], rel=1e-6)
    assert path.read_bytes() == tampered                             # the shipped folder is never written
    assert (tmp_path / "cache" / path.name).is_file()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert orc.solve_cached(one, dt=dt, cache_dir=tmp_path / "cache", shipped_dir=shipped_copy)[0]["from_cache"]


def _other_physics(shipped):
    """Make the copy look made for another physics: its index and every entry's key and fingerprint."""
    fake = "0" * 64
    for path in shipped.glob("oracle_*.json"):
        doc = json.loads(path.read_text())
        doc["key"], doc["physics_fingerprint"] = "f" * 64, fake
        doc["content_sha256"] = orc.content_digest(doc)
        path.write_text(json.dumps(doc))
    index = json.loads((shipped / sb.INDEX).read_text())
    index["physics_fingerprint"] = fake
    (shipped / sb.INDEX).write_text(json.dumps(index))


def test_bounds_made_for_other_physics_are_solved_with_a_one_line_note(shipped_copy, default_rows, tmp_path,
                                                                       monkeypatch, capsys):
    _other_physics(shipped_copy)
    _forbid_solving(monkeypatch)
    params, dt = default_rows
    with warnings.catch_warnings():
        warnings.simplefilter("error")                               # a miss, not a fault: no warning
        with pytest.raises(_Solve) as solve:
            orc.solve_cached(params, dt=dt, cache_dir=tmp_path / "cache", shipped_dir=shipped_copy)
    assert solve.value.n == params.n
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(
        f"note: the shipped oracle bounds of {params.n} of these scenarios were made for physics 000000000000 "
        f"(this is {orc.physics_fingerprint()[:12]})")
    assert sb.COMMAND in err


def test_check_names_other_physics_and_the_command(shipped_copy, capsys):
    _other_physics(shipped_copy)
    why = sb.stale(shipped_copy)
    assert why[0].startswith("made for physics 000000000000")
    total = len(sv.CONDITIONS) * sum(len(sv.suite(s)) for s in sv.SUITE_NAMES)
    assert any(f"{total} of {total} scenarios have no entry" in w for w in why)
    assert sb.main(["--check", "--out", str(shipped_copy)]) == 1
    assert sb.COMMAND in capsys.readouterr().err
    assert sb.main(["--check"]) == 0


def test_other_settings_are_solved_without_a_note(default_rows, tmp_path, monkeypatch, capsys):
    """The package ships bounds of the default settings only: a caller's own settings expect a solve."""
    _forbid_solving(monkeypatch)
    params, dt = default_rows
    with pytest.raises(_Solve):
        orc.solve_cached(params, dt=dt, settings=orc.OracleSettings(knots=5), cache_dir=tmp_path / "cache")
    assert capsys.readouterr().err == ""
