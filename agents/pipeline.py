"""The control pipeline of a trained model: everything between the simulator and the network.

This module owns :class:`ControlPipeline`, the one definition of the stack a model is trained and evaluated
through, in this order: relative (or cubic) action -> action repeat -> observation history -> observation normalisation.
The same object builds the training wrappers around the SB3 vec env (:meth:`ControlPipeline.wrap`) and the
evaluation adapter, an :class:`SB3Policy` (:meth:`ControlPipeline.policy`), and it is saved with the model
(:meth:`ControlPipeline.save`).

A saved model is a unit of up to three files beside each other:

* ``<stem>.zip``: the SB3 model;
* ``<stem>.obs_stats.json``: its observation-normalisation statistics (:class:`ObsStats`), a plain JSON file,
  read without running any code (the old ``<stem>.vecnormalize.pkl`` is a pickle: see :func:`read_unit`);
* ``<stem>.crashseat.json``: the pipeline's settings, whether it was trained with normalisation and the name
  of its statistics file, the SHA-256 of the other two, and the task (``crash`` or ``ride-crash``, from the
  observation mode) with its env id.  It is written last, so it is the manifest of the
  unit: :func:`read_unit` refuses a unit whose files do not match it (a save interrupted half-way, or files
  from two different saves).  Its ``settings_sha256`` holds the SHA-256 of each setting that decides what the
  model does (:data:`DIGESTED_KEYS`: the pipeline's settings, the statistics file's name, the files' digests,
  the task and env id), so that an edited setting (``history_lags`` changed by hand, say) is refused too,
  naming the setting (:func:`check_settings_digest`).  Bookkeeping fields (``selection``, a checkpoint's
  ``num_timesteps``, ``wall_s`` and ``draws``) are not digested.  A manifest saved before the digest existed
  loads with a one-line note and is not checked; ``python -m crashseat_env.agents seal MODEL``
  (:func:`seal_manifest`) adds the digest once.  The shipped models (``agents/pretrained/``) must carry it.

Converting old statistics once: ``python -m crashseat_env.agents convert-pickle PKL [OUT]``
(:func:`convert_vecnormalize_pickle`), which unpickles ``PKL``: run it only on files you trust.
"""
from __future__ import annotations

import hashlib
import json
import math
import pickle
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from crashseat_env import ENV_ID
from crashseat_env.tasks import registry as tasks
from crashseat_env.common.io import atomic_write, atomic_write_bytes, atomic_write_text
from crashseat_env.physics.params import MR_MAX_FORCE_N
from crashseat_env.evaluation.policy import Policy
from crashseat_env.tasks.task import OBS_BOUND, action_to_force_N, force_to_action

from .transforms import (ObsHistory, check_history_lags, cubic_force_N, force_to_cubic_action,  # noqa: F401
                         reference_force_N, relative_force_N)

if TYPE_CHECKING:                   # SB3 loads only where a pipeline wraps, saves or adapts a model (not to parse a config)
    from stable_baselines3.common.vec_env import VecNormalize

#: How a model's action becomes a force: ``absolute`` (0-15 kN across the action range), ``relative``
#: (a multiple of each crash's reference force, :class:`crashseat_env.agents.wrappers.RelativeAction`) or
#: ``cubic`` (0-15 kN as the cube of the action, fine near 0 N: :func:`cubic_force_N`, :class:`CubicAction`).
ACTION_MAPPINGS = ("absolute", "relative", "cubic")
STATS_FORMAT = "crashseat-obs-stats/1"
#: The observation modes a pipeline may read: the crash task's and the ride-and-crash task's ``ride``.
PIPELINE_OBSERVE_MODES = tasks.OBSERVE_MODES
#: The registered env id of each task (a manifest's ``env_id``), and the task an observation mode belongs to.
TASK_ENV_IDS = {name: t.env_id for name, t in tasks.TASKS.items()}


