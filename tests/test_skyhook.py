"""skyhook-tuned: the stored gains (baselines/skyhook_tuned.json), their search (baselines/tune_skyhook.py)
and the loader's errors."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from crashseat_env.baselines import get_policy
from crashseat_env.baselines.skyhook import D_SEAT_READINGS, FORMS, TUNED_GAINS_FILE, Skyhook, skyhook_tuned
from crashseat_env.baselines.tune_skyhook import BatchedSkyhook, write_json
from crashseat_env.evaluation.evaluate import run_policy
from crashseat_env.physics.params import IARV_N, PRESET_NAMES, STROKE_LIMIT_M

ROOT = Path(__file__).resolve().parents[1]
PAPER = [{"occupant": p, "pulse": "paper", "equipment_kg": 0.0} for p in PRESET_NAMES]
REQUIRED = ("gains", "form", "d_seat", "objective", "per_preset", "command", "search")
PER_PRESET = ("peak_lumbar_N", "stroke_max_m", "end_stop_hit", "paper_gains_peak_lumbar_N")


def by_preset(policy) -> dict:
    return {r["occupant"]: r for r in run_policy(policy, PAPER)["records"]}


@pytest.fixture(scope="module")
def stored() -> dict:
    return json.loads(TUNED_GAINS_FILE.read_text())


@pytest.fixture(scope="module")
def runs() -> dict:
    return {"tuned": by_preset(skyhook_tuned()), "paper": by_preset(get_policy("skyhook-paper"))}


def check_payload(data: dict) -> None:
    for k in REQUIRED:
        assert k in data, k
    assert data["form"] in FORMS and data["d_seat"] in D_SEAT_READINGS
    for p in PRESET_NAMES:
        g = data["gains"][p]
        assert all(np.isfinite(g[k]) and g[k] > 0 for k in ("G1", "G2", "d_L")), g
        assert g["d_L"] <= STROKE_LIMIT_M
        rec = data["per_preset"][p]
        for k in PER_PRESET:
            assert k in rec, (p, k)
        assert rec["end_stop_hit"] is False
        assert rec["peak_lumbar_N"] <= rec["paper_gains_peak_lumbar_N"]


def test_stored_file_loads_through_skyhook_tuned(stored):
    check_payload(stored)
    assert stored["search"]["quick"] is False
    for policy in (skyhook_tuned(), get_policy("skyhook-tuned")):
        assert isinstance(policy, Skyhook) and policy.name == "skyhook-tuned"
        assert (policy.form, policy.d_seat) == (stored["form"], stored["d_seat"])
        assert policy.gains == stored["gains"]


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_tuned_no_worse_than_paper_without_end_stop_hit(preset, runs, stored):
    tuned, paper, rec = runs["tuned"][preset], runs["paper"][preset], stored["per_preset"][preset]
    assert not tuned["end_stop_hit"]
    assert tuned["peak_lumbar_N"] <= paper["peak_lumbar_N"]
    # the file records what the policy does on the current model (stale file -> rerun the script)
    assert tuned["peak_lumbar_N"] == pytest.approx(rec["peak_lumbar_N"], rel=1e-9)
    assert tuned["stroke_max_m"] == pytest.approx(rec["stroke_max_m"], rel=1e-9)
    assert paper["peak_lumbar_N"] == pytest.approx(rec["paper_gains_peak_lumbar_N"], rel=1e-9)
    assert rec["iarv_N"] == IARV_N[preset]


def test_stored_reading_is_the_best_eligible_one(stored):
    readings = stored["search"]["readings"]
    assert len(readings) == len(FORMS) * len(D_SEAT_READINGS)
    eligible = {k: v["mean_peak_over_iarv"] for k, v in readings.items() if v["eligible"]}
    chosen = f"{stored['form']}/{stored['d_seat']}"
    assert eligible[chosen] == min(eligible.values())
    # the default reading (eq. 3 as printed) is always eligible: Table 3's gains are among its candidates
    assert readings["printed/stroke"]["eligible"]


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("d_seat", D_SEAT_READINGS)
def test_batched_variant_is_the_law(form, d_seat):
    """With the same gains for every preset the interpolation is exact, so the batched candidates must play
    exactly like Skyhook itself."""
    sets = [(1000.0, 10.0, 0.335), (500.0, 800.0, 0.2)]
    x = np.array([s for s in sets for _ in PRESET_NAMES])
    batched = run_policy(BatchedSkyhook(x[:, 0], x[:, 1], x[:, 2], form=form, d_seat=d_seat), PAPER * len(sets))
    got = np.array([r["peak_lumbar_N"] for r in batched["records"]])
    want = []
    for g1, g2, d_l in sets:
        gains = {p: {"G1": g1, "G2": g2, "d_L": d_l} for p in PRESET_NAMES}
        want += [r["peak_lumbar_N"] for r in run_policy(Skyhook(gains, form=form, d_seat=d_seat), PAPER)["records"]]
    np.testing.assert_array_equal(got, np.array(want))


def test_batched_variant_rejects_wrong_candidate_count():
    policy = BatchedSkyhook([1000.0, 1000.0], [10.0, 10.0], [0.335, 0.335])
    with pytest.raises(ValueError, match="2 candidates for a batch of 3"):
        run_policy(policy, PAPER)


@pytest.mark.slow
def test_quick_search_writes_a_valid_file(tmp_path):
    out = tmp_path / "tuned.json"
    before = TUNED_GAINS_FILE.read_bytes()
    proc = subprocess.run([sys.executable, "-m", "crashseat_env.baselines.tune_skyhook", "--quick", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert TUNED_GAINS_FILE.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tuned.json"]  # no temp file left behind
    data = json.loads(out.read_text())
    check_payload(data)
    assert data["search"]["quick"] is True and "--quick" in data["command"]
    replay = by_preset(skyhook_tuned(out))
    for p in PRESET_NAMES:
        assert replay[p]["peak_lumbar_N"] == pytest.approx(data["per_preset"][p]["peak_lumbar_N"], rel=1e-9)
        assert not replay[p]["end_stop_hit"]


@pytest.mark.parametrize("text", ["", "{not json", "[1, 2]", "null", '{"form": "switched"}', '{"gains": [1, 2]}',
                                  '{"gains": {"5F": {"G1": 1, "G2": 1, "d_L": 0.3}}}',
                                  '{"gains": {"5F": {}, "50M": {}, "95M": {}}}',
                                  '{"gains": {"5F": {"G1": "x", "G2": 1, "d_L": 0.3}, "50M": {"G1": 1, "G2": 1, '
                                  '"d_L": 0.3}, "95M": {"G1": 1, "G2": 1, "d_L": 0.3}}}',
                                  '{"gains": {"5F": {"G1": 1, "G2": 1, "d_L": 0.3}, "50M": {"G1": 1, "G2": 1, '
                                  '"d_L": 0.3}, "95M": {"G1": 1, "G2": 1, "d_L": 0.3}}, "form": "linear"}'])
def test_malformed_file_gives_value_error_naming_it(tmp_path, text):
    path = tmp_path / "bad_tuned.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(str(path))):
        skyhook_tuned(path)


def test_missing_file_gives_value_error_naming_it(tmp_path):
    path = tmp_path / "absent.json"
    with pytest.raises(ValueError, match=re.escape(str(path))):
        skyhook_tuned(path)


def test_write_json_is_atomic(tmp_path):
    out = tmp_path / "tuned.json"
    write_json({"a": 1}, out)
    assert json.loads(out.read_text()) == {"a": 1}
    with pytest.raises(TypeError):
        write_json({"a": object()}, out)  # fails once the temp file exists: the old file stays, the temp file goes
    assert json.loads(out.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tuned.json"]
    with pytest.raises(ValueError, match="does not exist"):
        write_json({"a": 1}, tmp_path / "no_such_folder" / "tuned.json")
