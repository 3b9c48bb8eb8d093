"""Start-up time of the ``crashseat`` command (``python -m crashseat_env.bench.startup``).

This module owns the start-up benchmark and its section of docs/BENCHMARKS.md.  Each command runs as a fresh
process: ``python -c "import numpy"`` (the yardstick: no command can start faster than the NumPy it uses),
``import crashseat_env``, ``crashseat --help``, three subcommands' ``--help`` and an argument error.  The
commands run in rounds, each round every command once (so that the machine's load falls on all of them alike),
after one discarded warm-up round (which also writes the bytecode caches); the figure is each command's median
wall time and its ratio to the NumPy median of the same run.  Target: every command at most
:data:`TARGET_RATIO` times ``import numpy``.

``--before DIR`` also times the same commands on the code of another checkout (``DIR`` first on
``PYTHONPATH``, e.g. ``git archive COMMIT | tar -x -C DIR``), in the same rounds, for a before / after table.
``crashseat bench`` runs it too (``--only startup`` alone), without ``--before``.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

#: Every command's median at most this many times the median of ``python -c "import numpy"``.
TARGET_RATIO = 3.0
SECTION = "startup"
DEFAULT_RUNS = 11

#: (label, arguments after the interpreter or the ``crashseat`` entry point, expected exit code, is a CLI run).
COMMANDS = (
    ('python -c "import numpy"', ["-c", "import numpy"], 0, False),
    ('python -c "import crashseat_env"', ["-c", "import crashseat_env"], 0, False),
    ("crashseat --help", ["--help"], 0, True),
    ("crashseat simulate --help", ["simulate", "--help"], 0, True),
    ("crashseat evaluate --help", ["evaluate", "--help"], 0, True),
    ("crashseat score --help", ["score", "--help"], 0, True),
    ("crashseat simulate --absorber bogus (argument error)", ["simulate", "--absorber", "bogus"], 2, True),
)

#: The ``crashseat`` console script's own code (pyproject's ``crashseat = "crashseat_env.cli:main"``).
ENTRY_POINT = "import sys; from crashseat_env.cli import main; sys.exit(main())"


def _env(source: Path | None) -> dict:
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(source)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _argv(args: list[str], cli: bool) -> list[str]:
    return [sys.executable, "-c", ENTRY_POINT, *args] if cli else [sys.executable, *args]


def _check_source(source: Path | None, env: dict, cwd: str) -> str:
    """The folder ``crashseat_env`` is imported from under ``env`` (the --before checkout must really be used)."""
    out = subprocess.run([sys.executable, "-c", "import crashseat_env; print(crashseat_env.__file__)"], env=env,
                         capture_output=True, text=True, cwd=cwd)
    if out.returncode != 0:
        raise ValueError(f"cannot import crashseat_env{f' from {str(source)!r}' if source else ''}: "
                         f"{out.stderr.strip().splitlines()[-1] if out.stderr.strip() else out.returncode}")
    where = Path(out.stdout.strip()).resolve().parent.parent
    if source is not None and where != source.resolve():
        raise ValueError(f"--before {str(source)!r}: crashseat_env was imported from {str(where)!r} instead")
    return str(where)


def _time_once(argv: list[str], env: dict, expect_rc: int, label: str, cwd: str) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, cwd=cwd)
    wall = time.perf_counter() - t0
    if proc.returncode != expect_rc:
        tail = proc.stderr.decode(errors="replace").strip().splitlines()[-1:] or [""]
        raise RuntimeError(f"{label}: exit code {proc.returncode}, expected {expect_rc}: {tail[0]}")
    return wall


def measure(runs: int = DEFAULT_RUNS, before: Path | None = None) -> dict:
    """Median wall time (s) of every command, for this code and (``before``) another checkout's, in one run."""
    if not isinstance(runs, int) or not 3 <= runs <= 1000:
        raise ValueError(f"--runs must be an integer from 3 to 1000, got {runs!r}")
    import tempfile

    sources = {"after": None} if before is None else {"before": Path(before).resolve(), "after": None}
    envs = {k: _env(s) for k, s in sources.items()}
    # an empty working folder: ``python -c`` puts it first on sys.path, ahead of PYTHONPATH
    cwd = tempfile.mkdtemp(prefix="crashseat-startup-")
    try:
        return _measure(runs, sources, envs, cwd)
    finally:
        os.rmdir(cwd)