def task_of(observe: str) -> str:
    """The name of the task whose env gives observation mode ``observe`` (``ride-crash`` for ``ride``)."""
    return tasks.for_observe(observe).name


def observation_size(observe: str) -> int:
    """The values of one observation of mode ``observe`` (12 for ``ride``, crashseat_env.tasks.ride_task.RIDE_OBS)."""
    return tasks.for_observe(observe).observation_size(observe)


def settings_path(model_path) -> Path:
    """The sidecar (manifest) of a model: its pipeline settings, statistics file and hashes."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.stem + ".crashseat.json")


def stats_path(model_path) -> Path:
    """Where a model's plain normalisation statistics are saved: ``<stem>.obs_stats.json``."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.stem + ".obs_stats.json")


def legacy_stats_paths(model_path) -> tuple[Path, Path]:
    """Where the old train.py saved the statistics as a pickle: ``<stem>.vecnormalize.pkl`` or
    ``vecnormalize.pkl`` in the same folder."""
    model_path = Path(model_path)
    return model_path.with_suffix(".vecnormalize.pkl"), model_path.parent / "vecnormalize.pkl"


def sha256(path) -> str:
    """The SHA-256 of a file of a unit; a text (``.json``) file's line ends are read as ``\\n``, so that a
    checkout that writes CRLF does not break the shipped models' manifests."""
    path = Path(path)
    data = path.read_bytes()
    if path.suffix == ".json":
        data = data.replace(b"\r\n", b"\n")
    return hashlib.sha256(data).hexdigest()


