"""The shipped pretrained policies load on a fresh install and evaluate on one scenario."""
import json

import pytest

from crashseat_env.agents import PRETRAINED, PRETRAINED_MODELS, load_pretrained
from crashseat_env.cli import main
from crashseat_env.evaluation.evaluate import make_grid, run_policy


@pytest.mark.parametrize("name", sorted(PRETRAINED_MODELS))
def test_pretrained_policy_loads_and_evaluates(name):
    path = PRETRAINED_MODELS[name]
    assert path.is_file()
    pol = load_pretrained(name)
    recs = run_policy(pol, make_grid(["50M"], ["paper"], [0.0]))["records"]
    assert recs[0]["policy"] == name and recs[0]["peak_lumbar_N"] > 0
    meta = json.loads(path.with_name("training_summary.json").read_text())
    if "commands" in meta:      # trained through the torch twin (v2): its stages
        assert all(c.startswith("python -m crashseat_env.agents.twin_train") for c in meta["commands"])
    else:                       # a train.py run (v1)
        assert meta["command"].startswith("python train.py") and meta["num_timesteps"] > 0
    assert PRETRAINED == PRETRAINED_MODELS["pretrained"]


def test_each_earlier_version_stays_loadable_under_its_name():
    from crashseat_env.agents import PRETRAINED_VERSIONS, RIDE_PRETRAINED_MODELS

    shipped = {**PRETRAINED_MODELS, **RIDE_PRETRAINED_MODELS}
    for name, version in PRETRAINED_VERSIONS.items():
        assert version >= 2 and shipped[name].is_file()
        for k in range(1, version):
            old = shipped[f"{name}-v{k}"]
            assert old.is_file() and old != shipped[name]


def test_unknown_pretrained_name_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown pretrained policy 'robust'; valid: pretrained, pretrained-robust"):
        load_pretrained("robust")


def test_evaluate_cli_accepts_pretrained(tmp_path):
    out = tmp_path / "p.json"
    assert main(["evaluate", "--policy", "pretrained", "--occupants", "50M", "--pulses", "paper", "--equipment", "0",
                 "--no-oracle", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["results"][0]["policy"] == "pretrained"


#: The shipped models' commands (N) on fixed observations, recorded (as exact hex floats, with torch 2.13.0 on
#: the project's CPU) before the control pipeline and the plain statistics files replaced the hand-built
#: evaluation stack and the pickles.  Three systems, six decisions (the history lags reach back into them).
#: Compared to float32 round-off, not bit for bit, so that another torch build (a CUDA one, another version)
#: passes while a change of the pipeline (a lost lag, other statistics, a wrong scale) fails by far.
#: ``pretrained-robust``'s were recorded again when it was retrained on CrashSeat-v1 (a new model).  The v1 models
#: keep their records under their version names; ``pretrained-robust`` (v2, trained through the torch twin) and
#: ``pretrained`` (v3, the same with the edge pools; its v2 record kept as ``pretrained-v2``) were recorded when
#: they were shipped.
PINNED_ACTIONS = {
    "pretrained": [
        ["0x1.5c09462150000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.46987e1be0000p+13", "0x0.0p+0", "0x1.fc32444000000p+7"],
        ["0x1.32706156e0000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.d4c0000000000p+13", "0x0.0p+0", "0x1.44c3445800000p+9"],
        ["0x1.8523c39b60000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.6e5be059a0000p+13", "0x0.0p+0", "0x0.0p+0"]],
    "pretrained-v2": [
        ["0x1.57a60359e0000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.406f3e2b40000p+13", "0x0.0p+0", "0x1.036f718400000p+9"],
        ["0x1.26ce1f9000000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.d4c0000000000p+13", "0x0.0p+0", "0x1.ca50607400000p+9"],
        ["0x1.7aed936de0000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.60091e2a20000p+13", "0x0.0p+0", "0x0.0p+0"]],
    "pretrained-robust": [
        ["0x1.d4c0000000000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.d9c02d24b8000p+12", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.80433ef0c0000p+12", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.602a5ce820000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.54475a9780000p+12", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.d4c0000000000p+13", "0x0.0p+0", "0x0.0p+0"]],
    "pretrained-v1": [
        ["0x1.669ddd0680000p+13", "0x1.2e0692b000000p+7", "0x0.0p+0"],
        ["0x1.4585ffb920000p+13", "0x0.0p+0", "0x1.45572e8e00000p+10"],
        ["0x1.111e982800000p+13", "0x1.6d4ba00000000p+5", "0x0.0p+0"],
        ["0x1.b2226e9940000p+13", "0x1.08c96a6800000p+8", "0x1.4dbc61de00000p+10"],
        ["0x1.4c1b7d78b0000p+13", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.5cfbb3e5d0000p+13", "0x1.3483918800000p+10", "0x0.0p+0"]],
    "pretrained-robust-v1": [
        ["0x1.89cfb7da40000p+13", "0x1.e657400800000p+9", "0x0.0p+0"],
        ["0x1.8d5bdff360000p+12", "0x1.79e2480000000p+1", "0x0.0p+0"],
        ["0x1.7534fa99c0000p+12", "0x1.977ed90000000p+9", "0x0.0p+0"],
        ["0x1.2e70c3e610000p+13", "0x1.06bc7d4d80000p+11", "0x0.0p+0"],
        ["0x1.ad1f1cb4e8000p+12", "0x0.0p+0", "0x0.0p+0"],
        ["0x1.5cf07b6e40000p+13", "0x1.50069ec580000p+11", "0x0.0p+0"]],
}


@pytest.mark.parametrize("name", sorted(PINNED_ACTIONS))
def test_shipped_models_give_their_recorded_actions(name):
    import numpy as np

    from crashseat_env.evaluation.policy import ScenarioView

    pol = load_pretrained(name)
    pol.reset(None)
    rng = np.random.default_rng(1234)
    for step, want in enumerate(PINNED_ACTIONS[name]):
        obs = rng.uniform(-0.9, 0.9, (3, 10)).astype(np.float32)
        got = pol.act(obs, ScenarioView(None, np.full(3, step * 1e-3), 1e-3))
        np.testing.assert_allclose(np.asarray(got, dtype=np.float64), [float.fromhex(x) for x in want],
                                   rtol=1e-5, atol=1e-2, err_msg=f"decision {step}")
