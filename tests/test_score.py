"""crashseat score: the versioned suites, the score's plumbing (versions in every output, ratios to the bound,
the best sensor-feedback law named) and the CLI, with a stand-in bound so that no oracle is solved here; one
slow end-to-end run with the real oracle."""
from __future__ import annotations

import json

import numpy as np
import pytest

import crashseat_env
from crashseat_env.reports import score as sc
from crashseat_env.evaluation import suites as sv
from crashseat_env.agents import registry
from crashseat_env.cli import main
from crashseat_env.physics.pulses import get_pulse


def test_suites_are_fixed_named_and_versioned():
    default, held = sv.suite("default"), sv.suite("held-out")
    assert len(default) == 24 and len(held) == 16
    assert {s["pulse"] for s in held} == {"tri40g35fps", "tri45g45fps"}
    assert {s["occupant"] for s in held} == set(sv.HELD_OUT_OCCUPANTS)
    p = get_pulse("tri45g45fps")                       # the held-out pulses are named pulses now
    assert p.peak_g == 45.0 and abs(p.dv_ftps - 45.0) < 1e-12
    assert sv.describe()["suite_version"] == sv.SUITE_VERSION
    assert sv.condition("robust") == {"sensor_noise_std": 0.01, "mr_lag_s": 0.01} and sv.condition("nominal") == {}
    with pytest.raises(ValueError, match="unknown suite 'hard'"):
        sv.suite("hard")
    with pytest.raises(ValueError, match="unknown condition 'noisy'"):
        sv.condition("noisy")


@pytest.fixture
def stand_in_bound(monkeypatch):
    """The oracle replaced by soft-landing-feedback and the yardsticks cut to two laws: plumbing, not physics."""
    real = registry.resolve_policy

    def resolve(spec):
        return real("soft-landing-feedback" if spec == "oracle" else spec)

    monkeypatch.setattr(registry, "resolve_policy", resolve)
    monkeypatch.setattr(sc, "yardsticks", lambda: ("soft-landing", "vlea"))
    monkeypatch.setattr(sc, "REFERENCE_POLICIES", ("passive",))
    import crashseat_env.baselines as bl
    monkeypatch.setattr(bl, "SENSOR_FEEDBACK", ("soft-landing", "vlea"))


def test_score_ratios_are_to_the_bound_scenario_by_scenario(stand_in_bound):
    data = sc.measure("passive", suites=("held-out",))
    c = sc.condition_block(data, "passive", {})
    assert c["best_sensor_feedback"] in ("soft-landing", "vlea")
    rows = c["suites"]["held-out"]
    assert rows["oracle"]["mean_peak_over_oracle"] == 1.0 and rows["oracle"]["scenarios"] == 16
    recs = data["held-out"]["records"]
    mine = [r for r in recs if r["policy"] == "passive"]
    bound = [r for r in recs if r["policy"] == "oracle"]          # the stand-in, run as the bound
    ratios = np.array([a["peak_lumbar_N"] / b["peak_lumbar_N"] for a, b in zip(mine, bound)])
    assert len(mine) == len(bound) == 16
    assert rows["passive"]["mean_peak_over_oracle"] == pytest.approx(ratios.mean(), rel=1e-12)
    assert rows["passive"]["worst_peak_over_oracle"] == pytest.approx(ratios.max(), rel=1e-12)
    assert rows["passive"]["end_stop_hits"] == sum(r["end_stop_hit"] for r in mine)


def test_cli_scores_a_users_controller_and_writes_json(stand_in_bound, tmp_path, capsys):
    ctrl = tmp_path / "mine.py"
    ctrl.write_text("import numpy as np\n\ndef constant(obs):\n    return np.full(obs.shape[0], 9000.0)\n")
    out = tmp_path / "score.json"
    assert main(["score", f"{ctrl}:constant", "--condition", "nominal", "--suite", "held-out", "--json", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert payload["policy"] == f"{ctrl}:constant" and payload["suite_version"] == sv.SUITE_VERSION
    assert payload["env_id"] == crashseat_env.ENV_ID and payload["package_version"] == crashseat_env.__version__
    assert payload["suites"] == ["held-out"] and list(payload["conditions"]) == ["nominal"]
    assert f"{ctrl}:constant" in payload["conditions"]["nominal"]["all_suites"]
    text = capsys.readouterr().out
    assert "condition nominal" in text and f"suites v{sv.SUITE_VERSION}" in text and crashseat_env.ENV_ID in text


def test_cli_refuses_an_unknown_policy_before_scoring(capsys):
    assert main(["score", "no-such-policy", "--suite", "held-out"]) == 2
    err = capsys.readouterr().err
    assert "unknown policy" in err
    assert "pretrained-robust" in err and "file.py:name" in err and "soft-landing-feedback" in err


def test_decision_cost_is_per_system_and_positive():
    cost = sc.decision_cost("soft-landing-feedback", batch=(1, 4), decisions=5)
    assert set(cost) == {1, 4}
    assert all(0 < c["mean_s_per_decision_per_system"] <= c["worst_s_per_decision_per_system"] for c in cost.values())


@pytest.mark.slow
def test_score_end_to_end_with_the_oracle():
    payload = sc.score("soft-landing-feedback", conditions=("nominal",), suites=("held-out",))
    rows = payload["conditions"]["nominal"]["suites"]["held-out"]
    assert rows["oracle"]["mean_peak_over_oracle"] == 1.0
    for name, m in rows.items():          # the bound is a lower bound on every causal controller's peak
        if name != "oracle":
            assert m["mean_peak_over_oracle"] >= 1.0 - 1e-9, name