# ----------------------------------------------------------------------------- normalisation statistics
@dataclass
class ObsStats:
    """Observation-normalisation statistics: ``clip((x - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)``,
    the transform of SB3's ``VecNormalize``, stored as plain JSON."""

    mean: np.ndarray
    var: np.ndarray
    count: float
    clip_obs: float = 10.0
    epsilon: float = 1e-8

    @classmethod
    def of(cls, venv: VecNormalize) -> "ObsStats":
        """A copy of a ``VecNormalize``'s current statistics."""
        rms = venv.obs_rms
        return cls(np.array(rms.mean, dtype=np.float64), np.array(rms.var, dtype=np.float64), float(rms.count),
                   float(getattr(venv, "clip_obs", OBS_BOUND)), float(getattr(venv, "epsilon", 1e-8)))

    def apply(self, venv: VecNormalize) -> VecNormalize:
        """Set ``venv``'s statistics to these (resuming training)."""
        venv.obs_rms.mean = self.mean.copy()
        venv.obs_rms.var = self.var.copy()
        venv.obs_rms.count = self.count
        venv.clip_obs, venv.epsilon = self.clip_obs, self.epsilon
        return venv

    def normalize(self, obs) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        return np.clip((x - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs,
                       self.clip_obs).astype(np.float32)

    def to_json(self) -> str:
        return json.dumps({"format": STATS_FORMAT, "shape": list(self.mean.shape), "count": self.count,
                           "clip_obs": self.clip_obs, "epsilon": self.epsilon, "mean": self.mean.tolist(),
                           "var": self.var.tolist()}) + "\n"

    def write(self, path) -> None:
        atomic_write_text(path, self.to_json())

    @classmethod
    def read(cls, path) -> "ObsStats":
        """The statistics of a JSON file written by :meth:`write`; ``ValueError`` naming the file otherwise.
        Nothing in the file is executed."""
        path = Path(path)
        where = f"normalisation statistics {str(path)!r}"
        if not path.is_file():
            raise ValueError(f"{where} do not exist")
        try:
            d = json.loads(path.read_text())
        except (ValueError, UnicodeDecodeError) as exc:
            raise ValueError(f"{where} could not be read: {exc}") from None
        if not isinstance(d, dict) or d.get("format") != STATS_FORMAT:
            raise ValueError(f"{where} are not a {STATS_FORMAT} file")
        try:
            mean = np.array(d["mean"], dtype=np.float64)
            var = np.array(d["var"], dtype=np.float64)
            count, clip, eps = (float(d[k]) for k in ("count", "clip_obs", "epsilon"))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{where} could not be read: {type(exc).__name__}: {exc}") from None
        if mean.ndim != 1 or mean.shape != var.shape:
            raise ValueError(f"{where} have mean of shape {mean.shape} and var of shape {var.shape}")
        if not (np.isfinite(mean).all() and np.isfinite(var).all() and (var >= 0).all()
                and all(math.isfinite(v) and v > 0 for v in (count, clip, eps))):
            raise ValueError(f"{where} hold non-finite or negative values")
        return cls(mean, var, count, clip, eps)


def read_vecnormalize_pickle(path) -> ObsStats:
    """The statistics of an SB3 ``VecNormalize`` pickle.  This UNPICKLES ``path``, which runs whatever code
    the file holds: use it only on files you trust (see :func:`convert_vecnormalize_pickle`)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            vn = pickle.load(fh)  # noqa: S301 - the documented, opt-in legacy path
        return ObsStats.of(vn)
    except Exception as exc:  # noqa: BLE001 - any failure of a foreign file is a clear error
        raise ValueError(f"normalisation statistics {str(path)!r} could not be read: {type(exc).__name__}: {exc}") \
            from None


def convert_vecnormalize_pickle(pkl, out=None) -> Path:
    """Convert an old ``<stem>.vecnormalize.pkl`` (or ``vecnormalize.pkl``) into the plain statistics file
    (default: ``<stem>.obs_stats.json`` beside it) and record it in the model's sidecar when one is beside it.
    UNPICKLES ``pkl``: run it once, on files you trust; the loaders never do."""
    pkl = Path(pkl)
    if out is None and not pkl.name.endswith(".vecnormalize.pkl"):
        raise ValueError(f"say where to write the statistics of {str(pkl)!r} (OUT: <model stem>.obs_stats.json)")
    stats = read_vecnormalize_pickle(pkl)
    model = pkl.with_name(pkl.name.removesuffix(".vecnormalize.pkl") + ".zip")
    out = Path(out) if out is not None else stats_path(model)
    stats.write(out)
    side = settings_path(model)
    if model.is_file() and side.is_file() and out.resolve() == stats_path(model).resolve():
        settings = _read_json(side)
        check_settings_digest(settings, side, model)      # an edited manifest is not re-sealed
        pipeline = ControlPipeline.from_settings(settings, where=str(side))
        pipeline.normalize_obs, pipeline.clip_obs = True, stats.clip_obs
        _write_manifest(model, pipeline, out, {k: v for k, v in settings.items() if k not in _MANIFEST_KEYS})
    return out


# ----------------------------------------------------------------------------- the pipeline
@dataclass
class ControlPipeline:
    """What a model sees and how its action becomes a force (see the module docstring for the order)."""

    observe: str = "basic"              # basic | stopping | full (crashseat_env.tasks.task.OBSERVE_MODES) | ride
    action_mapping: str = "absolute"    # absolute | relative | cubic
    action_repeat: int = 1              # control steps each decision is held for
    history_lags: tuple = ()            # also the observations this many decisions ago
    normalize_obs: bool = False         # observations normalised by ObsStats (VecNormalize in training)
    clip_obs: float = 10.0

    def __post_init__(self):
        if self.observe not in PIPELINE_OBSERVE_MODES:
            raise ValueError(f"observe must be one of {', '.join(PIPELINE_OBSERVE_MODES)}, got {self.observe!r}")
        if self.action_mapping not in ACTION_MAPPINGS:
            raise ValueError(f"action_mapping must be one of {', '.join(ACTION_MAPPINGS)}, "
                             f"got {self.action_mapping!r}")
        if not tasks.for_observe(self.observe).starts_at_impact and self.action_mapping == "relative":
            raise ValueError("action_mapping 'relative' reads the crash task's observation; observe 'ride' takes "
                             "'absolute' or 'cubic'")
        k = self.action_repeat
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= 1000:
            raise ValueError(f"action_repeat must be a positive integer up to 1000, got {k!r}")
        self.action_repeat = int(k)
        self.history_lags = check_history_lags(list(self.history_lags) if isinstance(self.history_lags, tuple)
                                               else self.history_lags)
        if not isinstance(self.normalize_obs, bool):
            raise ValueError(f"normalize_obs must be true or false, got {self.normalize_obs!r}")
        if isinstance(self.clip_obs, bool) or not isinstance(self.clip_obs, (int, float)) or \
                not (math.isfinite(self.clip_obs) and self.clip_obs > 0):
            raise ValueError(f"clip_obs must be a positive number, got {self.clip_obs!r}")
        self.clip_obs = float(self.clip_obs)

    @classmethod
    def from_settings(cls, settings: dict, where: str = "model settings") -> "ControlPipeline":
        """The pipeline of a sidecar's settings (keys missing in old sidecars take the defaults; a ``task``
        must agree with the observation mode)."""
        kw = {k: settings[k] for k in ("observe", "action_mapping", "action_repeat", "history_lags",
                                       "normalize_obs", "clip_obs") if k in settings}
        task = settings.get("task")
        if task is not None:
            if task not in TASK_ENV_IDS:
                raise ValueError(f"{where}: task must be one of {', '.join(TASK_ENV_IDS)}, got {task!r}")
            kw.setdefault("observe", tasks.get(task).default_observe)
            if task_of(kw["observe"]) != task:
                raise ValueError(f"{where}: observe {kw['observe']!r} is not an observation of task {task!r}")
        if isinstance(kw.get("history_lags"), list):
            kw["history_lags"] = tuple(kw["history_lags"])
        try:
            return cls(**kw)
        except ValueError as exc:
            raise ValueError(f"{where}: {exc}") from None

    def settings(self) -> dict:
        """The settings as JSON-ready values."""
        return {**asdict(self), "history_lags": list(self.history_lags)}

    @property
    def task(self) -> str:
        """The task this pipeline's observation belongs to (``crash`` or ``ride-crash``)."""
        return task_of(self.observe)

    @property
    def obs_shape(self) -> tuple[int]:
        return (observation_size(self.observe) * (1 + len(self.history_lags)),)

    def wrap(self, venv, stats: ObsStats | None = None):
        """The training stack around an SB3 vec env (``crashseat_env.make_sb3_vec_env``); ``stats`` resumes
        the normalisation where a saved model left it."""
        from stable_baselines3.common.vec_env import VecNormalize

        from .wrappers import ActionRepeat, CubicAction, History, RelativeAction

        got = tuple(venv.observation_space.shape)
        if got != (observation_size(self.observe),):
            raise ValueError(f"observe {self.observe!r} reads {observation_size(self.observe)} values, but the env "
                             f"gives observations of shape {got} (the task's env and observe must agree)")
        if self.action_mapping == "relative":
            venv = RelativeAction(venv)
        elif self.action_mapping == "cubic":
            venv = CubicAction(venv)
        if self.action_repeat > 1:
            venv = ActionRepeat(venv, self.action_repeat)
        if self.history_lags:
            venv = History(venv, self.history_lags)
        if self.normalize_obs:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=self.clip_obs)
            if stats is not None:
                stats.apply(venv)
        return venv

    def policy(self, model, stats: ObsStats | None = None, name: str = "sb3") -> "SB3Policy":
        """The evaluation adapter: ``model`` as a :class:`crashseat_env.evaluation.policy.Policy` through this pipeline.
        ``stats`` default to the model's own ``VecNormalize`` when it has one (a model in training)."""
        from stable_baselines3.common.vec_env import VecNormalize

        env = model.get_env() if hasattr(model, "get_env") else None
        if stats is None and isinstance(env, VecNormalize):
            stats = ObsStats.of(env)
        if self.normalize_obs and stats is None:
            raise ValueError(f"policy {name!r} was trained with normalised observations and needs its statistics")
        clip, eps = (stats.clip_obs, stats.epsilon) if stats is not None else (self.clip_obs, 1e-8)
        return SB3Policy(model, stats, clip, eps, name=name, action_repeat=self.action_repeat,
                         observe=self.observe, history_lags=self.history_lags, action_mapping=self.action_mapping)

    def save(self, model, path, extra: dict | None = None) -> None:
        """Save ``model`` as a unit at ``path`` (.zip): the model, its statistics (from its ``VecNormalize``)
        and, last, the manifest (with ``extra`` fields, e.g. the selection score)."""
        from stable_baselines3.common.vec_env import VecNormalize

        path = Path(path)
        atomic_write(path, lambda tmp: model.save(tmp), suffix=".zip")
        stats = None
        if self.normalize_obs:
            env = model.get_env()
            if not isinstance(env, VecNormalize):
                raise ValueError("a pipeline with normalize_obs saves the statistics of the model's VecNormalize")
            stats = stats_path(path)
            ObsStats.of(env).write(stats)
        _write_manifest(path, self, stats, extra or {})


