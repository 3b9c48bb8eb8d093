"""train.py's background evaluations (agents/prefetch.py): the oracle bounds and the final table's baselines solved
in a worker process give the run what the main process would have computed."""
import json
import math

import pytest

import train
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
    assert TrainConfig.from_dict({}).resumed({"background_workers": 0}).background_workers == 0


class _LateBound(Prefetch):
    """In-process jobs whose selection bound is not ready for the first ``late`` times it is asked about (the
    callback asks at every step while evaluations wait), as when a worker is still solving it."""

    late = 300
    background = True

    def ready(self, key):
        if key == train.BOUND_JOB and self.late > 0:
            _LateBound.late -= 1
            return False
        return super().ready(key)


SMALL = ["--total-timesteps", "4096", "--num-envs", "8", "--eval-every", "1024", "--checkpoint-every", "4096",
         "--no-final-eval"]


@pytest.mark.slow          # an oracle solve, worker processes or a torch import: outside the inner loop
def test_evaluations_made_before_the_bound_are_scored_when_it_arrives(tmp_path, monkeypatch, capsys):
    config = tmp_path / "c.toml"
    config.write_text("validation_scenarios = 3\n")
    args = SMALL + ["--config", str(config), "--out", str(tmp_path)]
    assert train.main(args + ["--name", "now"]) == 0
    now = capsys.readouterr().out
    monkeypatch.setattr(train, "Prefetch", _LateBound)
    assert train.main(args + ["--name", "late"]) == 0
    late = capsys.readouterr().out
    assert _LateBound.late == 0                              # the bound was late for 300 questions
    # asked once by the evaluation at 1024 steps, then at every step: those at 1024, 2048 and 3072 steps wait
    assert late.count("(scored when the oracle bound arrived)") == 3
    lines = lambda out: [x.split("  (scored")[0] for x in out.splitlines() if x.startswith("eval at")]  # noqa: E731
    assert len(lines(now)) == 4 and sorted(lines(late)) == sorted(lines(now))     # the same scores, later
    for name in ("best_model.json", "best_model.crashseat.json"):
        a, b = (json.loads((tmp_path / run / name).read_text()) for run in ("now", "late"))
        if name == "best_model.crashseat.json":
            a, b = a["selection"], b["selection"]
        assert a == b
    assert not (tmp_path / "late" / "pending").exists()      # the units kept for them are gone


@pytest.mark.slow
def test_a_run_with_a_background_worker_matches_one_without(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text("validation_scenarios = 4\n")
    args = ["--total-timesteps", str(train.MIN_BACKGROUND_TIMESTEPS), "--num-envs", "64", "--eval-every", "25000",
            "--checkpoint-every", "50000", "--final-eval-grid", "paper", "--config", str(config), "--out",
            str(tmp_path)]
    assert train.main(args + ["--name", "w1", "--background-workers", "1"]) == 0
    assert train.main(args + ["--name", "w0", "--background-workers", "0"]) == 0
    w1, w0 = tmp_path / "w1", tmp_path / "w0"
    assert (w1 / "background.log").is_file() and not (w0 / "background.log").exists()
    assert json.loads((w1 / "best_model.json").read_text()) == json.loads((w0 / "best_model.json").read_text())
    a, b = (json.loads((run / "evaluation.json").read_text()) for run in (w1, w0))
    assert a["results"] == b["results"] and a["summary"] == b["summary"]
    assert {r["policy"] for r in a["results"]} == {"learned", "oracle", *train.FINAL_BASELINES}
