"""The evaluation runner and `crashseat evaluate`: grid, policies, outputs, model loading, bad input."""
import json

import numpy as np
import pytest

from crashseat_env import baselines
from crashseat_env.baselines import get_policy
from crashseat_env.cli import main
from crashseat_env.evaluation.evaluate import make_grid, run_policy, summarise

GRID = make_grid(pulses=["paper"], equipment=[0.0])


def test_our_baselines_package_is_the_one_imported():
    assert baselines.__name__ == "crashseat_env.baselines"
    assert "skyhook-paper" in baselines.POLICY_NAMES


def test_default_grid_is_presets_by_named_pulses_by_equipment():
    g = make_grid()
    assert len(g) == 3 * 4 * 2
    assert {s["occupant"] for s in g} == {"5F", "50M", "95M"}
    assert {s["equipment_kg"] for s in g} == {0.0, 20.0}


@pytest.mark.slow
def test_constant_ideal_uses_the_stroke_and_beats_passive_where_passive_stays_off_the_stop():
    passive = run_policy(get_policy("passive"), GRID)["records"]
    ideal = run_policy(get_policy("constant-ideal"), GRID)["records"]
    for p, c in zip(passive, ideal):
        assert not c["end_stop_hit"]
        assert c["stroke_max_m"] == pytest.approx(0.381, abs=2e-3)
        if not p["end_stop_hit"]:
            assert c["peak_lumbar_N"] <= p["peak_lumbar_N"]


def test_passive_record_matches_simulate_rollout():
    from crashseat_env.physics.params import make_params
    from crashseat_env.physics.rollout import rollout

    rec = run_policy(get_policy("passive"), GRID)["records"]
    direct = rollout(make_params(occupant=["5F", "50M", "95M"])).summary
    np.testing.assert_allclose([r["peak_lumbar_N"] for r in rec], direct.peak_lumbar_N, rtol=1e-12)


def test_user_callable_policy_and_history():
    res = run_policy(get_policy(lambda obs: np.full(len(obs), 8000.0)), GRID, record=True)
    assert res["history"]["lumbar_N"].shape[1] == 3
    assert all(r["policy"] == "<lambda>" for r in res["records"])
    with pytest.raises(ValueError, match="non-finite"):
        run_policy(get_policy(lambda obs: np.full(len(obs), np.nan)), GRID)
    with pytest.raises(ValueError, match="shape"):
        run_policy(get_policy(lambda obs: np.zeros(7)), GRID)


@pytest.mark.slow
def test_summary_counts_scenarios_under_iarv():
    recs = run_policy(get_policy("constant-ideal"), GRID)["records"]
    s = summarise(recs)[0]
    assert s["scenarios"] == 3
    assert s["under_iarv"] == sum(r["lumbar_iarv_ratio"] < 1 and not r["end_stop_hit"] for r in recs)
    assert s["worst_iarv_ratio"] == max(r["lumbar_iarv_ratio"] for r in recs)


@pytest.mark.slow
def test_evaluate_cli_writes_json_csv_and_plots(tmp_path, capsys):
    js, cs = tmp_path / "e.json", tmp_path / "e.csv"
    rc = main(["evaluate", "--policy", "passive", "--policy", "skyhook-paper", "--pulses", "paper",
               "--equipment", "0", "--no-oracle", "--json", str(js), "--csv", str(cs), "--plots", str(tmp_path)])
    assert rc == 0
    rows = json.loads(js.read_text())["results"]
    assert len(rows) == 6
    for r in rows:
        for k in ("policy", "occupant", "occupant_mass_kg", "pulse", "equipment_kg", "peak_lumbar_N", "iarv_N",
                  "stroke_max_m", "end_stop_hit", "dri_seat", "dri_pelvis", "oracle_peak_lumbar_N"):
            assert k in r
    assert cs.read_text().splitlines()[0].startswith("policy,")
    assert (tmp_path / "peak_over_iarv.png").stat().st_size > 5000
    assert (tmp_path / "time_50M.png").exists()
    assert "skyhook-paper" in capsys.readouterr().out


def test_evaluate_cli_figure_flags(tmp_path, capsys, monkeypatch):
    """--plot-case picks the per-occupant case, --format the file type, --units the force unit, --dpi."""
    import crashseat_env.evaluation.evaluate as ev

    seen = {}
    real = ev.save_figure

    def spy(fig, path, dpi=ev.DEFAULT_DPI):
        seen[path.name] = (fig.axes[0].get_title(), fig.axes[0].get_ylabel(), dpi)
        real(fig, path, dpi)

    monkeypatch.setattr(ev, "save_figure", spy)
    rc = main(["evaluate", "--policy", "passive", "--occupants", "50M", "--pulses", "paper,sled",
               "--equipment", "0,20", "--no-oracle", "--plots", str(tmp_path), "--plot-case", "sled,20",
               "--format", "svg", "--units", "lbf", "--dpi", "150"])
    assert rc == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["peak_over_iarv.svg", "time_50M.svg"]
    title, ylabel, dpi = seen["time_50M.svg"]
    assert "sled pulse, 20 kg" in title and ylabel == "lumbar load (lbf)" and dpi == 150
    out = capsys.readouterr().out
    assert "wrote " + str(tmp_path / "time_50M.svg") in out
    assert " peak N " in out                       # the table stays in newtons