#: The manifest keys that decide what a unit's model does: each is digested in the manifest's ``settings_sha256``.
DIGESTED_KEYS = ("observe", "action_mapping", "action_repeat", "history_lags", "normalize_obs", "clip_obs",
                 "obs_stats", "sha256", "task", "env_id")
_MANIFEST_KEYS = DIGESTED_KEYS + ("settings_sha256",)
#: Where the shipped models live: their manifests must carry ``settings_sha256``.
SHIPPED_FOLDER = Path(__file__).resolve().parent / "pretrained"


def settings_digests(manifest: dict) -> dict:
    """The SHA-256 of the canonical JSON of each of a manifest's :data:`DIGESTED_KEYS` it holds."""
    return {key: hashlib.sha256(json.dumps(manifest[key], sort_keys=True, separators=(",", ":")).encode()).hexdigest()
            for key in DIGESTED_KEYS if key in manifest}


def _is_shipped(model_path: Path) -> bool:
    return SHIPPED_FOLDER in Path(model_path).resolve().parents


def check_settings_digest(manifest: dict, side: Path, model_path: Path) -> None:
    """Refuse a manifest whose settings differ from its ``settings_sha256`` (``ValueError`` naming the file and
    each setting edited, added or removed since the save).  A manifest without the digest (saved before it
    existed) loads with a one-line note saying how to add it, except a shipped model's, which is refused."""
    stored = manifest.get("settings_sha256")
    if stored is None:
        if not manifest:
            return              # no manifest at all: the old loading rules (module docstring)
        if _is_shipped(model_path):
            raise ValueError(f"shipped model settings {str(side)!r} carry no settings_sha256; refusing to load them "
                             "(reinstall the package)")
        print(f"note: model settings {str(side)!r} carry no settings_sha256 (saved before manifests digested their "
              f"settings), so their settings are not checked; add it once with: python -m crashseat_env.agents "
              f"seal {model_path}", file=sys.stderr)
        return
    if not isinstance(stored, dict):
        raise ValueError(f"model settings {str(side)!r}: settings_sha256 must be a table of digests, got {stored!r}")
    now = settings_digests(manifest)
    changed = [f"{key} {'removed' if key not in now else 'added' if key not in stored else 'edited'}"
               for key in DIGESTED_KEYS + tuple(sorted(set(stored) - set(DIGESTED_KEYS)))
               if stored.get(key) != now.get(key)]
    if changed:
        raise ValueError(f"model settings {str(side)!r} do not match their settings_sha256: {', '.join(changed)} "
                         "since the unit was saved; refusing to load the unit (restore the manifest, or save the "
                         "model again)")


