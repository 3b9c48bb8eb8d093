"""The reliability judge: run one bad input, in isolation and under a time limit, and say whether it is OK.

This module (checkout only, like all of ``tests/``) owns what a case is
(:class:`Case`), its fixtures (:class:`Workspace`), the running of a case
(:func:`run_api_case`, :func:`run_cli_case`, :func:`run_cases`) and the judge.
The catalogue itself is ``tests/reliability_cases.py``; the Markdown it is
shown as is ``crashseat_env/bench/reliability_doc.py``.

The project standard being checked: bad input gets a clear error naming the
parameter and the value, raised early -- never a NumPy traceback, silent NaN,
a hang, or a half-written file.  A case is **OK** when it raises
``ValueError``, ``TypeError``, ``RuntimeError`` or ``NonFiniteStateError``
(or the package's own subclass of one, such as ``PolicyError``) (the CLI: exits 2 with a one-line message and no
traceback) whose message contains every fragment the case expects (the parameter and, where it is
printed verbatim, the value), raised from the package's own code (following
the exception's cause chain), with no NumPy ``RuntimeWarning`` on the way, no
output printed before the error (CLI) and no file or temporary file left
behind, and -- unless the case is about an unknown name -- a message that does
not report an unknown keyword, key or flag (a renamed parameter would
otherwise pass as a rejected value).  Anything else is a **PROBLEM**.

API cases are Python functions run in this process, one at a time, each
building its own objects, with a ``SIGALRM`` time limit where available; CLI
cases run as ``python -m crashseat_env ...`` (or ``python train.py ...``)
subprocesses of the working tree with a timeout.  Fixture files live in a fresh
temporary folder, ``TMP`` in the Python calls and ``$TMP`` on the command lines.
"""
from __future__ import annotations

import ast
import contextlib
import inspect
import json
import math
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import threading
import traceback
import warnings
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

import crashseat_env
from crashseat_env.bench.reliability_doc import OK, PROBLEM
from crashseat_env.physics.dynamics import NonFiniteStateError

#: The source checkout: the catalogue lives in its tests/ and runs its train.py.
ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
API_TIMEOUT_S = 30.0
CLI_TIMEOUT_S = 120.0
MESSAGE_CHARS = 160
LONG_NAME = "a" * 300          # a file name over every common file system's 255-byte limit
AREAS = ("params", "pulses", "simulator", "env", "vector env", "SB3 adapter", "evaluate", "CLI", "train.py")
CLEAR_TYPES = (ValueError, TypeError, RuntimeError, NonFiniteStateError)


# ------------------------------------------------------------------ cases ---
@dataclass(frozen=True)
class Case:
    """One bad input.  API cases give ``call`` (a function of no argument, or of ``TMP``, the fixture folder);
    CLI cases give ``argv`` (after ``python -m crashseat_env``, or starting with ``train.py``)."""

    area: str
    bad: str                      # what is wrong with the input, in words
    call: Callable | None = None  # API: the call; its return value is judged when nothing is raised
    argv: tuple = ()              # CLI: arguments ($TMP and $LONGNAME are substituted)
    expect: tuple = ()            # fragments the message must contain (case-insensitive)
    followup: Callable | None = None  # API: run on ``call``'s value if ``call`` is accepted, to show what happens
    no_output: tuple = ()         # CLI: paths that must not exist afterwards (nor their temporary files)
    readonly: str = ""            # CLI: the output written into the 0o500 folder ($TMP/readonly/...)
    unknown_name: bool = False    # the bad input is an unknown keyword, key or flag (reporting one is then right)
    needs_models: bool = False    # API: uses the SB3 model fixtures (slow to build)
    kind: str = "api"             # "api" or "cli"

    @property
    def shown(self) -> str:
        """The call (its function's body) or command line as shown in the table."""
        if self.kind == "api":
            return source_of(self.call)
        words = [_shell_word(a) for a in self.argv]
        if self.argv[:1] == ("train.py",):
            return " ".join(["python"] + words)
        return " ".join(["crashseat"] + words)

    @property
    def about_unknown_name(self) -> bool:
        return self.unknown_name or any(f.lower() in ("valid", "unrecognized") or f.lower().startswith("unknown ")
                                        for f in self.expect)

    @property
    def slow(self) -> bool:
        """Outside the inner loop: a subprocess, or the SB3 model fixtures."""
        return self.kind == "cli" or self.needs_models


