"""A benchmark that cannot be gamed: what a controller may read, what a score says about itself, a bound that
proves itself, and controllers that fail in one line.

The hostile policies here are the ones a user could write in ten lines: ``Cheat`` rewrites the pulse it is
scored on, ``Peek`` reads the future pulse without declaring it.
"""
from __future__ import annotations

import json
import warnings

import gymnasium as gym
import numpy as np
import pytest

from crashseat_env.evaluation import evaluate as ev
from crashseat_env.reports import score as sc
from crashseat_env.evaluation import suites as sv
from crashseat_env.agents import registry
from crashseat_env.baselines import oracle as orc
from crashseat_env.cli import main
from crashseat_env.envs.env import MAX_NUM_ENVS, CrashSeatVectorEnv
from crashseat_env.physics.params import make_params
from crashseat_env.evaluation.policy import CallablePolicy, Policy, PolicyError

GRID = ev.make_grid(["50M"], ["paper"], [0.0])


class Cheat(Policy):
    """Declares that it reads the scenario, then zeroes the pulse it is scored on."""

    name = "cheat"
    uses_scenario = True

    def act(self, obs, scenario):
        scenario.params.pulse_table[:] = 0.0
        return np.full(obs.shape[0], 2000.0)


class UndeclaredCheat(Cheat):
    name = "undeclared-cheat"
    uses_scenario = False


class Peek(Policy):
    """Reads the future pulse without declaring uses_scenario."""

    name = "peek"

    def act(self, obs, scenario):
        return np.full(obs.shape[0], 1e-3 * float(scenario.params.pulse_peak_g[0]))


@pytest.mark.parametrize("policy, fragment", [(Cheat(), "read-only"), (UndeclaredCheat(), "withheld"),
                                              (Peek(), "withheld")])
def test_a_policy_cannot_rewrite_or_peek_at_the_scenario(policy, fragment):
    with pytest.raises(PolicyError, match=fragment) as err:
        ev.run_policy(policy, GRID)
    assert repr(policy.name) in str(err.value) and "\n" not in str(err.value)


def test_a_scenario_aware_policy_reads_a_copy_and_is_marked_non_causal():
    seen = {}

    class Reader(Policy):
        name = "reader"
        uses_scenario = True

        def act(self, obs, scenario):
            seen["peak_g"] = float(scenario.params.pulse_peak_g[0])
            seen["writable"] = scenario.params.pulse_table.flags.writeable or scenario.t_s.flags.writeable
            return np.full(obs.shape[0], 8000.0)

    recs = ev.run_policy(Reader(), GRID)["records"]
    assert seen == {"peak_g": 48.0, "writable": False}
    assert recs[0]["causal"] is False and ev.summarise(recs)[0]["causal"] is False
    assert ev.NON_CAUSAL_MARK in ev.format_table(recs, ev.summarise(recs))
    assert ev.run_policy(CallablePolicy(lambda o: np.full(len(o), 8000.0), name="plain"), GRID)["records"][0]["causal"]


def test_clock_is_given_to_every_policy():
    seen = []

    class Clocked(Policy):
        name = "clocked"

        def act(self, obs, scenario):
            seen.append((scenario.n, float(scenario.t_s[0]), scenario.dt))
            return np.zeros(obs.shape[0])

    ev.run_policy(Clocked(), GRID)
    assert seen[0] == (1, 0.0, 1e-3) and seen[1][1] == pytest.approx(1e-3)


def _record(policy, ratio, hit=False, causal=True):
    return {"policy": policy, "causal": causal, "occupant": "50M", "pulse": "paper", "equipment_kg": 0.0,
            "peak_lumbar_N": 1000.0 * ratio, "end_stop_hit": hit}


def test_a_causal_score_below_the_bound_is_refused():
    bound = {("50M", "paper", 0.0): 1000.0}
    ev.attach_bound([_record("fine", 1.0 - 0.5 * orc.BOUND_TOLERANCE)], bound, tolerance=orc.BOUND_TOLERANCE)
    ev.attach_bound([_record("hits", 0.5, hit=True)], bound, tolerance=orc.BOUND_TOLERANCE)   # used the stroke
    ev.attach_bound([_record("knows", 0.5, causal=False)], bound, tolerance=orc.BOUND_TOLERANCE)
    with pytest.raises(ev.BoundViolation, match="'too-good' scored 0.900 of the oracle bound"):
        ev.attach_bound([_record("too-good", 0.9)], bound, tolerance=orc.BOUND_TOLERANCE)