def _write_manifest(model_path: Path, pipeline: ControlPipeline, stats: Path | None, extra: dict) -> None:
    files = {model_path.name: sha256(model_path)}
    if stats is not None:
        files[stats.name] = sha256(stats)
    manifest = {**pipeline.settings(), "obs_stats": stats.name if stats is not None else None, "sha256": files,
                "task": pipeline.task, "env_id": TASK_ENV_IDS[pipeline.task], **extra}
    manifest["settings_sha256"] = settings_digests(manifest)
    atomic_write_text(settings_path(model_path), json.dumps(manifest) + "\n")


def seal_manifest(model_path) -> Path:
    """Add ``settings_sha256`` to the manifest of a model saved before manifests carried it, after checking that
    its files match the manifest's hashes; the model and statistics files are not touched.  A manifest that
    already carries a digest must match it (an edited one is refused, not re-sealed).  Returns the manifest."""
    model_path = Path(model_path)
    side = settings_path(model_path)
    if not side.is_file():
        raise ValueError(f"model {str(model_path)!r} has no manifest {str(side)!r} to seal")
    manifest = _read_json(side)
    if "settings_sha256" in manifest:
        check_settings_digest(manifest, side, model_path)
    ControlPipeline.from_settings(manifest, where=f"model settings {str(side)!r}")
    _check_files(model_path, manifest, side)
    if model_path.name not in (manifest.get("sha256") or {}):
        raise ValueError(f"model settings {str(side)!r} hold no SHA-256 of {model_path.name!r}; save the model again")
    manifest["settings_sha256"] = settings_digests(manifest)
    atomic_write_text(side, json.dumps(manifest) + "\n")
    return side


