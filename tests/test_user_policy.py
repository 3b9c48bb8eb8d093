"""A user's own controller on the command line (``file.py:name``, ``module:name``) and the unit warnings."""
import json

import numpy as np
import pytest

from crashseat_env.agents.registry import is_user_spec, resolve_policy
from crashseat_env.baselines import get_policy
from crashseat_env.cli import main
from crashseat_env.evaluation.evaluate import make_grid, run_policy

CONTROLLER = '''
import numpy as np
from crashseat_env.evaluation.policy import Policy, decode

def constant_9kN(obs):
    return np.full(len(obs), 9000.0)

class Weighted(Policy):
    name = "weighted"
    def act(self, obs, scenario):
        return np.clip(14.0 * decode(obs)["seat_pan_weight_N"], 0.0, 15000.0)

not_a_policy = 42
'''


@pytest.fixture
def user_file(tmp_path):
    f = tmp_path / "mine.py"
    f.write_text(CONTROLLER)
    return f


def test_user_function_and_class_evaluate_from_the_cli(user_file, tmp_path, capsys):
    out = tmp_path / "r.json"
    assert main(["evaluate", "--policy", f"{user_file}:constant_9kN", "--policy", f"{user_file}:Weighted",
                 "--pulses", "paper", "--equipment", "0", "--no-oracle", "--json", str(out)]) == 0
    recs = json.loads(out.read_text())["results"]
    assert {r["policy"] for r in recs} == {f"{user_file}:constant_9kN", "weighted"}
    assert "weighted" in capsys.readouterr().out


def test_user_specs_are_told_apart_and_bad_ones_named(user_file):
    assert is_user_spec("mine.py:f") and is_user_spec("pkg.mod:f")
    assert not is_user_spec("runs/x/best_model.zip") and not is_user_spec("pretrained")
    with pytest.raises(ValueError, match="does not exist"):
        resolve_policy("nosuch.py:f")
    with pytest.raises(ValueError, match="has no 'missing'"):
        resolve_policy(f"{user_file}:missing")
    with pytest.raises(ValueError, match="neither a Policy"):
        resolve_policy(f"{user_file}:not_a_policy")
    with pytest.raises(ValueError, match="cannot import module"):
        resolve_policy("no_such_pkg.sub:f")
    assert resolve_policy("numpy:zeros_like").name == "numpy:zeros_like"


@pytest.mark.parametrize("value, fragment", [(0.5, "normalised action"), (99_999.0, "outside the MREA")])
def test_commands_that_cannot_be_newtons_warn(value, fragment):
    grid = make_grid(occupants=["50M"], pulses=["paper"], equipment=[0.0])
    with pytest.warns(UserWarning, match=fragment):
        run_policy(get_policy(lambda obs: np.full(len(obs), value)), grid)
