"""Where a result came from: the identity that ``crashseat score`` and ``crashseat evaluate`` write beside their
figures.

This module owns the record that makes a score say exactly what it measured: the policy's digest (its model
file, manifest and statistics, or its controller's source file), the package version and the digest of its
source (and the commit when it runs from a git checkout), the physics fingerprint, the oracle's settings and
the digest of the bounds it produced, the suites' content digest, the UTC date and a summary of the machine.
Two scores with the same identity were measured on the same code, physics, bound and suites; scores whose
identities differ in any of these may not be compared.
"""
from __future__ import annotations

import datetime
import hashlib
import importlib.util
import os
import platform
import subprocess
import sys
from pathlib import Path

from crashseat_env.common.io import sha256_file, sha256_json

_SOURCE_SUFFIXES = (".py", ".json", ".toml", ".zip", ".md")


def _package_dirs() -> list[tuple[str, Path]]:
    import crashseat_env
    import crashseat_env.agents as agents
    import crashseat_env.baselines as baselines

    return [(m.__name__, Path(m.__file__).resolve().parent) for m in (crashseat_env, baselines, agents)]


_SOURCE_DIGEST: str | None = None


def source_digest() -> str:
    """SHA-256 over every source and data file of the installed package (crashseat_env, its baselines and
    agents, the shipped models included), by relative path and content."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        h = hashlib.sha256()
        seen = set()
        for name, root in _package_dirs():
            for path in sorted(root.rglob("*")):
                if not path.is_file() or "__pycache__" in path.parts or path.suffix not in _SOURCE_SUFFIXES:
                    continue
                if path in seen:
                    continue
                seen.add(path)
                h.update(f"{name}/{path.relative_to(root).as_posix()}\0".encode())
                h.update(sha256_file(path).encode())
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


def git_commit() -> dict | None:
    """``{"commit", "dirty"}`` when the package runs from a git checkout, else None."""
    from crashseat_env.common.io import source_checkout

    root = source_checkout()
    if root is None or not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10)
        status = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if head.returncode != 0:
        return None
    return {"commit": head.stdout.strip(), "dirty": bool(status.stdout.strip())}


def machine() -> dict:
    """The machine in a few fields: platform, processor, cores, Python and NumPy versions."""
    import numpy as np

    return {"platform": platform.platform(), "machine": platform.machine(), "processor": platform.processor(),
            "cpu_count": os.cpu_count(), "python": sys.version.split()[0], "numpy": np.__version__}


def _unit_files(model_path: Path) -> dict:
    """SHA-256 of a saved model's unit: the .zip, its manifest and its statistics, where present."""
    from crashseat_env.agents.pipeline import settings_path, stats_path

    out = {}
    for f in (model_path, settings_path(model_path), stats_path(model_path)):
        if f.is_file():
            out[f.name] = sha256_file(f)
    return out


def policy_identity(spec: str) -> dict:
    """What a policy spec named, and the digest of the files that define it: ``kind`` (baseline, shipped,
    model, user), ``files`` ({name: sha256}).  A baseline is defined by the package source (its digest is in
    :func:`identity`)."""
    from crashseat_env import baselines
    from crashseat_env.agents import PRETRAINED_MODELS, RIDE_PRETRAINED_MODELS
    from crashseat_env.agents.registry import is_path_spec, is_user_spec

    spec = str(spec)
    shipped = {**PRETRAINED_MODELS, **RIDE_PRETRAINED_MODELS}
    if spec in shipped:
        return {"spec": spec, "kind": "shipped", "files": _unit_files(Path(shipped[spec]))}
    if spec in baselines.POLICY_NAMES:
        return {"spec": spec, "kind": "baseline", "files": {}}
    if is_user_spec(spec):
        where = spec.rpartition(":")[0]
        if where.endswith(".py"):
            path = Path(where)
        else:
            found = importlib.util.find_spec(where)
            path = Path(found.origin) if found is not None and found.origin else None
        files = {str(path): sha256_file(path)} if path is not None and path.is_file() else {}
        return {"spec": spec, "kind": "user", "files": files}
    if is_path_spec(spec):
        return {"spec": spec, "kind": "model", "files": _unit_files(Path(spec))}
    return {"spec": spec, "kind": "unknown", "files": {}}


def oracle_identity() -> dict:
    """The oracle's settings, method version and stated tolerance."""
    from crashseat_env.baselines import oracle

    return {"settings": oracle.OracleSettings().as_dict(), "method_version": oracle.METHOD_VERSION,
            "bound_tolerance": oracle.BOUND_TOLERANCE}


def identity(command: str, policies=(), scenarios=None, bounds: dict | None = None,
             env_kwargs: dict | None = None) -> dict:
    """The identity block of a result: ``command``, the policies' identities, the code, physics, oracle and
    suite digests, the date and the machine.  ``scenarios`` is the evaluated grid (its digest is recorded);
    ``bounds`` maps a label (a suite, a condition) to the oracle peaks it used."""
    from crashseat_env import ENV_ID, __version__
    from crashseat_env.evaluation import suites as sv
    from crashseat_env.baselines.oracle import physics_fingerprint

    out = {"command": command, "package_version": __version__, "source_sha256": source_digest(),
           "git": git_commit(), "physics_fingerprint": physics_fingerprint(), "env_id": ENV_ID,
           "env_kwargs": dict(env_kwargs or {}),
           "policies": [policy_identity(p) for p in policies],
           "oracle": oracle_identity(),
           "suite_version": sv.suite_version(), "suite_sha256": sv.suite_digest(),
           "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "machine": machine()}
    if scenarios is not None:
        out["scenarios_sha256"] = sha256_json(scenarios)
    if bounds:
        out["oracle"]["bound_sha256"] = {k: sha256_json([float(x).hex() for x in v]) for k, v in bounds.items()}
    return out