def _check_files(model_path: Path, manifest: dict, side: Path, stats=None) -> None:
    """Every file the manifest hashes must match it (the statistics, when replaced by ``stats`` or missing, are
    dealt with by :func:`read_unit`)."""
    for name, digest in (manifest.get("sha256") or {}).items():
        f = model_path.parent / name
        if name == manifest.get("obs_stats") and (stats is not None or not f.is_file()):
            continue        # replaced by ``stats``, or missing: said by read_unit
        if not f.is_file() or sha256(f) != digest:
            raise ValueError(f"{str(f)!r} does not match its manifest {str(side)!r} ("
                             f"{'missing' if not f.is_file() else 'SHA-256 differs'}): an interrupted save, or files "
                             "of different saves; refusing to load the unit")


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"model settings {str(path)!r} could not be read: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"model settings {str(path)!r} could not be read: expected a JSON object, got {data!r}")
    return data


def check_env_version(manifest: dict, where: str, allow_other_env: bool = False) -> None:
    """A model whose manifest names another version of the task than this package's (:data:`ENV_ID`; for a
    ride-crash model, by its ``task`` or ``observe``, :data:`RIDE_ENV_ID`) is refused: what it saw or was scored
    on has changed since (the env's version history says how).  ``allow_other_env`` loads it anyway, for a
    deliberate comparison across versions.  A manifest without ``env_id`` (saved before manifests recorded it)
    is not checked, and one of an earlier version with the same observation, action and physics
    (:attr:`crashseat_env.tasks.registry.Task.compatible_env_ids`: only its episodes or scoring changed) loads."""
    trained = manifest.get("env_id")
    task = manifest.get("task") or task_of(manifest.get("observe", "basic"))
    expected = TASK_ENV_IDS.get(task, ENV_ID)
    spec = tasks.TASKS.get(task, tasks.CRASH)
    if trained is None or trained == expected or allow_other_env or trained in spec.compatible_env_ids:
        return
    history = "env.CrashSeatVectorEnv" if spec.starts_at_impact else "ride_env.CrashSeatRideVectorEnv"
    raise ValueError(f"{where} was trained on {trained}, but this is {expected} (see the version history in "
                     f"crashseat_env.{history}): retrain it, or pass allow_other_env=True to compare "
                     "across versions on purpose")


