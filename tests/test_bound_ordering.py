"""The yardsticks' ordering on the default grid (issue: baselines and evaluation, 'Done when')."""
import pytest

from crashseat_env.baselines import get_policy
from crashseat_env.evaluation.evaluate import make_grid, run_policy

#: Minutes of subprocesses, oracle solves or training: outside the inner loop (`pytest -m "not slow"`).
pytestmark = pytest.mark.slow

NAMES = ("passive", "constant-ideal", "oracle", "skyhook-paper", "skyhook-tuned", "skyhook-paper-switched")


@pytest.fixture(scope="module")
def results():
    grid = make_grid()
    return {name: run_policy(get_policy(name), grid)["records"] for name in NAMES}


def test_oracle_le_constant_ideal_le_passive_where_passive_stays_off_the_stop(results):
    checked = 0
    for o, c, p in zip(results["oracle"], results["constant-ideal"], results["passive"]):
        assert o["peak_lumbar_N"] <= c["peak_lumbar_N"] + 1e-6
        if not p["end_stop_hit"]:
            assert c["peak_lumbar_N"] <= p["peak_lumbar_N"] + 1e-6
            checked += 1
    assert checked >= 8


def test_oracle_le_every_baseline_that_stays_off_the_end_stop(results):
    for name in NAMES:
        for o, r in zip(results["oracle"], results[name]):
            if not r["end_stop_hit"]:
                assert o["peak_lumbar_N"] <= r["peak_lumbar_N"] + 1e-6, (name, r["occupant"], r["pulse"])


def test_oracle_avoids_the_end_stop_where_any_baseline_does(results):
    for i, o in enumerate(results["oracle"]):
        if any(not results[n][i]["end_stop_hit"] for n in NAMES):
            assert not o["end_stop_hit"]


def test_skyhook_tuned_le_skyhook_paper_on_paper_pulse(results):
    for t, s in zip(results["skyhook-tuned"], results["skyhook-paper"]):
        if t["pulse"] == "paper" and t["equipment_kg"] == 0:
            assert t["peak_lumbar_N"] <= s["peak_lumbar_N"]
            assert not t["end_stop_hit"]
