"""The house's rules: one installed name, file helpers below the writers, commands that write only what
they are asked to, the policy registry's names."""
import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

import crashseat_env
from crashseat_env.common import io
from crashseat_env.agents.registry import is_path_spec, resolve_policy
from crashseat_env.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_baselines_and_agents_are_subpackages_of_the_one_name():
    import crashseat_env.agents as agents
    import crashseat_env.baselines as baselines

    assert baselines.__name__ == "crashseat_env.baselines" and agents.__name__ == "crashseat_env.agents"
    assert "baselines" not in sys.modules and "agents" not in sys.modules


def test_pyproject_installs_one_top_level_name():
    text = (ROOT / "pyproject.toml").read_text()
    listed = text.split("packages = [", 1)[1].split("]", 1)[0]
    packages = {name.strip().strip('"') for name in listed.split(",")}
    folders = {"crashseat_env." + p.parent.relative_to(ROOT / "crashseat_env").as_posix().replace("/", ".")
               for p in (ROOT / "crashseat_env").rglob("__init__.py") if p.parent != ROOT / "crashseat_env"}
    assert packages == {"crashseat_env", "crashseat_env.baselines", "crashseat_env.agents"} | folders
    assert '"crashseat_env.baselines" = "baselines"' in text and '"crashseat_env.agents" = "agents"' in text


