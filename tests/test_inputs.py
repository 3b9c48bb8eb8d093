"""Inputs that used to pass validation and fail later: each now fails early, naming the parameter."""
import numpy as np
import pytest

from crashseat_env.physics import pulses as pu
from crashseat_env.cli import main
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.physics.params import make_params
from crashseat_env.physics.pulses import FT, triangle


@pytest.mark.parametrize("kw, name", [
    (dict(equipment_kg=1000.0), "equipment_kg"), (dict(seat_mass_kg=1e4), "seat_mass_kg"),
    (dict(flea_load_N=1e9), "flea_load_N"), (dict(leg_coupled=0.5), "leg_coupled"), (dict(leg_count=0), "leg_count"),
    (dict(m_head=1000.0), "segment masses"), (dict(pulse=triangle(peak_g=80.0, dv_mps=150 * FT)), "pulse_dv_mps"),
    (dict(pulse=triangle(peak_g=300.0, dv_mps=100 * FT)), "pulse_peak_g"),
])
def test_out_of_envelope_parameters_are_refused(kw, name):
    with pytest.raises(ValueError, match=name):
        make_params(**kw)


def test_segment_overrides_set_the_occupant_and_its_limit():
    p = make_params(m_head=10.0)
    assert p.occupant_mass_kg[0] == pytest.approx(76.56 - 5.10 + 10.0)
    assert 6205.0 < p.iarv_N[0] < 7815.0          # between 50M's and 95M's, as for any 81.5 kg occupant


def test_csv_with_a_byte_order_mark_keeps_its_first_row(tmp_path):
    rows = "0.0,0.0\n0.01,200.0\n0.02,0.0\n"
    plain, bom = tmp_path / "plain.csv", tmp_path / "bom.csv"
    plain.write_text(rows)
    bom.write_bytes(b"\xef\xbb\xbf" + rows.encode())
    np.testing.assert_array_equal(pu.from_csv(bom).accel_mps2, pu.from_csv(plain).accel_mps2)


def test_csv_header_units_are_honoured_or_refused(tmp_path):
    si, named = tmp_path / "si.csv", tmp_path / "ms_g.csv"
    si.write_text("t_s,a_mps2\n0.0,0.0\n0.01,196.133\n0.02,0.0\n")
    named.write_text("t_ms,a_g\n0,0\n10,20\n20,0\n")
    a, b = pu.from_csv(si), pu.from_csv(named)
    assert a.dv_mps == pytest.approx(b.dv_mps, rel=1e-9) and a.duration_s == pytest.approx(b.duration_s)
    odd = tmp_path / "odd.csv"
    odd.write_text("time_min,accel_ftps2\n0,0\n1,10\n")
    with pytest.raises(ValueError, match="cannot tell the units"):
        pu.from_csv(odd)


def test_csv_size_limit(tmp_path, monkeypatch):
    monkeypatch.setattr(pu, "MAX_CSV_ROWS", 10)
    f = tmp_path / "long.csv"
    f.write_text("".join(f"{i * 0.001},{1.0}\n" for i in range(20)))
    with pytest.raises(ValueError, match="more than 10 rows"):
        pu.from_csv(f)


def test_env_reads_a_csv_pulse_once(tmp_path):
    f = tmp_path / "pulse.csv"
    f.write_text("t_s,a_g\n0,0\n0.027,48\n0.054,0\n")
    env = CrashSeatVectorEnv(2, pulse=str(f))
    env.reset(seed=0)
    dv = env.model.params.pulse_dv_mps.copy()
    f.unlink()                                    # deleted mid-run: the env keeps the pulse it read
    for _ in range(150):
        env.step(np.zeros((2, 1), np.float32))
    env.reset(seed=1)
    np.testing.assert_array_equal(env.model.params.pulse_dv_mps, dv)


def test_seeds_beyond_64_bits_work_and_do_not_wrap():
    env = CrashSeatVectorEnv(3, randomize=True)
    env.reset(seed=2 ** 64 - 2)
    keys_high = env._seeds.copy()
    env.reset(seed=0)
    assert keys_high[2] != env._seeds[0]          # used to wrap: system 2 of 2**64 - 2 was seed 0
    env.reset(seed=2 ** 64)
    assert env._seeds[0] == keys_high[2]          # system i of seed s is seed s + i, as in SyncVectorEnv


@pytest.mark.parametrize("argv, fragment", [
    (["simulate", "--absorber", "mrea", "--force", "-5000"], "--force"),
    (["simulate", "--absorber", "mrea", "--force", "1e9"], "--force"),
    (["simulate", "--horizon", "1e-9"], "horizon_s"),
    (["simulate", "--equipment", "1000"], "equipment_kg"),
])
def test_cli_refuses_early_with_one_line(argv, fragment, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_non_finite_state_is_a_one_line_cli_error(monkeypatch, capsys):
    from crashseat_env.physics import dynamics as dyn
    from crashseat_env.physics import rollout as ro

    def boom(*a, **k):
        raise dyn.NonFiniteStateError("state became non-finite at step 3 in system 0")

    monkeypatch.setattr(ro, "rollout", boom)
    assert main(["simulate"]) == 2
    err = capsys.readouterr().err
    assert "non-finite" in err and "Traceback" not in err


def _train():
    import sys
    from pathlib import Path

    from crashseat_env.agents import train

    return train


@pytest.mark.parametrize("name", ["../../escape", "/tmp/abs", "a/b", ".."])
def test_run_names_are_plain_names(tmp_path, name):
    train = _train()
    with pytest.raises(ValueError, match="plain folder name"):     # refused by the config, before any folder
        train.TrainConfig.from_dict({"out": str(tmp_path), "name": name, "algo": "ppo", "seed": 0})
    assert list(tmp_path.iterdir()) == []


def test_force_starts_a_run_folder_clean_and_refuses_other_folders(tmp_path):
    train = _train()
    config = {"out": str(tmp_path), "name": "run", "algo": "ppo", "seed": 0}
    c = train.TrainConfig.from_dict(config)
    run = train.prepare_run_dir(c, force=False)
    (run / "config.json").write_text("{}")
    (run / "best_model.zip").write_text("an earlier run's model")
    with pytest.raises(ValueError, match="already exists"):
        train.prepare_run_dir(c, force=False)
    assert train.prepare_run_dir(c, force=True) == run and list(run.iterdir()) == []
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep me")
    with pytest.raises(ValueError, match="holds no train.py run"):
        train.prepare_run_dir(train.TrainConfig.from_dict({**config, "name": "mine"}), force=True)
    assert (other / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize("call,given,hint", [
    (lambda: make_params(occupant="50m"), "'50m'", "did you mean '50M'?"),
    (lambda: make_params(pulse="papr"), "'papr'", "did you mean 'paper'?"),
])
def test_a_misspelled_name_gets_the_closest_valid_one(call, given, hint):
    with pytest.raises(ValueError) as err:
        call()
    assert given in str(err.value) and hint in str(err.value)


def test_a_misspelled_policy_gets_the_closest_valid_one_and_a_far_one_none():
    from crashseat_env.agents.registry import resolve_policy

    with pytest.raises(ValueError, match=r"unknown policy 'pretrainedd' \(did you mean 'pretrained'\?\)"):
        resolve_policy("pretrainedd")
    with pytest.raises(ValueError) as err:
        resolve_policy("zzzzqqq")
    assert "did you mean" not in str(err.value)