def _shell_word(word: str) -> str:
    """``word`` as typed in a shell, leaving ``$TMP`` / ``$LONGNAME`` expandable."""
    if word and all(ch.isalnum() or ch in "@%+=:,./$_-" for ch in word):
        return word
    return shlex.quote(word)


def source_of(fn) -> str:
    """The body of ``fn`` as written, one statement a line; a final ``return`` shows as its expression, and a
    final ``return name`` (handing an object to a followup) is not shown."""
    if fn is None:
        return ""
    try:
        src = textwrap.dedent(inspect.getsource(fn))
        tree = ast.parse(src)
    except (OSError, TypeError, SyntaxError):        # a builtin, or a lambda inside a longer expression
        return f"{getattr(fn, '__qualname__', fn)}()"
    if getattr(fn, "__name__", "") == "<lambda>":
        node = next(n for n in ast.walk(tree) if isinstance(n, ast.Lambda))
        return _one_line(ast.get_source_segment(src, node.body))
    func = next(n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))
    body = list(func.body)
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        body = body[1:]                                     # a docstring
    if len(body) > 1 and isinstance(body[-1], ast.Return) and isinstance(body[-1].value, ast.Name):
        body = body[:-1]
    lines = []
    for stmt in body:
        if isinstance(stmt, ast.Return) and stmt.value is not None:
            lines.append(_one_line(ast.get_source_segment(src, stmt.value)))
        else:
            lines.append(_one_line(ast.get_source_segment(src, stmt)))
    return "\n".join(lines)


def _one_line(segment: str) -> str:
    """A statement written over several lines, on one."""
    segment = re.sub(r"([(\[{])\s*\n\s*", r"\1", segment)
    segment = re.sub(r"\s*\n\s*([)\]}])", r"\1", segment)
    return re.sub(r"\s*\n\s*", " ", segment)


