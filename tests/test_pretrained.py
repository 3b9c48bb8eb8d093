"""The shipped pretrained policies load on a fresh install and evaluate on one scenario."""
import json

import pytest

from crashseat_env.agents import PRETRAINED, PRETRAINED_MODELS, load_pretrained
from crashseat_env.cli import main
from crashseat_env.evaluate import make_grid, run_policy


@pytest.mark.parametrize("name", sorted(PRETRAINED_MODELS))
def test_pretrained_policy_loads_and_evaluates(name):
    path = PRETRAINED_MODELS[name]
    assert path.is_file()
    pol = load_pretrained(name)
    recs = run_policy(pol, make_grid(["50M"], ["paper"], [0.0]))["records"]
    assert recs[0]["policy"] == name and recs[0]["peak_lumbar_N"] > 0
    meta = json.loads(path.with_name("training_summary.json").read_text())
    assert meta["command"].startswith("python train.py") and meta["num_timesteps"] > 0
    assert PRETRAINED == PRETRAINED_MODELS["pretrained"]


def test_unknown_pretrained_name_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown pretrained policy 'robust'; valid: pretrained, pretrained-robust"):
        load_pretrained("robust")


def test_evaluate_cli_accepts_pretrained(tmp_path):
    out = tmp_path / "p.json"
    assert main(["evaluate", "--policy", "pretrained", "--occupants", "50M", "--pulses", "paper", "--equipment", "0",
                 "--no-oracle", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["results"][0]["policy"] == "pretrained"