def read_unit(model_path, stats=None, allow_pickle: bool = False,
              allow_other_env: bool = False) -> tuple[ControlPipeline, ObsStats | None, dict]:
    """The pipeline, the normalisation statistics (or None) and the manifest of a saved model.

    Which statistics: ``stats`` if given (a plain ``.json``; a ``.pkl`` only with ``allow_pickle``); else the
    file the manifest names, which must exist when the manifest says the model was trained with normalisation
    (a ``ValueError`` names the missing file); else, for a model saved before manifests, ``<stem>.obs_stats.json``
    beside it, else none.  An old ``vecnormalize.pkl`` beside such a model is read only with ``allow_pickle``
    (it runs pickle): without it, it is an error saying how to convert it once.  Files the manifest hashes must
    match it, and its settings their ``settings_sha256`` (:func:`check_settings_digest`: a manifest without one
    loads with a note, a shipped one is refused).
    """
    model_path = Path(model_path)
    side = settings_path(model_path)
    manifest = _read_json(side) if side.is_file() else {}
    check_env_version(manifest, f"model {str(model_path)!r}", allow_other_env)
    pipeline = ControlPipeline.from_settings(manifest, where=f"model settings {str(side)!r}")
    _check_files(model_path, manifest, side, stats)
    check_settings_digest(manifest, side, model_path)
    if stats is not None:
        stats = Path(stats)
        if stats.suffix == ".pkl":
            if not allow_pickle:
                raise ValueError(f"normalisation statistics {str(stats)!r} are a pickle, which runs code when read; "
                                 "pass allow_pickle=True for a file you trust, or convert it once: "
                                 f"python -m crashseat_env.agents convert-pickle {stats}")
            loaded = read_vecnormalize_pickle(stats)
        else:
            loaded = ObsStats.read(stats)
    elif manifest.get("normalize_obs") is True:
        named = manifest.get("obs_stats")
        where = model_path.parent / named if isinstance(named, str) else stats_path(model_path)
        if not where.is_file():
            raise ValueError(f"model {str(model_path)!r} was trained with normalised observations but its statistics "
                             f"{str(where)!r} are missing (copy them with the model)")
        loaded = ObsStats.read(where)
    elif "normalize_obs" in manifest:
        loaded = None
    elif stats_path(model_path).is_file():
        loaded = ObsStats.read(stats_path(model_path))
    else:
        legacy = next((p for p in legacy_stats_paths(model_path) if p.is_file()), None)
        if legacy is None:
            loaded = None
        elif allow_pickle:
            loaded = read_vecnormalize_pickle(legacy)
        else:
            raise ValueError(f"model {str(model_path)!r} has its normalisation statistics only as a pickle, "
                             f"{str(legacy)!r}, which runs code when read; convert it once (for a file you trust): "
                             f"python -m crashseat_env.agents convert-pickle {legacy}, or call "
                             "load_sb3_policy(..., allow_pickle=True)")
    if loaded is not None:
        pipeline.normalize_obs, pipeline.clip_obs = True, loaded.clip_obs
    return pipeline, loaded, manifest


def copy_unit(src, dest, extra: dict | None = None) -> None:
    """Copy the saved unit of model ``src`` to model path ``dest`` (another stem or folder): the model, its
    statistics and, last, a manifest naming the copies (with ``extra`` fields).  The source must match its
    manifest; an old pickle of statistics at ``dest`` is removed, so nothing stale stays beside the copy."""
    src, dest = Path(src), Path(dest)
    pipeline, stats, manifest = read_unit(src)
    atomic_write_bytes(dest, src.read_bytes())
    if stats is not None:
        stats.write(stats_path(dest))
    legacy = dest.with_suffix(".vecnormalize.pkl")
    if legacy.is_file():
        legacy.unlink()
    keep = {k: v for k, v in manifest.items() if k not in _MANIFEST_KEYS}
    _write_manifest(dest, pipeline, stats_path(dest) if stats is not None else None, {**keep, **(extra or {})})


