"""A run that cannot be lost: kill-safe checkpoints, one run per folder, manifests whose settings are digested.

* A kill at any write of a checkpoint save leaves a complete unit that ``--resume`` continues from
  (agents/checkpoints.py).  Kills are simulated in-process: every atomic write ends in one ``os.replace``
  (crashseat_env/common/io.py), and a stand-in for ``os`` there lets the first ``k`` through and raises at the next,
  for every ``k`` of the sequence.
* A run folder in use is refused to a second run, naming the holder's pid; a stale lock is taken over
  (agents/runlock.py).
* An edited setting of a manifest is refused, naming it (agents/pipeline.py ``settings_sha256``).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from crashseat_env.agents import train  # noqa: E402 - the script's code (python train.py runs its main)

import crashseat_env.common.io as io  # noqa: E402
from crashseat_env.agents import PRETRAINED_MODELS, RIDE_PRETRAINED_MODELS, load_sb3_policy  # noqa: E402
from crashseat_env.agents.checkpoints import latest_checkpoint  # noqa: E402
from crashseat_env.agents.config import TrainConfig  # noqa: E402
from crashseat_env.agents.pipeline import read_unit, seal_manifest, settings_path  # noqa: E402
from crashseat_env.agents.runlock import LOCK_NAME, RunLock  # noqa: E402


# ----------------------------------------------------------------------------- checkpoints
class Killed(BaseException):
    """A ``kill -9`` at a write: nothing after it runs (no ``except Exception`` catches it)."""


class KillAfter:
    """Stands in for ``os`` inside crashseat_env.common.io: lets ``writes`` renames through (``None``: all), raises
    :class:`Killed` at the next, and records the name of each file written."""

    def __init__(self, writes: int | None):
        self.left, self.written = writes, []

    def __getattr__(self, name):
        return getattr(os, name)

    def replace(self, src, dst):
        if self.left is not None and len(self.written) >= self.left:
            raise Killed(dst)
        os.replace(src, dst)
        self.written.append(Path(dst).name)


@pytest.fixture(scope="module")
def tiny():
    """A PPO model on a 2-system env with the default pipeline (normalised observations: a 3-file unit)."""
    import stable_baselines3 as sb3

    c = TrainConfig.from_flat(num_envs=2)
    return c, sb3.PPO("MlpPolicy", train.make_env(c), n_steps=8, batch_size=16, seed=0)


def _save(tiny, run: Path, steps: int, keep: bool = False, kill_after: int | None = None) -> list[str]:
    """train.py's checkpoint save at ``steps``, killed after ``kill_after`` writes; the files written."""
    c, model = tiny
    c = TrainConfig.from_dict({**c.to_dict(), "keep_checkpoints": keep})
    model.num_timesteps = steps
    run.mkdir(exist_ok=True)
    killer = KillAfter(kill_after)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(io, "os", killer)
        try:
            train.save_checkpoint(model, run, c)
        except Killed:
            pass
    return killer.written


def _zip_timesteps(path: Path) -> int:
    """The num_timesteps SB3 stored in a model zip (its ``data`` entry)."""
    with zipfile.ZipFile(path) as z:
        return int(json.loads(z.read("data"))["num_timesteps"])


@pytest.mark.parametrize("keep", [False, True], ids=["checkpoint", "keep_checkpoints"])
def test_a_kill_at_any_write_of_a_checkpoint_save_leaves_a_unit_to_resume(tiny, keep, tmp_path, capsys):
    sequence = _save(tiny, tmp_path / "count", 100, keep)                 # how many writes a save makes ...
    sequence = _save(tiny, tmp_path / "count", 200, keep)                 # ... once a checkpoint exists
    assert sequence[:3] == ["checkpoint.prev.zip", "checkpoint.prev.obs_stats.json", "checkpoint.prev.crashseat.json"]
    manifest_at = sequence.index("checkpoint.crashseat.json")
    capsys.readouterr()
    for k in range(len(sequence) + 1):
        run = tmp_path / f"kill{k}"
        _save(tiny, run, 100, keep)
        _save(tiny, run, 200, keep)
        _save(tiny, run, 300, keep, kill_after=k)                         # killed after k of its writes
        path, (_, stats, manifest) = latest_checkpoint(run)
        note = capsys.readouterr().err
        want = 300 if k > manifest_at else 200                            # new once its manifest is written
        assert manifest["num_timesteps"] == _zip_timesteps(path) == want, (k, sequence[:k])
        assert stats is not None
        torn = "checkpoint.zip" in sequence[:k] and k <= manifest_at      # the new zip beside the old manifest
        assert (path.name == "checkpoint.zip") is not torn, (k, path)
        assert ("incomplete" in note and str(path) in note and note.count("\n") == 1) is torn, (k, note)