@pytest.mark.parametrize("argv, fragment", [
    (["evaluate", "--policy", "bogus"], "unknown policy 'bogus'; valid: a baseline"),
    (["evaluate", "--occupants", "7F"], "valid presets"),
    (["evaluate", "--pulses", "nope"], "valid names"),
    (["evaluate", "--occupants", ","], "empty list"),
    (["evaluate", "--equipment", "x"], "--equipment"),
    (["evaluate", "--policy", "/no/such/model.zip"], "does not exist"),
    (["evaluate", "--plot-case", "sled"], "--plot-case applies to the plots; give --plots too"),
    (["evaluate", "--plots", "/tmp", "--plot-case", "bumpy"], "--plot-case 'bumpy': pulse 'bumpy' is not one of --pulses"),
    (["evaluate", "--plots", "/tmp", "--plot-case", "paper,7"], "equipment 7 kg is not one of --equipment (0, 20)"),
    (["evaluate", "--plots", "/tmp", "--plot-case", "paper,x"], "--plot-case 'paper,x': the equipment must be a number"),
    (["evaluate", "--plots", "/tmp", "--dpi", "5"], "--dpi must be between 50 and 1200, got 5"),
    (["evaluate", "--oracle-workers", "0"], "--oracle-workers must be a positive integer"),
    (["evaluate", "--no-oracle", "--oracle-workers", "2"], "--oracle-workers solves the oracle bound, which "
                                                           "--no-oracle skips; give one of them"),
])
def test_evaluate_bad_input_is_a_clear_error_before_running(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


SMALL = ["evaluate", "--policy", "passive", "--occupants", "50M", "--pulses", "paper", "--equipment", "0",
         "--no-oracle"]


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if evaluate loads a policy or simulates (a refusal must come before any of it)."""
    from crashseat_env.evaluation import evaluate as ev
    from crashseat_env.agents import registry

    def work(*args, **kwargs):
        raise AssertionError("evaluate did work before refusing its output path")

    monkeypatch.setattr(registry, "resolve_policy", work)
    monkeypatch.setattr(ev, "run_policy", work)


@pytest.mark.parametrize("option, where, fragment", [
    ("--plots", "afile", "--plots '{tmp}/afile' is a file, not a folder"),
    ("--plots", "afile/plots", "--plots '{tmp}/afile/plots': cannot create the folder, '{tmp}/afile' is a file"),
    ("--json", "afile/r.json", "--json '{tmp}/afile/r.json': its folder '{tmp}/afile' is a file"),
    ("--csv", "afile/deeper/r.csv", "--csv '{tmp}/afile/deeper/r.csv': cannot create the folder, '{tmp}/afile' is "
                                    "a file"),
    ("--json", "new/", "--json '{tmp}/new/' names a folder, not a file"),
    ("--csv", "adir", "--csv: output path '{tmp}/adir' is a folder, not a file"),
])
def test_evaluate_refuses_an_output_it_cannot_write_before_any_work(option, where, fragment, tmp_path, capsys,
                                                                    no_work):
    (tmp_path / "afile").write_text("a regular file\n")
    (tmp_path / "adir").mkdir()
    path = f"{tmp_path}/{where}"
    assert main(SMALL + [option, path]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"crashseat evaluate: error: {fragment.format(tmp=tmp_path)}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"]      # nothing created


def test_evaluate_creates_missing_output_folders(tmp_path, capsys):
    out = tmp_path / "a" / "b"
    argv = SMALL + ["--json", str(out / "json" / "r.json"), "--csv", str(out / "csv" / "r.csv"),
                    "--plots", str(out / "plots" / "deeper"), "--format", "svg"]
    assert main(argv) == 0
    assert json.loads((out / "json" / "r.json").read_text())["results"][0]["occupant"] == "50M"
    assert (out / "csv" / "r.csv").read_text().count("\n") >= 2
    assert sorted(p.name for p in (out / "plots" / "deeper").iterdir()) == ["peak_over_iarv.svg", "time_50M.svg"]


def test_evaluate_creates_no_folder_when_another_argument_is_bad(tmp_path, capsys):
    argv = ["evaluate", "--policy", "bogus", "--json", str(tmp_path / "j" / "r.json"), "--plots", str(tmp_path / "p")]
    assert main(argv) == 2
    assert "unknown policy 'bogus'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("flag, value", [("--format", "gif"), ("--units", "N")])
def test_evaluate_bad_figure_choice_is_argparses_one_line_error(flag, value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--plots", "/tmp", flag, value])
    assert exc.value.code == 2
    assert f"argument {flag}: invalid choice: '{value}'" in capsys.readouterr().err


def test_corrupt_model_file_is_a_clear_error(tmp_path, capsys):
    bad = tmp_path / "broken.zip"
    bad.write_bytes(b"not a zip at all")
    assert main(["evaluate", "--policy", str(bad), "--no-oracle"]) == 2
    assert "not an SB3 .zip" in capsys.readouterr().err


@pytest.mark.slow
def test_trained_sb3_model_loads_as_a_policy_and_mismatch_is_caught(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    from crashseat_env.agents import load_sb3_policy
    from crashseat_env import make_sb3_vec_env

    model = PPO("MlpPolicy", make_sb3_vec_env(4, max_episode_s=0.05), n_steps=32, batch_size=64, device="cpu", seed=0)
    model.learn(128)
    path = tmp_path / "m.zip"
    model.save(path)
    pol = load_sb3_policy(path)
    recs = run_policy(pol, GRID)["records"]
    assert all(np.isfinite(r["peak_lumbar_N"]) for r in recs)
    full = PPO("MlpPolicy", make_sb3_vec_env(2, observe="full", max_episode_s=0.05), n_steps=32, batch_size=64,
               device="cpu")
    full.save(tmp_path / "full.zip")
    with pytest.raises(ValueError, match="trained for observations of shape"):
        load_sb3_policy(tmp_path / "full.zip")
    other = PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=32, batch_size=32, device="cpu")
    other.save(tmp_path / "pendulum.zip")
    with pytest.raises(ValueError, match="shape"):
        load_sb3_policy(tmp_path / "pendulum.zip")


def test_skyhook_readings_differ_and_respect_saturation():
    from crashseat_env.physics.params import MR_MAX_FORCE_N

    peaks = {}
    for name in ("skyhook-paper", "skyhook-paper-text", "skyhook-paper-remaining", "skyhook-paper-switched"):
        res = run_policy(get_policy(name), GRID, record=True)
        assert np.nanmax(res["history"]["ea_force_N"]) <= MR_MAX_FORCE_N + 300.0 * 15  # yield cap + viscous term
        peaks[name] = tuple(round(r["peak_lumbar_N"], 3) for r in res["records"])
    assert len(set(peaks.values())) == len(peaks)


def test_skyhook_gains_interpolate_between_presets():
    from crashseat_env.baselines.skyhook import Skyhook, preset_seat_pan_weights_N

    sk = Skyhook()
    w = preset_seat_pan_weights_N()
    assert sk._interp(w[1], "G1") == pytest.approx(2000.0)
    mid = 0.5 * (w[0] + w[1])
    assert sk._interp(mid, "G1") == pytest.approx(1500.0)
    with pytest.raises(ValueError, match="form"):
        Skyhook(form="cubic")
    with pytest.raises(ValueError, match="d_seat"):
        Skyhook(d_seat="elsewhere")


@pytest.mark.slow
def test_reproduce_writes_document(tmp_path):
    from crashseat_env.reports.reproduce import run

    out = run(tmp_path)
    text = (tmp_path / "REPRODUCTION.md").read_text()
    assert "1477" in text and "926" in text and "passive" in text
    assert "passive" in out["results"]
    assert (tmp_path / "figures" / "reproduction" / "peak_over_iarv.png").exists()


@pytest.mark.slow
def test_evaluate_solves_missing_bounds_in_oracle_workers_to_the_same_figures(tmp_path, monkeypatch):
    argv = ["evaluate", "--policy", "passive", "--occupants", "62,88", "--pulses", "paper", "--equipment", "3"]
    figures = {}
    for workers in (None, 2):
        monkeypatch.setenv("CRASHSEAT_CACHE_DIR", str(tmp_path / f"cache-{workers}"))   # cold: the bounds are solved
        out = tmp_path / f"e-{workers}.json"
        assert main(argv + ["--json", str(out)] + ([] if workers is None else ["--oracle-workers", str(workers)])) == 0
        figures[workers] = [(r["occupant"], r["oracle_peak_lumbar_N"]) for r in json.loads(out.read_text())["results"]]
        assert len(list((tmp_path / f"cache-{workers}").glob("oracle_*.json"))) == 2
    assert figures[2] == figures[None] and all(bound > 0 for _, bound in figures[2])