# ----------------------------------------------------------------------------- the evaluation adapter
class SB3Policy(Policy):
    """Deterministic actions of an SB3 model through its pipeline, mapped to newtons for the evaluation env.

    Built by :meth:`ControlPipeline.policy`; the stages are the training wrappers' (the same
    :class:`~crashseat_env.agents.wrappers.ObsHistory`, reference force and normalisation), applied per system
    with each system's own clock for the action repeat.
    """

    uses_scenario = False
    absorber = "mrea"

    def __init__(self, model, obs_rms=None, clip_obs: float = 10.0, epsilon: float = 1e-8, name: str = "sb3",
                 action_repeat: int = 1, observe: str = "basic", history_lags=(), action_mapping: str = "absolute"):
        self.model = model
        self.observe = observe
        self.action_repeat = int(action_repeat)
        self.history_lags = check_history_lags(list(history_lags))
        self._history = ObsHistory(self.history_lags) if self.history_lags else None
        if action_mapping not in ACTION_MAPPINGS:
            raise ValueError(f"action_mapping must be one of {ACTION_MAPPINGS}, got {action_mapping!r}")
        self.action_mapping = action_mapping
        self._reference = None
        self._held = None
        self.obs_rms = obs_rms
        self.clip_obs, self.epsilon = clip_obs, epsilon
        self.name = name
        low = float(np.asarray(model.action_space.low).ravel()[0])
        high = float(np.asarray(model.action_space.high).ravel()[0])
        self.normalized = (low, high) == (-1.0, 1.0)
        if action_mapping == "cubic" and not self.normalized:
            raise ValueError(f"action_mapping 'cubic' maps a normalised action in [-1, 1]; policy {name!r} has "
                             f"action bounds [{low}, {high}]")

    def reset(self, scenario) -> None:
        self._held = None       # the next act() starts the episode: history and reference force too

    def act(self, obs, scenario):
        """The model's deterministic command; with ``action_repeat`` k it is re-decided only on steps
        0, k, 2k, ... of each system's episode (its clock in ``scenario``) and held in between.  With
        ``history_lags`` the model sees each system's observations of those earlier decisions too."""
        obs = np.asarray(obs)
        n = len(obs)
        if self.action_repeat == 1:
            decide = np.ones(n, dtype=bool)
        else:
            step = np.rint(np.asarray(scenario.t_s) / scenario.dt).astype(np.int64)
            decide = np.broadcast_to(step % self.action_repeat == 0, (n,)).copy()
        if self._held is None or self._held.shape != (n,):
            decide[:] = True
            self._held = np.zeros(n)
            if self.action_mapping == "relative":
                self._reference = reference_force_N(obs)
            if self._history is not None:
                self._history.start(obs)
        elif self._history is not None:
            self._history.push(obs, decide)
        if decide.any():    # the model runs only on steps where some system re-decides
            x = obs if self._history is None else self._history.stacked()
            self._held[decide] = self._decide(x)[decide]
        return self._held.copy()

    def act_action(self, obs, scenario):
        """:meth:`act` as the env's normalised action in [-1, 1] (shape (N, 1)), for stepping a
        ``CrashSeatVectorEnv`` with its default ``action_space="normalized"`` directly."""
        return force_to_action(self.act(obs, scenario)).reshape(-1, 1).astype(np.float32)

    def _decide(self, obs):
        x = np.asarray(obs, dtype=np.float32)
        if self.obs_rms is not None:
            x = np.clip((x - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon), -self.clip_obs,
                        self.clip_obs).astype(np.float32)
        action, _ = self.model.predict(x, deterministic=True)
        a = np.asarray(action, dtype=np.float64).reshape(len(x), -1)[:, 0]
        if self.action_mapping == "relative":
            return relative_force_N(a, self._reference)
        if self.action_mapping == "cubic":
            return cubic_force_N(a)
        if self.normalized:
            return action_to_force_N(a)
        return np.clip(a, 0.0, MR_MAX_FORCE_N)