def test_a_first_save_killed_before_its_manifest_is_refused_in_one_line(tiny, tmp_path, capsys):
    sequence = _save(tiny, tmp_path / "count", 100)
    for k in range(len(sequence) + 1):
        run = tmp_path / f"kill{k}"
        _save(tiny, run, 100, kill_after=k)
        if k > sequence.index("checkpoint.crashseat.json"):
            assert latest_checkpoint(run)[1][2]["num_timesteps"] == 100
            continue
        with pytest.raises(ValueError, match="has no complete checkpoint to continue from") as err:
            latest_checkpoint(run)
        assert "\n" not in str(err.value) and str(run) in str(err.value)


def test_a_run_saved_before_checkpoint_prev_resumes_from_its_checkpoint(tiny, tmp_path, capsys):
    c, model = tiny
    model.num_timesteps = 64
    c.pipeline.save(model, tmp_path / "checkpoint.zip", {"num_timesteps": 64})     # the old save: one unit
    path, (_, _, manifest) = latest_checkpoint(tmp_path)
    assert path == tmp_path / "checkpoint.zip" and manifest["num_timesteps"] == 64
    assert capsys.readouterr().err == ""


@pytest.mark.slow
def test_resume_after_a_torn_save_falls_back_and_finishes(tmp_path, capsys):
    """End to end: a checkpoint at 1024 steps, Ctrl-C saves at 1280, that save is torn (the zip replaced, its
    manifest not), and --resume continues from the previous unit, saying so."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def _on_step(self):
            if self.model.num_timesteps >= 1280:       # after the periodic checkpoint at 1024
                raise KeyboardInterrupt
            return True

    argv = ["--total-timesteps", "2048", "--num-envs", "8", "--checkpoint-every", "512", "--eval-every", "100000",
            "--select-by", "iarv", "--no-final-eval", "--out", str(tmp_path), "--name", "r"]
    assert train.main(argv, callbacks=[Stop()]) == 130
    run = tmp_path / "r"
    previous = read_unit(run / "checkpoint.prev.zip")[2]["num_timesteps"]
    shutil.copy(run / "checkpoint.prev.zip", run / "checkpoint.zip")     # a new zip landed, its manifest did not
    capsys.readouterr()
    assert train.main(["--resume", str(run), "--no-final-eval"]) == 0
    err = capsys.readouterr().err
    assert f"resuming from the previous complete checkpoint {str(run / 'checkpoint.prev.zip')!r} at {previous} steps" \
        in err and "Traceback" not in err
    assert json.loads((run / "training.json").read_text())["num_timesteps"] >= 2048


# ----------------------------------------------------------------------------- one run per folder
def _run_folder(tmp_path: Path) -> Path:
    run = tmp_path / "r"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"total_timesteps": 4096}))
    (run / "checkpoint.zip").write_bytes(b"the running run's checkpoint")
    return run


@pytest.mark.parametrize("extra", [["--force"], [], ["--resume"]], ids=["force", "plain", "resume"])
def test_a_run_folder_in_use_is_refused_naming_the_holder(extra, tmp_path, capsys):
    run = _run_folder(tmp_path)
    with RunLock(run).acquire():                   # another run holds it (a second lock: flock conflicts)
        before = sorted(p.name for p in run.iterdir())
        argv = [*extra, str(run)] if extra == ["--resume"] else [*extra, "--out", str(tmp_path), "--name", "r"]
        assert train.main(argv) == 2
    err = capsys.readouterr().err
    assert f"run directory {str(run)!r} is in use by another run (pid {os.getpid()}" in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert sorted(p.name for p in run.iterdir()) == before             # nothing emptied, nothing written
    assert (run / "checkpoint.zip").read_bytes() == b"the running run's checkpoint"


def test_force_keeps_the_lock_file_and_the_lock(tmp_path):
    run = _run_folder(tmp_path)
    c = TrainConfig.from_dict({"out": str(tmp_path), "name": "r"})
    lock = RunLock(run)
    try:
        assert train.prepare_run_dir(c, force=True, lock=lock) == run and lock.held
        assert [p.name for p in run.iterdir()] == [LOCK_NAME]
        assert (run / LOCK_NAME).read_text() == f"{os.getpid()}\n"
        with pytest.raises(ValueError, match=f"pid {os.getpid()}"):
            RunLock(run).acquire()
    finally:
        lock.release()
    assert (run / LOCK_NAME).read_text() == ""                          # an ended run leaves no pid
    RunLock(run).acquire().release()                                    # and no stale lock: no note


def test_a_killed_runs_lock_is_taken_over_with_a_note(tmp_path, capsys):
    run = _run_folder(tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT); "
        "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, b'%d\\n' % os.getpid()); print('held', flush=True); "
        "time.sleep(60)"), str(run / LOCK_NAME)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ValueError, match=f"in use by another run \\(pid {holder.pid}"):
            RunLock(run).acquire()                                      # another process holds it
    finally:
        holder.kill()                                                   # kill -9: the OS drops its lock
        holder.wait()
    lock = RunLock(run).acquire()
    lock.release()
    err = capsys.readouterr().err
    assert f"stale lock of pid {holder.pid} (no longer running); taking it over" in err and err.count("\n") == 1


# ----------------------------------------------------------------------------- manifest digest
def _shipped_copy(tmp_path: Path, name: str = "pretrained") -> Path:
    src = PRETRAINED_MODELS[name]
    for f in src.parent.glob("model.*"):
        shutil.copy(f, tmp_path / f.name)
    return tmp_path / src.name


def _edit(model: Path, **changes) -> None:
    side = settings_path(model)
    manifest = json.loads(side.read_text())
    manifest.update(changes)
    side.write_text(json.dumps(manifest))


@pytest.mark.parametrize("setting, value", [("history_lags", [1, 2, 3, 4]), ("action_repeat", 2),
                                            ("observe", "stopping"), ("clip_obs", 5.0)])
def test_an_edited_setting_of_a_manifest_is_refused_naming_it(setting, value, tmp_path):
    model = _shipped_copy(tmp_path)
    _edit(model, **{setting: value})
    with pytest.raises(ValueError, match=f"do not match their settings_sha256: {setting} edited") as err:
        load_sb3_policy(model)
    assert str(settings_path(model)) in str(err.value) and "\n" not in str(err.value)


def test_a_setting_added_to_a_manifest_is_refused(tmp_path):
    model = _shipped_copy(tmp_path, "pretrained-v1")
    _edit(model, env_id="CrashSeat-v1")            # the v1 crash manifest predates env_id
    with pytest.raises(ValueError, match="env_id added"):
        read_unit(model)


@pytest.mark.parametrize("name", sorted({**PRETRAINED_MODELS, **RIDE_PRETRAINED_MODELS}))
def test_the_shipped_manifests_carry_the_digest_and_match_it(name):
    manifest = read_unit({**PRETRAINED_MODELS, **RIDE_PRETRAINED_MODELS}[name])[2]
    assert set(manifest["settings_sha256"]) >= {"observe", "history_lags", "sha256", "obs_stats"}


def test_a_shipped_manifest_without_the_digest_is_refused(tmp_path, monkeypatch):
    import crashseat_env.agents.pipeline as pipeline

    model = _shipped_copy(tmp_path)
    manifest = json.loads(settings_path(model).read_text())
    del manifest["settings_sha256"]
    settings_path(model).write_text(json.dumps(manifest))
    monkeypatch.setattr(pipeline, "SHIPPED_FOLDER", tmp_path)           # as if it were the installed copy
    with pytest.raises(ValueError, match="shipped model settings .* carry no settings_sha256"):
        read_unit(model)


def test_an_older_manifest_loads_with_a_note_and_seal_adds_the_digest(tmp_path, capsys):
    model = _shipped_copy(tmp_path)
    manifest = json.loads(settings_path(model).read_text())
    del manifest["settings_sha256"]
    settings_path(model).write_text(json.dumps(manifest))
    assert read_unit(model)[0].history_lags == (2, 5, 10, 20)
    err = capsys.readouterr().err
    assert "carry no settings_sha256" in err and f"seal {model}" in err and err.count("\n") == 1
    before = model.read_bytes()
    seal_manifest(model)
    assert model.read_bytes() == before and "settings_sha256" in read_unit(model)[2]
    assert capsys.readouterr().err == ""
    _edit(model, history_lags=[3])
    with pytest.raises(ValueError, match="history_lags edited"):
        seal_manifest(model)                        # an edited manifest is not re-sealed