def _measure(runs: int, sources: dict, envs: dict, cwd: str) -> dict:
    where = {k: _check_source(s, envs[k], cwd) for k, s in sources.items()}
    jobs = [(k, label, _argv(args, cli), rc) for label, args, rc, cli in COMMANDS for k in sources
            if not (k == "before" and not cli and label.endswith('"import numpy"'))]
    times = {(k, label): [] for k, label, _, _ in jobs}
    for round_ in range(runs + 1):                 # round 0: warm-up (bytecode caches), discarded
        for k, label, argv, rc in jobs:
            t = _time_once(argv, envs[k], rc, label, cwd)
            if round_:
                times[(k, label)].append(t)
    numpy_label = COMMANDS[0][0]
    base = statistics.median(times[("after", numpy_label)])
    rows = []
    for label, *_ in COMMANDS:
        row = {"command": label}
        for k in sources:
            if (k, label) in times:
                med = statistics.median(times[(k, label)])
                row[f"{k}_s"], row[f"{k}_ratio"] = med, med / base
        rows.append(row)
    return {"rows": rows, "runs": runs, "numpy_s": base, "sources": where, "target_ratio": TARGET_RATIO,
            "met": all(r["after_ratio"] <= TARGET_RATIO for r in rows),
            "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
            "cpus": os.cpu_count()}


def render_section(r: dict, command: str, before_label: str | None = None) -> str:
    has_before = any("before_s" in row for row in r["rows"])
    head = "| command | " + (f"before: median (s) | before / numpy | " if has_before else "") + \
        "median (s) | / numpy |"
    lines = ["## Start-up of the command line", "",
             f"Produced by `{command}` on {_dt.datetime.now(_dt.timezone.utc).isoformat(timespec='seconds')} "
             f"({platform.platform()}, Python {platform.python_version()}, {r['cpus']} CPU(s) visible"
             + (f", load average {r['load_average'][0]:.2f}" if r["load_average"] else "") + "). "
             f"Each command is a fresh process, median of {r['runs']} rounds that run every command once "
             "(after a discarded warm-up round); the machine is shared, so compare the ratios to "
             '`python -c "import numpy"` of the same run.'
             + (f" *Before*: the code of {before_label}, timed in the same rounds." if has_before else ""), "",
             head, "|---|" + ("---:|---:|" if has_before else "") + "---:|---:|"]
    for row in r["rows"]:
        cells = [row["command"]]
        if has_before:
            cells += [f"{row['before_s']:.3f}", f"{row['before_ratio']:.1f}x"] if "before_s" in row else ["", ""]
        cells += [f"{row['after_s']:.3f}", f"{row['after_ratio']:.1f}x"]
        lines.append("| " + " | ".join(cells) + " |")
    worst = max(r["rows"][1:], key=lambda row: row["after_ratio"])
    lines += ["", f"Target: every command at most {r['target_ratio']:g}x `import numpy`: "
              f"**{'met' if r['met'] else 'MISSED'}** (slowest: {worst['command']}, {worst['after_ratio']:.1f}x)."
              " `import crashseat_env`, `--help` and an argument error load none of torch, Stable-Baselines3,"
              " matplotlib, Ray or SciPy; the commands import them in the code that uses them"
              " (tests/test_startup.py checks this in fresh interpreters).", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.bench.startup",
                                 description="Start-up time of the crashseat command against "
                                             "python -c 'import numpy'.")
    ap.add_argument("--runs", type=int, default=DEFAULT_RUNS, help=f"timed rounds (default {DEFAULT_RUNS})")
    ap.add_argument("--before", metavar="DIR", help="also time the code of this checkout of another commit")
    ap.add_argument("--before-label", metavar="TEXT", help="how the section names the --before code "
                                                           "(default: the folder)")
    ap.add_argument("--quick", action="store_true", help="3 rounds (a smoke run: writes no document unless "
                                                          "--docs is given)")
    ap.add_argument("--docs", help="docs folder whose BENCHMARKS.md gets this section (default: the checkout's "
                                   "docs/ for a full run from a source checkout; otherwise nothing is written)")
    ap.add_argument("--json", help="write the figures as JSON")
    args = ap.parse_args(argv)
    from crashseat_env.common.io import atomic_write_text, check_output_path, docs_folder

    try:
        if args.quick and args.runs != DEFAULT_RUNS:
            raise ValueError("--quick fixes the rounds to 3; drop --runs")
        if args.json:
            check_output_path(args.json)
        docs = docs_folder(args.docs, quick=args.quick)
        if args.before is not None and not Path(args.before, "crashseat_env", "__init__.py").is_file():
            raise ValueError(f"--before {args.before!r} is not a checkout of crashseat-env (no crashseat_env/)")
        r = measure(3 if args.quick else args.runs, Path(args.before) if args.before else None)
    except (ValueError, RuntimeError) as exc:
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return 2
    text = render_section(r, shlex.join(["python", "-m", "crashseat_env.bench.startup", *argv]),
                          args.before_label or (f"`{args.before}`" if args.before else None))
    print(text)
    if args.json:
        import json

        atomic_write_text(args.json, json.dumps(r, indent=2) + "\n")
    if docs is not None:
        from crashseat_env.common.io import write_section

        write_section(docs / "BENCHMARKS.md", SECTION, text, title="# Benchmarks")
        print(f"wrote {docs / 'BENCHMARKS.md'}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