# -------------------------------------------------------------- workspace ---
class Workspace:
    """A temporary folder with every fixture the cases use (CSV pulses, folders, model files)."""

    def __init__(self, models: bool = True):
        self.root = Path(tempfile.mkdtemp(prefix="crashseat-reliability-"))
        self.readonly = self.root / "readonly"
        self.readonly_plots = self.root / "readonly_plots"
        self._write_fixtures()
        self.models_error = None if models else "not built (Workspace(models=False))"
        if models:
            try:
                self._write_models()
            except Exception as exc:  # noqa: BLE001 - reported in the table through the model cases
                self.models_error = f"{type(exc).__name__}: {exc}"
        for folder in (self.readonly, self.readonly_plots):
            folder.mkdir()
            os.chmod(folder, 0o500)
        self.os_access_writable = os.access(self.readonly, os.W_OK)
        self.readonly_enforced = self._probe_readonly()
        self.drop_dac = () if self.readonly_enforced else self._probe_drop_dac()

    def _write_fixtures(self) -> None:
        r = self.root
        texts = {
            "unsorted.csv": "t_s,accel\n0,0\n0.02,400\n0.01,200\n0.03,0\n",
            "duplicate.csv": "t_s,accel\n0,0\n0.01,300\n0.01,350\n0.02,0\n",
            "nan_row.csv": "t_s,accel\n0,0\n0.01,nan\n0.02,0\n",
            "inf_row.csv": "t_s,accel\n0,0\n0.01,inf\n0.02,0\n",
            "empty.csv": "",
            "header_only.csv": "t_s,accel_g\n",
            "nonnumeric.csv": "t_s,accel\n0,0\n0.01,lots\n0.02,0\n",
            "one_row.csv": "t_s,accel\n0,0\n",
            "semicolons.csv": "0;0\n0.01;300\n0.02;0\n",
            "afile.txt": "a regular file\n",
            "unknown_key.toml": 'algo = "ppo"\nlerning_rate = 3\n',
            "wrong_type.toml": 'net = "big"\n',
            "bad.toml": "this is = = not toml\n",
            "bad_range.toml": "occupant_mass_kg = [20.0, 60.0]\n",
            "bad_algo_kwargs.toml": "[algo_kwargs]\ngama = 0.9\n",
            "bad_policy_kwargs.toml": "[policy_kwargs]\nlog_std = -1.0\n",
            "bad_repeat.toml": "action_repeat = 0\n",
            "bad_gamma.toml": '[algo_kwargs]\ngamma = "high"\n',
            "bad_schedule.toml": 'lr_schedule = "cosine"\n',
            "bad_history.toml": "history_lags = [0, 5]\n",
            "bad_imitation.toml": 'algo = "sac"\nimitation_scenarios = 16\n',
            "bad_teacher.toml": 'imitation_scenarios = 16\nimitation_teacher = "constant-ideal"\n',
            "bad_ride_teacher.toml": 'task = "ride-crash"\nimitation_scenarios = 16\nimitation_teacher = "mpc"\n',
            "bad_dagger.toml": 'imitation_scenarios = 16\nimitation_rounds = 3\n',
            "bad_eval_condition.toml": 'eval_condition = "noisy"\n',
            "bad_select_by.toml": 'select_by = "best"\n',
            "bad_validation.toml": 'select_by = "validation"\nvalidation_scenarios = 0\n',
        }
        for name, text in texts.items():
            (r / name).write_text(text)
        (r / "binary.csv").write_bytes(bytes(range(256)) * 4)
        (r / "folder.csv").mkdir()
        (r / "adir").mkdir()
        (r / "existing_run_parent" / "ppo-seed0").mkdir(parents=True)
        (r / "existing_run_parent" / "ppo-seed0" / "keep.txt").write_text("another run\n")
        rng = np.random.default_rng(0)
        (r / "random.zip").write_bytes(rng.integers(0, 256, 4096, dtype=np.uint8).tobytes())
        with zipfile.ZipFile(r / "notsb3.zip", "w") as zf:
            zf.writestr("readme.txt", "not a model\n")

    def _write_models(self) -> None:
        import gymnasium as gym
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecNormalize

        from crashseat_env import make_sb3_vec_env
        from crashseat_env.agents.pipeline import ObsStats

        def ppo(env):
            return PPO("MlpPolicy", env, n_steps=64, batch_size=64, device="cpu", seed=0)

        r = self.root
        ppo(gym.make("Pendulum-v1")).save(r / "pendulum.zip")
        full = make_sb3_vec_env(2, observe="full")
        ppo(full).save(r / "fullobs.zip")
        basic = ppo(make_sb3_vec_env(2))
        for name in ("badstats", "otherstats", "picklestats"):
            (r / name).mkdir()
            basic.save(r / name / "model.zip")
        # statistics are a plain JSON file beside the model (agents/pipeline.py); an old pickle is refused
        (r / "badstats" / "model.obs_stats.json").write_text('{"format": "crashseat-obs-stats/1", "mean": [1, 2')
        ObsStats.of(VecNormalize(full)).write(r / "otherstats" / "model.obs_stats.json")
        VecNormalize(full).save(r / "picklestats" / "vecnormalize.pkl")

    def _probe_readonly(self) -> bool:
        probe = self.readonly / ".probe"
        try:
            probe.write_text("x")
        except OSError:
            return True
        probe.unlink()
        return False

    def _probe_drop_dac(self) -> tuple:
        """A command prefix that runs a child as root without CAP_DAC_OVERRIDE (so mode 0o500 holds), or ()."""
        setpriv = shutil.which("setpriv")
        if not setpriv:
            return ()
        prefix = (setpriv, "--bounding-set=-dac_override,-dac_read_search")
        code = f"open({str(self.readonly / '.probe')!r}, 'w')"
        try:
            proc = subprocess.run([*prefix, sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.SubprocessError):
            return ()
        return prefix if "PermissionError" in proc.stderr else ()

    def readonly_description(self) -> str:
        """How the read-only cases were run, for the document."""
        if self.readonly_enforced:
            return ("a folder with mode 0o500 refused writes here, so the read-only cases expect the \"not "
                    "writable\" error and no file")
        if self.drop_dac:
            return (f"this run was as root, for whom a folder with mode 0o500 stays writable (`os.access(folder, "
                    f"W_OK)` is {self.os_access_writable} and writes succeed). The read-only cases are therefore "
                    "run via `setpriv --bounding-set=-dac_override,-dac_read_search` (root without its permission "
                    "override, which sees the folder as an ordinary user would) and judged on that; what plain "
                    "root gets is in each case's note")
        return (f"this run was by a user for whom a folder with mode 0o500 stays writable (`os.access(folder, "
                f"W_OK)` is {self.os_access_writable}) and setpriv was not available, so the read-only cases "
                "are not bad input here: they pass when the command exits 0 and leaves a complete file")

    def sub(self, text: str) -> str:
        return text.replace("$LONGNAME", LONG_NAME).replace("$TMP", str(self.root))

    def unsub(self, text: str) -> str:
        return text.replace(str(self.root), "$TMP").replace(LONG_NAME, "$LONGNAME")

    def close(self) -> None:
        for folder in (self.readonly, self.readonly_plots):
            with contextlib.suppress(OSError):
                os.chmod(folder, 0o700)
        shutil.rmtree(self.root, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ---------------------------------------------------------------- results ---
@dataclass
class Result:
    case: Case
    error: str            # exception type, "exit N (...)", "no error" or "timeout"
    message: str          # first line of the message (or the last stderr line), $TMP substituted
    problems: list = field(default_factory=list)
    note: str = ""        # extra facts (e.g. what a root user sees for a read-only folder)

    @property
    def verdict(self) -> str:
        return PROBLEM if self.problems else OK


class _CaseTimeout(BaseException):
    pass


@contextlib.contextmanager
def _time_limit(seconds: float):
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    def on_alarm(signum, frame):
        raise _CaseTimeout()

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _call(fn, ws: Workspace):
    """``fn()``, or ``fn(TMP)`` for a case that uses the fixture folder."""
    try:
        wants_tmp = "TMP" in inspect.signature(fn).parameters
    except (TypeError, ValueError):                  # a builtin without a signature
        wants_tmp = False
    return fn(ws.root) if wants_tmp else fn()


def _project_dirs() -> list[Path]:
    dirs = [Path(crashseat_env.__file__).resolve().parent]
    for name in ("crashseat_env.baselines", "crashseat_env.agents"):
        mod = sys.modules.get(name)
        if mod is not None and getattr(mod, "__file__", None):
            dirs.append(Path(mod.__file__).resolve().parent)
    return dirs


def _origin(filename: str) -> str | None:
    """None for the package's own code (or the case's own call, in tests/); else where the frame lives."""
    p = Path(filename)
    try:
        p = p.resolve()
    except OSError:
        pass
    if p.parent == TESTS or any(d == p.parent or d in p.parents for d in _project_dirs()):
        return None
    parts = p.parts
    for marker in ("site-packages", "dist-packages"):
        if marker in parts:
            i = parts.index(marker)
            return parts[i + 1] if i + 1 < len(parts) else marker
    return "the Python standard library" if filename.startswith("<frozen") or str(sys.base_prefix) in str(p) \
        else filename


def _root_exception(exc: BaseException) -> BaseException:
    """The original exception behind re-raises with ``from`` (e.g. gymnasium wrapping a TypeError)."""
    seen = set()
    while exc.__cause__ is not None and id(exc) not in seen:
        seen.add(id(exc))
        exc = exc.__cause__
    return exc


def _first_line(text: str) -> str:
    line = next((ln.strip() for ln in str(text).splitlines() if ln.strip()), "")
    return line if len(line) <= MESSAGE_CHARS else line[: MESSAGE_CHARS - 3] + "..."


def _missing_fragments(case: Case, text: str) -> list[str]:
    low = text.lower()
    return [f for f in case.expect if f.lower() not in low]


def _nonfinite(value, depth: int = 0) -> bool:
    if depth > 4:
        return False
    if isinstance(value, (float, np.floating)):
        return not math.isfinite(float(value))
    if isinstance(value, np.ndarray) and value.dtype.kind in "fc":
        return not bool(np.all(np.isfinite(value)))
    if isinstance(value, dict):
        return any(_nonfinite(v, depth + 1) for v in value.values())
    if isinstance(value, (list, tuple)):
        return any(_nonfinite(v, depth + 1) for v in value[:64])
    return False


#: Messages of NumPy / Python internals that say nothing about which parameter was wrong.
_INTERNAL_PHRASES = ("could not be broadcast", "cannot reshape", "index out of range", "could not convert string",
                     "is not iterable", "string indices must be", "can only concatenate", "codec can't decode",
                     "invalid literal for", "unsupported operand", "object is not subscriptable")

#: A message reporting an unknown name: right when that is the bad input, else the sign of a renamed parameter,
#: key or flag (the case would otherwise pass on the rejection of the old name).
_UNKNOWN_NAME = re.compile(r"unknown [\w ()]*\[|unrecognized arguments|unexpected keyword argument|"
                           r"required positional argument|positional arguments? but")


def _name_problems(case: Case, text: str) -> list[str]:
    problems = []
    internal = [ph for ph in _INTERNAL_PHRASES if ph in text]
    if internal:
        problems.append(f"a NumPy/Python-internal message ({internal[0]!r})")
    if not case.about_unknown_name:
        m = _UNKNOWN_NAME.search(text)
        if m:
            problems.append(f"the message reports an unknown name ({m.group(0)!r}): a renamed parameter or flag?")
    return problems


def _type_name(exc: BaseException) -> str:
    t = type(exc)
    if t.__module__ in ("builtins",) or t.__module__.startswith("crashseat_env"):
        return t.__name__
    return f"{t.__module__}.{t.__qualname__}"


def is_clear_type(exc: BaseException) -> bool:
    """One of :data:`CLEAR_TYPES`, or the package's own subclass of one (``PolicyError``, ``BoundViolation``);
    a third-party subclass (NumPy's, say) is not."""
    t = type(exc)
    return t in CLEAR_TYPES or (isinstance(exc, CLEAR_TYPES) and t.__module__.startswith("crashseat_env"))


def judge_exception(case: Case, exc: BaseException, ws: Workspace) -> Result:
    problems = []
    if not is_clear_type(exc):
        problems.append(f"{_type_name(exc)} is not a clear input error")
    root = _root_exception(exc)
    frames = traceback.extract_tb(root.__traceback__)
    if frames:
        where = _origin(frames[-1].filename)
        if where is not None:
            problems.append(f"raised inside {where} ({Path(frames[-1].filename).name}:{frames[-1].lineno})")
    missing = _missing_fragments(case, str(exc))
    if missing:
        problems.append("message does not name " + ", ".join(repr(m) for m in missing))
    problems += _name_problems(case, str(exc))
    return Result(case, _type_name(exc), _first_line(ws.unsub(str(exc))), problems)


def run_api_case(case: Case, ws: Workspace) -> Result:
    """Call the case in this process (under the time limit, warnings recorded) and judge what happened."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with _time_limit(API_TIMEOUT_S):
                value = _call(case.call, ws)
        except _CaseTimeout:
            return Result(case, "timeout", "", [f"hang: no result after {API_TIMEOUT_S:g} s"])
        except Exception as exc:  # noqa: BLE001 - judging every exception is the point
            result = judge_exception(case, exc, ws)
        else:
            what = "silent NaN/inf in the result" if _nonfinite(value) else \
                f"accepted (returned {type(value).__name__})"
            result = Result(case, "no error", "", [("not raised early: " if case.followup else "no error: ") + what])
            if case.followup:
                shown = source_of(case.followup).replace("\n", "; ")
                try:
                    with _time_limit(API_TIMEOUT_S):
                        later = case.followup(value)
                except _CaseTimeout:
                    result.note = f"then `{shown}` hung"
                except Exception as exc:  # noqa: BLE001
                    result.note = (f"then `{shown}` raised {type(exc).__name__}: "
                                   f"{_first_line(ws.unsub(str(exc)))}")
                else:
                    result.note = (f"then `{shown}` ran without error"
                                   + (" and returned NaN/inf" if _nonfinite(later) else "")
                                   + (f" and returned {later!r}" if isinstance(later, (bool, int, float))
                                      and not _nonfinite(later) else ""))
    numpy_warnings = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    if numpy_warnings:
        w = numpy_warnings[0]
        result.problems.append(f"{w.category.__name__} on the way: {_first_line(w.message)}")
    return result


def _cli_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env["MPLBACKEND"] = "Agg"
    env["PYTHONWARNINGS"] = "default"
    return env


def _is_dir(path: Path) -> bool:
    try:
        return path.is_dir()
    except OSError:          # e.g. a name too long to stat
        return False


def _leftovers(path: Path) -> list[str]:
    """``path`` itself and any temporary file the atomic writers would have made for it."""
    out = []
    try:
        if path.exists() and not path.is_dir():
            out.append(path.name)
    except OSError:          # e.g. a name too long to stat: then nothing of that name can exist
        pass
    folder = path.parent
    if folder.is_dir():
        prefixes = (f".{path.name}."[:200], f".{path.stem}."[:200])
        out += [p.name for p in folder.iterdir() if p.name.startswith(prefixes)]
    return out


def _complete(path: Path) -> str | None:
    """None if ``path`` is a complete output file (or folder of plots); else what is wrong."""
    if path.is_dir():
        pngs = sorted(path.glob("*.png"))
        if not pngs:
            return "no plot written"
        bad = [p.name for p in pngs if p.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n"]
        tmp = [p.name for p in path.iterdir() if p.name.startswith(".")]
        return f"incomplete plots {bad + tmp}" if bad or tmp else None
    if not path.is_file():
        return "no file written"
    data = path.read_bytes()
    if path.suffix == ".json":
        try:
            json.loads(data)
        except ValueError:
            return "the JSON file does not parse"
    elif path.suffix == ".png" and data[:8] != b"\x89PNG\r\n\x1a\n":
        return "the PNG file is not a complete PNG"
    elif path.suffix == ".csv" and len(data.decode(errors="replace").splitlines()) < 2:
        return "the CSV file has no rows"
    return None


def _invoke(case: Case, ws: Workspace, prefix=()):
    """Run the case's command line; None if it ran past the timeout (the child is killed)."""
    argv = [ws.sub(a) for a in case.argv]
    entry = [str(ROOT / "train.py"), *argv[1:]] if argv[:1] == ["train.py"] else ["-m", "crashseat_env", *argv]
    try:
        return subprocess.run([*prefix, sys.executable, *entry], cwd=ROOT, env=_cli_env(),
                              capture_output=True, text=True, timeout=CLI_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return None


def judge_cli(case: Case, ws: Workspace, proc) -> Result:
    if proc is None:
        return Result(case, "timeout", "", [f"hang: no exit after {CLI_TIMEOUT_S:g} s"])
    err_lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    last = _first_line(ws.unsub(err_lines[-1])) if err_lines else ""
    tb = "Traceback (most recent call last)" in proc.stderr
    etype = (err_lines[-1].split(":", 1)[0].strip() if err_lines else "?") if tb else ""
    error = f"exit {proc.returncode}" + (f" ({etype})" if tb else "")
    problems = []
    if proc.returncode == 0:
        problems.append("no error: exit 0")
    elif tb:
        problems.append(f"traceback ({etype})")
    elif proc.returncode != 2:
        problems.append(f"exit code {proc.returncode}, not 2")
    if proc.returncode != 0:
        missing = _missing_fragments(case, ws.unsub(err_lines[-1]) if err_lines else "")
        if missing:
            problems.append("message does not name " + ", ".join(repr(m) for m in missing))
        problems += _name_problems(case, err_lines[-1] if err_lines else "")
        if proc.stdout.strip():
            n = len(proc.stdout.strip().splitlines())
            problems.append(f"not raised early: {n} line(s) of results printed before the error")
    if "RuntimeWarning" in proc.stderr:
        problems.append("a RuntimeWarning was printed")
    for spec in list(case.no_output) + ([case.readonly] if case.readonly else []):
        target = Path(ws.sub(spec))
        left = _leftovers(target)
        if _is_dir(target):
            left += [p.name for p in target.iterdir()]
        if left:
            problems.append(f"left {', '.join(ws.unsub(x) for x in left)} behind")
    return Result(case, error, last, problems)


def _root_run_note(case: Case, ws: Workspace, proc) -> str:
    """What the same command does for root with all capabilities (the folder's mode does not stop root)."""
    target = Path(ws.sub(case.readonly))
    if proc is None:
        return "as plain root: it hung"
    if proc.returncode == 0:
        bad = _complete(target)
        return (f"as plain root (os.access(W_OK) is {ws.os_access_writable}) it exits 0 and writes "
                + (bad if bad else ("a complete file" if target.is_file() else "complete plots")))
    err = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    return f"as plain root: exit {proc.returncode}: {_first_line(ws.unsub(err[-1])) if err else ''}"


def run_cli_case(case: Case, ws: Workspace) -> Result:
    """Run the case's command line as a subprocess (under the timeout) and judge its exit, output and files."""
    if not (case.readonly and not ws.readonly_enforced):
        return judge_cli(case, ws, _invoke(case, ws))
    if ws.drop_dac:
        # root: judge what a user who cannot write the folder sees (root without CAP_DAC_OVERRIDE), then
        # record what root itself gets
        result = judge_cli(case, ws, _invoke(case, ws, ws.drop_dac))
        result.note = ("run via `setpriv --bounding-set=-dac_override,-dac_read_search`, i.e. without root's "
                       "permission override; " + _root_run_note(case, ws, _invoke(case, ws)))
        return result
    proc = _invoke(case, ws)
    if proc is not None and proc.returncode == 0:
        # the folder is writable for us after all, so this is not bad input here: the file must be complete
        target = Path(ws.sub(case.readonly))
        bad = _complete(target)
        return Result(case, "exit 0 (root)", "written: " + ws.unsub(str(target)), [bad] if bad else [],
                      note=_root_run_note(case, ws, proc) + "; no unprivileged run was possible (no setpriv)")
    return judge_cli(case, ws, proc)


def run_case(case: Case, ws: Workspace) -> Result:
    """Run and judge one case; a failure of the harness itself is reported as a PROBLEM, not raised."""
    try:
        result = run_cli_case(case, ws) if case.kind == "cli" else run_api_case(case, ws)
    except Exception as exc:  # noqa: BLE001
        return Result(case, "harness error", _first_line(ws.unsub(str(exc))),
                      [f"the reliability harness failed: {type(exc).__name__}"])
    if case.needs_models and ws.models_error:
        result.note = (result.note + "; " if result.note else "") + f"fixture models not built: {ws.models_error}"
    return result


def run_cases(selected, ws: Workspace, jobs: int = 1) -> list[Result]:
    """Run ``selected`` cases: the CLI subprocesses on ``jobs`` threads while the API cases run one at a time in
    this (main) thread, where the time limit works.  Results come back in the order given."""
    selected = list(selected)
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {id(c): pool.submit(run_case, c, ws) for c in selected if c.kind == "cli"}
        api = {id(c): run_case(c, ws) for c in selected if c.kind == "api"}
        return [api[id(c)] if c.kind == "api" else futures[id(c)].result() for c in selected]
