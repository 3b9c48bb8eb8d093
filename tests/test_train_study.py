"""The training study's command: bad entries stop early; the report is written from the results file."""
import json

from benchmarks import train_study as ts


def test_unknown_entry_and_missing_docs_folder_stop_before_training(tmp_path, capsys):
    assert ts.main(["--only", "nosuch", "--out", str(tmp_path), "--docs", str(tmp_path)]) == 2
    assert "unknown entries ['nosuch']" in capsys.readouterr().err
    assert ts.main(["--report", "--out", str(tmp_path), "--docs", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_report_lists_every_row_and_the_seed_spread(tmp_path):
    score = {"mean_oracle": 1.1, "worst_oracle": 1.3, "mean_iarv": 1.05, "end_stop_hits": 4, "scenarios": 40,
             "paper_iarv": {}}
    rows = [{"name": "lowstd", "seed": s, "commit": "abc1234", "train_wall_s": 40.0,
             "best_model": {**score, "mean_oracle": 1.1 + 0.02 * s}, "final_model": score} for s in (0, 1)]
    rows[1]["selection"] = {"score": 2.2345, "num_timesteps": 100, "select_by": "validation"}
    (tmp_path / "study.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    text = ts.write_report(tmp_path / "study.jsonl", tmp_path).read_text()
    assert text.count("| lowstd | base with initial policy std") == 2
    assert "| lowstd | 2 | 1.110 (1.100-1.120) |" in text
    assert "| 0 | abc1234 | 40 | - | 1.100 |" in text and "| 1 | abc1234 | 40 | 2.235 | 1.120 |" in text
    assert all(f"`{name}`" in text for name in ts.STUDY)


def test_every_entry_is_a_valid_train_config(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(ts.__file__).resolve().parents[1]))
    import train

    for name, (what, overrides, *env) in ts.STUDY.items():
        config = {**json.loads(json.dumps(train.DEFAULT_CONFIG)), **overrides}
        train.validate_config(config)


def test_rescore_scores_robust_entries_under_noise_and_lag_and_reports_them(tmp_path, monkeypatch):
    """--rescore re-scores saved models without training; entries trained with noise or lag are also scored
    under the robustness condition of docs/RESULTS.md and get a table of their own."""
    calls = []

    def fake_score(path, env_kwargs=None):
        calls.append((path.name, env_kwargs))
        mean = 1.2 if env_kwargs else 1.1
        return {"mean_oracle": mean, "worst_oracle": 1.3, "mean_iarv": 1.0, "end_stop_hits": 2, "scenarios": 40,
                "paper_iarv": {}}

    monkeypatch.setattr(ts, "score", fake_score)
    rows = [{"name": name, "seed": 0, "commit": "abc1234", "train_wall_s": 40.0, "overrides": ts.STUDY[name][1]}
            for name in ("robust-10M-hist-edge", "lowstd")]
    kept = {**rows[0], "seed": 1, "best_model": {"mean_oracle": 1.5, "worst_oracle": 1.6, "mean_iarv": 1.0,
                                                 "end_stop_hits": 0}}
    for r in rows:
        run = tmp_path / "runs" / f"{r['name']}-seed0"
        run.mkdir(parents=True)
        (run / "best_model.zip").write_bytes(b"")
    results = tmp_path / "study.jsonl"
    results.write_text("".join(json.dumps(r) + "\n" for r in rows + [kept]))
    assert ts.main(["--rescore", "--only", "robust-10M-hist-edge", "--out", str(tmp_path), "--results", str(results),
                    "--docs", str(tmp_path)]) == 0
    robust, nominal, unrun = [json.loads(line) for line in results.read_text().splitlines()]
    assert unrun == kept          # seed 1 has no saved run: kept as recorded
    assert robust["best_model"]["mean_oracle"] == 1.1 and robust["best_model_robust"]["mean_oracle"] == 1.2
    assert "best_model" not in nominal and "final_model" not in robust
    assert calls == [("best_model.zip", None), ("best_model.zip", ts.ROBUST_CONDITION)]
    text = (tmp_path / "TRAINING_STUDY.md").read_text()
    assert "## Under sensor noise and MR lag" in text
    assert "| robust-10M-hist-edge | 0 | - | 1.200 | 1.300 | 1.000 | 2 | - | - | - | - |" in text
