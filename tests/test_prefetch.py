"""train.py's background evaluations (agents/prefetch.py): the oracle bounds and the final table's baselines solved
in a worker process give the run what the main process would have computed."""
import json
import math
import re

import pytest

from crashseat_env.agents import final, train
from crashseat_env.agents.callbacks import BOUND_JOB
from crashseat_env.agents.prefetch import Prefetch


def _fails(message):
    raise ValueError(message)


def test_jobs_in_a_worker_give_the_in_process_results():
    with Prefetch(1) as background, Prefetch(0) as here:
        assert background.background and not here.background
        for p in (background, here):
            p.submit("f", math.factorial, 20)
            p.submit(("final", "x"), math.comb, 30, 7)
        assert background.result("f") == here.result("f") == math.factorial(20)
        assert background.result(("final", "x")) == here.result(("final", "x")) == math.comb(30, 7)
        assert background.ready("f") and here.ready("f")


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_a_failing_job_raises_where_its_result_is_asked_for():
    with Prefetch(1) as p:
        p.submit("bad", _fails, "the job's own message")
        with pytest.raises(ValueError, match="the job's own message"):
            p.result("bad")


@pytest.mark.parametrize("workers", [-1, 1.5, True, "1"])
def test_a_bad_worker_count_is_refused_naming_the_key(workers):
    with pytest.raises(ValueError, match="background_workers must be a non-negative integer"):
        Prefetch(workers)


def test_the_config_key_is_checked_and_may_change_on_resume():
    from crashseat_env.agents.config import TrainConfig

    with pytest.raises(ValueError, match="background_workers"):
        TrainConfig.from_dict({"background_workers": 9})
    assert TrainConfig.from_dict({}).resumed({"background_workers": 0}).run.background_workers == 0


class _LateBound(Prefetch):
    """In-process jobs whose selection bound is not ready for the first ``late`` times it is asked about (the
    callback asks at every step while evaluations wait), as when a worker is still solving it."""

    late = 300
    background = True

    def ready(self, key):
        if key == BOUND_JOB and self.late > 0:
            _LateBound.late -= 1
            return False
        return super().ready(key)


SMALL = ["--total-timesteps", "4096", "--num-envs", "8", "--eval-every", "1024", "--checkpoint-every", "4096",
         "--no-final-eval"]


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_evaluations_made_before_the_bound_are_scored_when_it_arrives(tmp_path, monkeypatch, capsys):
    """The callback's side of the Selector: the evaluations made before the bound are saved as units, scored
    when it arrives, the best copied from its unit, and pending/ cleared.  That they keep the model an in-process
    bound keeps is the Selector's (tests/test_selection.py), without a run."""
    config = tmp_path / "c.toml"
    config.write_text("validation_scenarios = 3\n")
    monkeypatch.setattr(train, "Prefetch", _LateBound)
    assert train.main(SMALL + ["--config", str(config), "--out", str(tmp_path), "--name", "late"]) == 0
    lines = [x for x in capsys.readouterr().out.splitlines() if x.startswith("eval at")]
    assert _LateBound.late == 0                              # the bound was late for 300 questions
    # asked once by the evaluation at 1024 steps, then at every step: those at 1024, 2048 and 3072 steps wait
    assert len(lines) == 4 and [("(scored when the oracle bound arrived)" in x) for x in lines] == [True] * 3 + [False]
    scores = {int(re.match(r"eval at ([\d,]+) steps", x)[1].replace(",", "")): float(re.search(r"score ([\d.]+)", x)[1])
              for x in lines}
    run = tmp_path / "late"
    best = json.loads((run / "best_model.json").read_text())
    assert best == json.loads((run / "best_model.crashseat.json").read_text())["selection"]
    assert best["num_timesteps"] == min(scores, key=scores.get) and round(best["score"], 3) == min(scores.values())
    assert not (run / "pending").exists()                   # the units kept for them are gone


@pytest.mark.slow
def test_a_run_with_a_background_worker_matches_one_without(tmp_path, monkeypatch):
    monkeypatch.setattr(train, "MIN_BACKGROUND_TIMESTEPS", 0)      # a worker even for a tiny budget
    config = tmp_path / "c.toml"
    config.write_text("validation_scenarios = 4\n")
    args = ["--total-timesteps", "2048", "--num-envs", "8", "--eval-every", "1024", "--checkpoint-every", "2048",
            "--final-eval-grid", "paper", "--config", str(config), "--out", str(tmp_path)]
    assert train.main(args + ["--name", "w1", "--background-workers", "1"]) == 0
    assert train.main(args + ["--name", "w0", "--background-workers", "0"]) == 0
    w1, w0 = tmp_path / "w1", tmp_path / "w0"
    assert (w1 / "background.log").is_file() and not (w0 / "background.log").exists()
    assert json.loads((w1 / "best_model.json").read_text()) == json.loads((w0 / "best_model.json").read_text())
    a, b = (json.loads((run / "evaluation.json").read_text()) for run in (w1, w0))
    assert a["results"] == b["results"] and a["summary"] == b["summary"]
    assert {r["policy"] for r in a["results"]} == {"learned", "oracle", *final.FINAL_BASELINES}
