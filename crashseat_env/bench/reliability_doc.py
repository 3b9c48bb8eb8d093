"""The bad-input section of docs/RELIABILITY.md, beside the soak section that :mod:`.soak` writes.

This module owns the Markdown of the reliability catalogue: the counts, the
standard a case is judged by, the list of problems and the table of every
case (:func:`render_markdown`), and its atomic write into the ``bad-inputs``
section of RELIABILITY.md (:func:`write`), leaving the ``soak`` section as it
is.  It runs nothing: the catalogue of bad inputs and the judge that runs
them live in the checkout's ``tests/`` (``tests/reliability_cases.py`` and
``tests/reliability_harness.py``), which call it with their results.

A result is any object with ``case`` (``area``, ``shown``, ``bad``),
``error``, ``message``, ``problems`` (a list of strings, empty when OK),
``note`` and ``verdict`` (:data:`OK` or :data:`PROBLEM`).
"""
from __future__ import annotations

import datetime
import platform
import subprocess
from pathlib import Path

import numpy as np

OK, PROBLEM = "OK", "PROBLEM"
SECTION = "bad-inputs"
#: The regeneration command (checkout only: ``tests/`` is not installed).
COMMAND = "python -m tests.reliability_cases"


def cell(text) -> str:
    """``text`` as one Markdown table cell."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ").replace("*", "\\*") \
        .replace("<", "&lt;").replace(">", "&gt;")


def code(text) -> str:
    """``text`` as inline code on one line (statements joined by ``; ``)."""
    text = str(text).replace("\n", "; ").replace("|", "\\|")
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def _git_commit(root) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def render_markdown(results, command: str = COMMAND, readonly: str = "", root=None) -> str:
    """The section's Markdown for ``results`` (in table order); ``root`` is the checkout whose commit is named."""
    results = list(results)
    n_ok = sum(r.verdict == OK for r in results)
    n_bad = len(results) - n_ok
    now = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()
    lines = [
        "# Reliability: every bad input tried, and the error it gets",
        "",
        "Written by `tests/reliability_cases.py` (the catalogue of bad inputs and its judge, "
        "`tests/reliability_harness.py`) through `crashseat_env/bench/reliability_doc.py`; do not edit by hand. "
        "Rerun from a source checkout (the command needs the checkout's `tests/`, which is not installed):",
        "",
        "```",
        command,
        "```",
        "",
        f"* Date: {now}",
        f"* Code: commit {_git_commit(root)}; Python {platform.python_version()}, NumPy {np.__version__}",
        f"* **Cases: {len(results)}; OK: {n_ok}; PROBLEM: {n_bad}**",
    ]
    by_area = {}
    for r in results:
        d = by_area.setdefault(r.case.area, [0, 0])
        d[0 if r.verdict == OK else 1] += 1
    lines.append("* By area: " + "; ".join(f"{a} {ok + bad} ({bad} PROBLEM)" for a, (ok, bad) in by_area.items()))
    if readonly:
        lines.append(f"* Read-only folders: {readonly}.")
    lines += [
        "",
        "The standard: bad input gets a clear error naming the parameter and the value, raised early -- never a "
        "NumPy traceback, silent NaN, a hang, or a half-written file. A case is **OK** when it raises "
        "`ValueError`, `TypeError`, `RuntimeError` or `NonFiniteStateError` from the package's own code, with "
        "a message containing the case's expected fragments (the parameter, and the value where it is printed "
        "verbatim), with no NumPy `RuntimeWarning` on the way, and without reporting an unknown keyword, key or "
        "flag unless that is the bad input (so a renamed parameter cannot pass as a rejected value); a command "
        "must exit 2 with a one-line message, no traceback, nothing printed before the error and no output or "
        "temporary file left behind. Anything else is a **PROBLEM**: another exception type, an error raised "
        "inside NumPy/SciPy/the standard library, a message that does not say which parameter, an input that is "
        "accepted (silently, with NaN, or only to fail later), a hang (API cases: 30 s, commands: 120 s), a "
        "partial file.",
        "",
        "Each Python call is a function of `tests/reliability_cases.py` (the table shows its body), importing the "
        "package's names as any user would: `make_params`, `dyn` (`crashseat_env.physics.dynamics`), the pulse makers, "
        "the env classes, `make_sb3_vec_env`, `ev` (`crashseat_env.evaluation.evaluate`), "
        "`crashseat_env.baselines.get_policy` and `crashseat_env.agents.load_sb3_policy`, so a rename in the "
        "package fails the catalogue loudly. Calls run in-process, one at a time; `TMP` / `$TMP` is a fresh "
        "temporary folder of fixtures (CSV pulses, a folder with mode 0o500, corrupt and mismatched PPO models "
        "saved by SB3); commands are `python -m crashseat_env ...` (shown as `crashseat ...`) and "
        "`python train.py ...` subprocesses of the working tree.",
        "",
    ]
    problems = [(i, r) for i, r in enumerate(results, 1) if r.verdict != OK]
    if problems:
        lines += ["## Problems", ""]
        for idx, r in problems:
            detail = "; ".join(r.problems) + (f" ({r.note})" if r.note else "")
            got = "" if r.error == "no error" else \
                f"{cell(r.error)}{(' ' + code(r.message)) if r.message else ''}; "
            lines.append(f"* #{idx} {r.case.area}: {code(r.case.shown)} -- {cell(r.case.bad)}: {got}{cell(detail)}")
        lines.append("")
    lines += ["## All cases", "", "| # | Area | Call or command | Bad input | Error | Message | Verdict |",
              "|---|---|---|---|---|---|---|"]
    for i, r in enumerate(results, 1):
        verdict = OK if r.verdict == OK else "**PROBLEM**: " + cell("; ".join(r.problems))
        if r.note:
            verdict += " (" + cell(r.note) + ")"
        lines.append(f"| {i} | {r.case.area} | {code(r.case.shown)} | {cell(r.case.bad)} | {cell(r.error)} | "
                     f"{cell(r.message)} | {verdict} |")
    return "\n".join(lines) + "\n"


def write(docs, text: str) -> Path:
    """Write ``text`` into the bad-input section of ``docs``/RELIABILITY.md, atomically, keeping the soak
    section; returns the file's path."""
    from crashseat_env.common.io import check_output_folder, write_section

    out = check_output_folder(docs, "--docs") / "RELIABILITY.md"
    write_section(out, SECTION, text, title="# Reliability")
    return out