def _imports(path: Path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            yield ("." * node.level) + node.module
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


@pytest.mark.parametrize("path", sorted(p for p in (ROOT / "crashseat_env").rglob("*.py")) +
                         sorted((ROOT / "baselines").glob("*.py")) + sorted((ROOT / "agents").glob("*.py")) +
                         [ROOT / "train.py"], ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_imports_the_cli_or_the_old_top_level_names(path):
    for name in _imports(path):
        assert name.split(".")[0] not in ("baselines", "agents", "benchmarks"), (path, name)
        if path.name != "__main__.py":
            assert not name.endswith(".cli") and name not in ("crashseat_env.cli", ".cli"), (path, name)


def test_docs_folder_rules(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="does not exist"):
        io.docs_folder(tmp_path / "missing")
    assert io.docs_folder(tmp_path) == tmp_path
    assert io.docs_folder(quick=True) is None              # smoke runs never write the committed docs
    assert io.docs_folder() == ROOT / "docs"               # a full run from the checkout
    monkeypatch.setattr(io, "source_checkout", lambda: None)
    assert io.docs_folder() is None                        # an installed package writes nothing unasked


@pytest.mark.slow
def test_quick_validate_without_docs_writes_nothing(tmp_path, monkeypatch, capsys):
    before = {p: p.stat().st_mtime_ns for p in (ROOT / "docs").rglob("*") if p.is_file()}
    monkeypatch.chdir(tmp_path)
    assert main(["validate", "--quick"]) == 0
    assert "# Validation of the seat-occupant model" in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []
    after = {p: p.stat().st_mtime_ns for p in (ROOT / "docs").rglob("*") if p.is_file()}
    assert after == before


@pytest.mark.slow
def test_quick_bench_without_docs_writes_nothing(tmp_path, monkeypatch):
    before = (ROOT / "docs" / "BENCHMARKS.md").stat().st_mtime_ns
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--quick", "--only", "env"]) == 0
    assert list(tmp_path.iterdir()) == []
    assert (ROOT / "docs" / "BENCHMARKS.md").stat().st_mtime_ns == before


def test_shipped_and_baseline_names_always_mean_those(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "pretrained").write_text("not a model")
    (tmp_path / "passive").write_text("not a model")
    assert resolve_policy("pretrained").name == "pretrained"
    assert resolve_policy("passive").name == "passive"
    assert is_path_spec("runs/x/best_model.zip") and is_path_spec("model.zip") and not is_path_spec("pretrained")
    with pytest.raises(ValueError, match="unknown policy"):
        resolve_policy("no-such-policy")


@pytest.mark.slow
def test_installed_layout_from_an_empty_folder(tmp_path):
    """The console entry point from a folder that is not the checkout finds the package and writes nothing."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "crashseat_env", "evaluate", "--policy", "skyhook-tuned",
                           "--no-oracle", "--pulses", "paper", "--equipment", "0", "--occupants", "50M"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "skyhook-tuned" in proc.stdout
    assert list(tmp_path.iterdir()) == []
    assert crashseat_env.ENV_ID == "CrashSeat-v1"


# The floors of the house, lowest first (docs/ARCHITECTURE.md).  A module imports only from its own floor or below.
# A folder's name stands for all its modules; "physics.dynamics" for one module of a folder.
LAYERS = (
    ("common",),
    ("physics.pulses",),
    ("physics.params",),
    ("physics.leg",),
    ("physics.dynamics",),
    ("physics.injury", "physics.reference", "physics.kernel", "physics.rows", "envs.render", "tasks.task"),
    ("physics.rollout", "physics.ride", "evaluation.policy", "tasks.scenarios", "tasks.config", "tasks.ride_task"),
    ("tasks.registry",),
    ("envs.env", "envs.ride_env"),
    ("envs.sb3", "evaluation.evaluate", "evaluation.runner", ""),   # "" is the package face, crashseat_env/__init__.py
    ("evaluation.suites",),
    ("baselines",),
    ("agents",),                                  # agents.twin and agents.twin_train (the torch twin) live here too
    ("reports.score", "reports.provenance"),
    ("reports.validate", "reports.reproduce", "reports.results", "reports.ride_results", "reports.watch"),
    ("agents.warmstart", "agents.final", "agents.train"),      # train.py's script and the parts above ride_results
    ("bench", "sweep"),
    ("cli",),
    ("__main__",),
)

#: The lower house's folders, lowest first: a module in one imports only from its own folder or one below it.
#: (Above them, agents/ and reports/ interleave: a report reads the shipped models' registry, and training's
#: final evaluation writes a report's table; LAYERS orders their modules.)
FOLDERS = ("common", "physics", "tasks", "envs", "evaluation")


def _module_graph() -> dict:
    """``crashseat_env`` module -> the package modules it imports (anywhere in its source)."""
    files = {}
    for p in [*(ROOT / "crashseat_env").rglob("*.py"), *(ROOT / "baselines").glob("*.py"),
              *(ROOT / "agents").glob("*.py")]:
        parts = p.relative_to(ROOT).with_suffix("").parts
        parts = parts if parts[0] == "crashseat_env" else ("crashseat_env",) + parts
        files[".".join(parts).removesuffix(".__init__")] = p
    graph = {}
    for name, p in files.items():
        pkg = name if p.name == "__init__.py" else name.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = pkg.split(".")[:len(pkg.split(".")) - (node.level - 1)] if node.level else []
                mod = ".".join(base + ([node.module] if node.module else []))
                subs = {f"{mod}.{a.name}" for a in node.names} & files.keys()
                deps |= subs or ({mod} & files.keys())
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names} & files.keys()
        graph[name] = deps - {name}
    return graph


def _floor(module: str) -> int:
    parts = module.removeprefix("crashseat_env").lstrip(".").split(".")
    for short in (".".join(parts[:2]), parts[0]):      # a module of its own floor ("agents.train"), else its package's
        for i, floor in enumerate(LAYERS):
            if short in floor:
                return i
    raise AssertionError(f"module {module} has no floor in LAYERS; give it one (and in docs/ARCHITECTURE.md)")


def test_import_arrows_point_down_and_form_no_circle():
    graph = _module_graph()
    up = [(a, b) for a, deps in graph.items() for b in deps if _floor(b) > _floor(a)]
    assert up == [], f"upward arrows: {up}"
    state = {}

    def visit(node, path):
        state[node] = 1
        for nxt in graph[node]:
            assert state.get(nxt) != 1, "circle: " + " -> ".join(path + [nxt])
            if nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in graph:
        if node not in state:
            visit(node, [node])


def test_the_lower_folders_are_layers():
    graph = _module_graph()
    folder = {name: name.split(".")[1] for name in graph if name.count(".") >= 2}
    rank = {f: i for i, f in enumerate(FOLDERS)}
    for a, deps in graph.items():
        if folder.get(a) in rank:
            for b in deps:
                assert folder.get(b) in rank and rank[folder[b]] <= rank[folder[a]], f"{a} imports {b}"


def test_writes_follow_symlinks_and_write_devices_in_place(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    io.atomic_write_text(link, "new")
    assert link.is_symlink() and target.read_text() == "new"
    node = tmp_path / "null"
    os.mknod(node, 0o666 | __import__("stat").S_IFCHR, os.makedev(1, 3))   # the kernel's null device
    io.atomic_write_text(node, "discarded")
    assert __import__("stat").S_ISCHR(node.stat().st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.json", "null", "real.json"]
    sock = tmp_path / "sock"
    import socket

    s = socket.socket(socket.AF_UNIX)
    s.bind(str(sock))
    try:
        with pytest.raises(ValueError, match="special file"):
            io.atomic_write_text(sock, "x")
    finally:
        s.close()


def test_a_full_disk_is_a_one_line_error_and_leaves_no_temporary(tmp_path):
    import errno

    def full(tmp):
        with open(tmp, "w") as fh:
            fh.write("partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(ValueError, match="No space left on device"):
        io.atomic_write(tmp_path / "out.json", full)
    assert list(tmp_path.iterdir()) == []


def test_the_architecture_floors_table_is_layers():
    """docs/ARCHITECTURE.md's table of floors names exactly the modules of each floor of LAYERS, in order."""
    import re

    rows = {}
    for line in (ROOT / "docs" / "ARCHITECTURE.md").read_text().splitlines():
        m = re.match(r"\| (\d+) \| (.+?) \| ", line)
        if m:
            names = set(re.findall(r"`([A-Za-z0-9_.]+)`", m.group(2).split(" (")[0]))   # not the (`aliases`)
            if "package face" in m.group(2):
                names.add("")
            rows[int(m.group(1))] = names
    assert sorted(rows) == list(range(len(LAYERS))), sorted(rows)
    for i, floor in enumerate(LAYERS):
        assert rows[i] == set(floor), (i, rows[i], floor)
