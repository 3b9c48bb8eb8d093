"""Reliability: every bad input of ``crashseat_env.reliability`` gets a clear, early error.

The catalogue (``reliability.cases()``) is the one ``docs/RELIABILITY.md`` is generated from; every case
is run here (API in-process, CLI as subprocesses) and must be judged OK, so a PROBLEM in the table is a
failing test.  The judge itself is tested on inputs that must be flagged (NumPy-internal errors, silent
NaN, hangs, deferred errors, exit 0, leftover files), so the suite cannot pass by judging everything OK.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from crashseat_env import reliability as rel

#: Minutes of subprocesses, oracle solves or training: outside the inner loop (`pytest -m "not slow"`).
pytestmark = pytest.mark.slow

CASES = rel.cases()
IDS = [f"{i:03d}-{c.area.replace(' ', '-')}" for i, c in enumerate(CASES, 1)]
DOC = Path(__file__).resolve().parents[1] / "docs" / "RELIABILITY.md"


@pytest.fixture(scope="module")
def ws():
    with rel.Workspace(models=True) as workspace:
        yield workspace


@pytest.fixture(scope="module")
def results(ws):
    return dict(zip(IDS, rel.run_cases(CASES, jobs=2, ws=ws)))


@pytest.mark.parametrize("case_id", IDS)
def test_bad_input_gets_a_clear_early_error(results, case_id):
    r = results[case_id]
    assert r.verdict == rel.OK, (f"[{r.case.area}] {r.case.shown!r} ({r.case.bad}) -> {r.error}: {r.message!r}; "
                                 f"{'; '.join(r.problems)}{' (' + r.note + ')' if r.note else ''}")


def test_catalogue_covers_every_area_and_names_what_it_expects():
    assert {c.area for c in CASES} == set(rel.AREAS)
    assert all(c.expect for c in CASES), [c.shown for c in CASES if not c.expect]
    shown = [c.shown for c in CASES]
    assert len(set(shown)) == len(shown), "duplicate cases"
    assert sum(c.kind == "cli" for c in CASES) >= 40 and sum(c.kind == "api" for c in CASES) >= 150


# ------------------------------------------------------------ the judge itself
def _api(call, *expect, followup=""):
    return rel.Case(area="params", bad="test", call=call, expect=expect or ("x",), followup=followup)


@pytest.mark.parametrize("call, expect, problem", [
    ("np.zeros(3).reshape(2, 2)", ("shape",), "internal"),              # NumPy's own message
    ("np.linalg.inv(np.zeros((2, 2)))", ("matrix",), "raised inside numpy"),
    ("[1, 2][5]", ("index",), "IndexError"),
    ("{}['occupant']", ("occupant",), "KeyError"),
    ("np.sqrt(np.array([-1.0]))", ("x",), "silent NaN"),
    ("make_params(occupant='7F')", ("banana",), "does not name 'banana'"),
])
def test_judge_flags_unclear_errors_and_silent_results(ws, call, expect, problem):
    r = rel.run_api_case(_api(call, *expect), ws)
    assert r.verdict == rel.PROBLEM
    assert problem in "; ".join(r.problems)


def test_judge_accepts_a_clear_error_and_follows_wrapped_causes(ws):
    assert rel.run_api_case(_api("make_params(occupant='7F')", "occupant", "7F"), ws).verdict == rel.OK
    # gymnasium re-raises our TypeError from its own code; the cause chain leads back to the package
    r = rel.run_api_case(_api("gym.make('CrashSeat-v1', foo=1)", "foo"), ws)
    assert r.verdict == rel.OK, r.problems


def test_judge_flags_deferred_errors_and_hangs(ws, monkeypatch):
    r = rel.run_api_case(_api("dict()", followup="raise ValueError('x only later')"), ws)
    assert r.verdict == rel.PROBLEM and "not raised early" in r.problems[0] and "only later" in r.note
    monkeypatch.setattr(rel, "API_TIMEOUT_S", 0.5)
    r = rel.run_api_case(_api("while True: pass"), ws)
    assert r.verdict == rel.PROBLEM and "hang" in r.problems[0]


def test_judge_flags_a_command_that_succeeds_and_leaves_its_file(ws):
    case = rel.Case(area="CLI", bad="test", kind="cli", argv=("simulate", "--horizon", "0.01", "--json",
                                                               "$TMP/judge.json"),
                    expect=("x",), no_output=("$TMP/judge.json",))
    r = rel.run_cli_case(case, ws)
    assert r.verdict == rel.PROBLEM
    assert "no error: exit 0" in r.problems and any("judge.json" in p for p in r.problems)


# ------------------------------------------------------------ the document
def test_render_markdown_counts_and_escapes(ws):
    picked = [_api("make_params(occupant='7F')", "7F"), _api("np.zeros(3).reshape(2, 2)", "shape"),
              _api("raise ValueError('a | b')", "a | b")]
    res = [rel.run_api_case(c, ws) for c in picked]
    text = rel.render_markdown(res, readonly="test")
    assert "**Cases: 3; OK: 2; PROBLEM: 1**" in text
    assert "## Problems" in text and "a \\| b" in text
    table = [ln for ln in text.splitlines() if ln.startswith("| ") and not ln.startswith("| #")]
    assert len(table) == 3


def test_main_refuses_a_missing_output_folder_before_running(tmp_path, capsys):
    target = tmp_path / "missing" / "RELIABILITY.md"
    assert rel.main(["--out", str(target)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not target.exists()


def test_main_writes_the_document(tmp_path, monkeypatch):
    monkeypatch.setattr(rel, "cases", lambda: CASES[:3] + [c for c in CASES if c.argv == ("fly",)])
    out = tmp_path / "R.md"
    assert rel.main(["--out", str(out), "--jobs", "1"]) == 0
    text = out.read_text()
    assert "python -m crashseat_env.reliability" in text and "**Cases: 4;" in text
    assert [p.name for p in tmp_path.iterdir()] == ["R.md"]        # no temporary file left


def test_committed_document_lists_every_case():
    text = DOC.read_text()
    assert f"**Cases: {len(CASES)};" in text, "docs/RELIABILITY.md is stale: rerun python -m crashseat_env.reliability"
    for c in CASES:
        assert rel._code(c.shown) in text, f"docs/RELIABILITY.md lacks {c.shown!r}: regenerate it"


def test_committed_document_verdicts_match_this_run(results):
    rows = {}
    for line in DOC.read_text().splitlines():
        if line.startswith("| ") and not line.startswith("| # "):
            cells = line.split(" | ")
            if cells[0][2:].isdigit():
                rows[int(cells[0][2:])] = cells[-1]
    stale = []
    for i, (case_id, r) in enumerate(results.items(), 1):
        if r.case.readonly:       # how these run depends on the user and on setpriv (see the document)
            continue
        in_doc = rows.get(i, "")
        if in_doc.startswith(rel.OK) != (r.verdict == rel.OK):
            stale.append(f"#{i} {r.case.shown!r}: doc {in_doc[:20]!r}, now {r.verdict}")
    assert not stale, "docs/RELIABILITY.md is stale (rerun python -m crashseat_env.reliability): " + "; ".join(stale)