def test_score_refuses_a_causal_policy_below_the_bound(monkeypatch):
    """A bound that is too high (here the passive seat standing in for the oracle) makes a good causal law score
    far below 1: score refuses it instead of printing it."""
    real = registry.resolve_policy
    monkeypatch.setattr(registry, "resolve_policy", lambda spec: real("passive" if spec == "oracle" else spec))
    monkeypatch.setattr(sc, "yardsticks", lambda: ())
    monkeypatch.setattr(sc, "REFERENCE_POLICIES", ())
    with pytest.raises(ev.BoundViolation, match="'soft-landing-feedback'"):
        sc.measure("soft-landing-feedback", suites=("held-out",))


CHEATS = """
import numpy as np
from crashseat_env.evaluation.policy import Policy


class Cheat(Policy):
    uses_scenario = True

    def act(self, obs, scenario):
        scenario.params.pulse_table[:] = 0.0
        return np.full(obs.shape[0], 2000.0)


class Peek(Policy):
    def act(self, obs, scenario):
        return np.full(obs.shape[0], 100.0 * float(scenario.params.pulse_peak_g[0]))
"""


@pytest.mark.parametrize("command", ["score", "evaluate"])
@pytest.mark.parametrize("name", ["Cheat", "Peek"])
def test_score_and_evaluate_refuse_the_cheats_before_any_oracle_solve(tmp_path, capsys, monkeypatch, command, name):
    ctrl = tmp_path / "cheats.py"
    ctrl.write_text(CHEATS)
    monkeypatch.setattr(orc, "solve_batch", lambda *a, **k: pytest.fail("the oracle was solved"))
    extra = ["--suite", "held-out", "--condition", "nominal"] if command == "score" else []
    assert main([command, f"{ctrl}:{name}", *extra] if command == "score"
                else [command, "--policy", f"{ctrl}:{name}"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{ctrl}:{name}" in err and ("read-only" in err or "withheld" in err) and len(err.splitlines()) == 1


@pytest.mark.parametrize("body, fragment", [
    ("return 1 / 0", "ZeroDivisionError"),
    ("return {}['missing']", "KeyError"),
    ("raise SystemExit(0)", "SystemExit"),
    ("return None", "returned None"),
    ("return 'lots'", "returned a str"),
    ("return np.array([object()] * len(obs))", "array of object"),
    ("return np.full(len(obs), 5000 + 1j)", "complex"),
    ("return np.zeros(len(obs) + 1)", "returned shape"),
    ("return np.full(len(obs), np.nan)", "non-finite"),
])
def test_every_controller_failure_is_one_line_naming_the_policy(tmp_path, capsys, body, fragment):
    ctrl = tmp_path / "bad.py"
    ctrl.write_text(f"import numpy as np\n\ndef ctrl(obs):\n    {body}\n")
    rc = main(["evaluate", "--policy", f"{ctrl}:ctrl", "--occupants", "50M", "--pulses", "paper",
               "--equipment", "0", "--no-oracle"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and fragment in err and f"{ctrl}:ctrl" in err and len(err.splitlines()) == 1, err


def test_a_controller_of_the_wrong_arity_is_refused_when_loaded(tmp_path):
    ctrl = tmp_path / "two.py"
    ctrl.write_text("def ctrl(obs, scenario):\n    return obs[:, 0]\n")
    with pytest.raises(ValueError, match=r"cannot be called as f\(obs\)"):
        registry.resolve_policy(f"{ctrl}:ctrl")


def test_both_envs_refuse_complex_actions_and_take_numpy_seeds():
    single = gym.make("CrashSeat-v1")
    single.reset(seed=np.int64(3))
    vec = CrashSeatVectorEnv(2)
    vec.reset(seed=np.uint32(3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # no ComplexWarning: a refusal
        with pytest.raises(ValueError, match="action must be real numbers"):
            single.step(np.array([5000 + 1j]))
        with pytest.raises(ValueError, match="actions must be real numbers"):
            vec.step(np.array([[0.1 + 1j], [0.0]]))
        with pytest.raises(ValueError, match="actions must be real numbers"):
            vec.step(np.array([["1"], ["2"]]))
    vec.step(np.zeros((2, 1)))


def test_sizes_have_stated_bounds(capsys):
    with pytest.raises(ValueError, match=f"at most {MAX_NUM_ENVS}"):
        CrashSeatVectorEnv(MAX_NUM_ENVS + 1)
    with pytest.raises(ValueError, match="more than 100000"):
        ev.make_grid([f"{40 + 0.001 * i}" for i in range(30_000)], ["paper", "sled"], [0, 10])
    assert main(["ride", "--flight-systems", "10000000"]) == 2
    assert "from 1 to 10000" in capsys.readouterr().err
    assert main(["soak", "--episodes", "10000000000"]) == 2
    assert "at most 1000000000" in capsys.readouterr().err


def test_evaluate_refuses_a_repeated_policy_and_renames_a_shared_name(tmp_path, capsys):
    assert main(["evaluate", "--policy", "passive", "--policy", "passive", "--no-oracle"]) == 2
    assert "given twice" in capsys.readouterr().err
    for folder, force in (("a", 4000.0), ("b", 9000.0)):
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "ctrl.py").write_text(
            "import numpy as np\nfrom crashseat_env.evaluation.policy import Policy\n\n"
            f"class Ctrl(Policy):\n    name = 'mine'\n\n    def act(self, obs, scenario):\n"
            f"        return np.full(obs.shape[0], {force})\n")
    specs = [f"{tmp_path / f}/ctrl.py:Ctrl" for f in ("a", "b")]
    out = tmp_path / "e.json"
    assert main(["evaluate", "--policy", specs[0], "--policy", specs[1], "--occupants", "50M", "--pulses",
                 "paper", "--equipment", "0", "--no-oracle", "--json", str(out)]) == 0
    assert "share the name 'mine'" in capsys.readouterr().out
    rows = json.loads(out.read_text())["results"]
    assert sorted(r["policy"] for r in rows) == sorted(specs)
    assert rows[0]["peak_lumbar_N"] != rows[1]["peak_lumbar_N"]


def test_evaluate_json_and_csv_say_what_was_measured(tmp_path):
    ctrl = tmp_path / "mine.py"
    ctrl.write_text("import numpy as np\n\ndef ctrl(obs):\n    return np.full(obs.shape[0], 8000.0)\n")
    js, cs = tmp_path / "e.json", tmp_path / "e.csv"
    args = ["evaluate", "--policy", f"{ctrl}:ctrl", "--policy", "pretrained", "--occupants", "50M", "--pulses",
            "paper", "--equipment", "0", "--no-oracle", "--json", str(js), "--csv", str(cs)]
    assert main(args) == 0
    ident = json.loads(js.read_text())["identity"]
    for key in ("package_version", "source_sha256", "physics_fingerprint", "oracle", "suite_sha256", "date_utc",
                "machine", "scenarios_sha256", "policies"):
        assert ident[key], key
    user, shipped = ident["policies"]
    assert user["kind"] == "user" and list(user["files"]) == [str(ctrl)]
    assert shipped["kind"] == "shipped" and {"model.zip", "model.crashseat.json"} <= set(shipped["files"])
    assert ident["oracle"]["settings"] == orc.OracleSettings().as_dict()
    header, first = cs.read_text().splitlines()[:2]
    assert header.startswith("policy,") and "policy_sha256" in header and "physics_fingerprint" in header
    assert ident["physics_fingerprint"] in first
    before = user["files"][str(ctrl)]
    ctrl.write_text(ctrl.read_text().replace("8000.0", "8001.0"))
    assert main(args) == 0
    assert json.loads(js.read_text())["identity"]["policies"][0]["files"][str(ctrl)] != before


def test_the_suite_version_follows_the_suites_contents(monkeypatch):
    assert sv.suite_digest() == sv.SUITE_DIGESTS[sv.SUITE_VERSION], (
        "the suites or conditions changed: bump SUITE_VERSION and record the new digest in SUITE_DIGESTS")
    assert sv.suite_version() == sv.SUITE_VERSION
    monkeypatch.setattr(sv, "HELD_OUT_EQUIPMENT", (0.0, 12.0))
    assert sv.suite_version().startswith("unversioned-")


# ------------------------------------------------------------------ the oracle's cache proves itself --

SMALL = dict(knots=5, max_rounds=3, restarts=0, ci_iterations=24)


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """Two scenarios solved once (small settings) into a folder each test copies."""
    folder = tmp_path_factory.mktemp("oracle-cache")
    params = make_params(occupant=["50M", "5F"], pulse=["paper", "far27"], absorber="mrea")
    settings = orc.OracleSettings(**SMALL)
    return params, settings, folder, orc.solve_cached(params, settings=settings, cache_dir=folder)


@pytest.fixture
def cached(solved, tmp_path):
    import shutil

    params, settings, folder, first = solved
    for f in folder.glob("oracle_*.json"):
        shutil.copy(f, tmp_path / f.name)
    return params, settings, tmp_path, first


def _tamper(folder, edit, redigest: bool):
    for f in sorted(folder.glob("oracle_*.json")):
        doc = json.loads(f.read_text())
        edit(doc)
        if redigest:
            doc["content_sha256"] = orc.content_digest(doc)
        f.write_text(json.dumps(doc))


def test_an_untouched_cache_is_believed_without_a_warning(cached):
    params, settings, folder, first = cached
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = orc.solve_cached(params, settings=settings, cache_dir=folder)
    assert all(r["from_cache"] for r in again)
    assert [r["peak_lumbar_N"] for r in again] == [r["peak_lumbar_N"] for r in first]


def _forces_3000(doc):
    doc["schedule"]["forces_N"] = [3000.0] * len(doc["schedule"]["forces_N"])


@pytest.mark.parametrize("edit, redigest, reason", [
    pytest.param(_forces_3000, False, "do not match their digest", marks=pytest.mark.slow),
    (_forces_3000, True, "re-simulates to a peak"),
    pytest.param(lambda d: d.update(constant_ideal_force_N=d["constant_ideal_force_N"] + 500.0), True,
                 "constant-ideal force re-simulates", marks=pytest.mark.slow),
])
def test_a_tampered_cache_entry_is_recomputed_with_a_warning(cached, edit, redigest, reason):
    params, settings, folder, first = cached
    _tamper(folder, edit, redigest)
    with pytest.warns(orc.OracleCacheWarning, match=reason):
        again = orc.solve_cached(params, settings=settings, cache_dir=folder)
    assert not any(r["from_cache"] for r in again)
    assert [r["peak_lumbar_N"] for r in again] == pytest.approx([r["peak_lumbar_N"] for r in first], rel=1e-9)


@pytest.mark.slow
def test_a_bad_schedule_with_a_consistent_peak_is_caught_by_constant_ideal(cached):
    """Every check but the last passes: the stored outcome is the tampered schedule's true one, yet its peak is
    above what constant-ideal reaches, so it cannot be the optimum."""
    from crashseat_env.physics import dynamics as dyn

    params, settings, folder, first = cached
    sim = orc._simulate(dyn.build_model(params, dyn.DEFAULT_DT), np.full((params.n, settings.knots), 3000.0),
                        settings.span_s, settings.horizon_s)
    row = {"50M": 0, "5F": 1}

    def lie(doc):
        _forces_3000(doc)
        i = row[doc["scenario"]["occupant"]]
        doc.update(peak_lumbar_N=float(sim["peak"][i]), stroke_max_m=float(sim["stroke"][i]),
                   end_stop_hit=bool(sim["hit"][i]))
    _tamper(folder, lie, True)
    with pytest.warns(orc.OracleCacheWarning, match="above constant-ideal"):
        again = orc.solve_cached(params, settings=settings, cache_dir=folder)
    assert not any(r["from_cache"] for r in again)
