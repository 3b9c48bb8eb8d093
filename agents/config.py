"""The configuration of a ``train.py`` run: one typed schema, validated in one place.

This module owns :class:`TrainConfig`: every key a run's config file (TOML or JSON) or command line may set,
its default, and its check.  The config stores its keys in five sections, one dataclass each
(:data:`SECTION_TYPES`: ``env``, ``model``, ``selection``, ``imitation``, ``run``), and code reads a key through its
section (``config.env.num_envs``, ``config.model.algo``).  Its faces stay flat: the command line's flags, sweep
specs, a run's config.json (:meth:`TrainConfig.to_dict`) and :data:`DEFAULT_CONFIG`; :meth:`TrainConfig.from_flat`
builds a config from flat keys, and :meth:`TrainConfig.from_dict` from a table that gives them flat or in their
sections (``[env]``, ``[model]``, ...).  Both refuse unknown keys, and ``__post_init__`` refuses a value of the
wrong type or outside its range with a one-line ``ValueError`` naming the key and the value (train.py prints it
and stops before anything runs).  A config also knows the env it trains on (:meth:`TrainConfig.env_kwargs`) and
the control pipeline of its model (:attr:`TrainConfig.pipeline`).
``task`` picks the env: ``crash`` (CrashSeat-v1, the default) or ``ride-crash`` (CrashSeatRide-v1: its
:class:`~crashseat_env.tasks.ride_task.RideConfig`, the ``ride`` observation, the ``ride`` reward weight and the
ride keys ``segment_s``, ``crash_probability`` and ``ride_env``).
"""
from __future__ import annotations

import inspect
import math
from dataclasses import asdict, dataclass, field, fields

from crashseat_env.tasks import registry as tasks
from crashseat_env.tasks.config import EnvConfig
from crashseat_env.tasks.scenarios import DEFAULT_RANDOMIZATION, RANDOMIZE_SAMPLINGS

from .hyperparams import ALGORITHMS, hyperparams
from .pipeline import ControlPipeline
from .selection import SELECT_BY

#: The tasks a run trains on (crashseat_env.tasks.registry.TASKS): the crash task (CrashSeat-v1) or the ride-and-crash
#: task (CrashSeatRide-v1).
TASKS = tuple(tasks.TASKS)
#: The observation each task's default ``observe`` follows (its env's default).
TASK_OBSERVE = {name: t.default_observe for name, t in tasks.TASKS.items()}
#: The RideConfig arguments a ride-crash run may set in its ``ride_env`` table (besides segment_s and
#: crash_probability, which are config keys of their own).
RIDE_ENV_KEYS = ("crash_time_range_s", "ride_settle_s", "vibration", "suspension_stiffness_N_per_m",
                 "suspension_travel_m", "suspension_preload_fraction", "device")
#: The keys of the five training ranges (uniform per episode, or arcsine with ``range_sampling``).
RANGE_KEYS = ("occupant_mass_kg", "dv_ftps", "peak_g", "equipment_kg", "mr_lag_s")
#: Keys that change how a run is computed, not what it computes: a resumed run may set them anew.
RUNTIME_KEYS = ("background_workers",)
#: torch.set_num_threads beyond this hangs or crashes; the networks are small (docs/TRAINING_STUDY.md).
MAX_TORCH_THREADS = 256
#: The largest seed: NumPy's global seed (set by SB3) is a 32-bit number.
MAX_SEED = 2 ** 32 - 1
#: Upper bound of a reward weight: beyond it an episode's return overflows to -inf.
MAX_REWARD_WEIGHT = 1000.0

#: Numeric SB3 arguments of algo_kwargs and their accepted ranges: (integer?, low, high, low excluded?).
ALGO_NUMBERS = {
    "learning_rate": (False, 0.0, 1.0, True), "gamma": (False, 0.0, 1.0, True), "gae_lambda": (False, 0.0, 1.0, False),
    "clip_range": (False, 0.0, 10.0, True), "clip_range_vf": (False, 0.0, 10.0, True),
    "vf_coef": (False, 0.0, 1e3, False), "max_grad_norm": (False, 0.0, 1e6, True), "target_kl": (False, 0.0, 1e3, True),
    "tau": (False, 0.0, 1.0, True), "target_policy_noise": (False, 0.0, 10.0, False),
    "target_noise_clip": (False, 0.0, 10.0, False),
    "n_steps": (True, 1, 10 ** 7, False), "batch_size": (True, 1, 10 ** 8, False), "n_epochs": (True, 1, 10 ** 4, False),
    "buffer_size": (True, 1, 10 ** 9, False), "learning_starts": (True, 0, 10 ** 12, False),
    "train_freq": (True, 1, 10 ** 7, False), "gradient_steps": (True, -1, 10 ** 5, False),
    "policy_delay": (True, 1, 10 ** 4, False), "sde_sample_freq": (True, -1, 10 ** 7, False),
}
#: Numeric policy_kwargs and their ranges (as ALGO_NUMBERS).
POLICY_NUMBERS = {"log_std_init": (False, -10.0, 2.0, False)}


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _integer(key: str, v, low: int, high: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        kind = "non-negative" if low == 0 else "positive" if low == 1 else f"from {low}"
        raise ValueError(f"config {key} must be a {kind} integer up to {high}, got {v!r}")
    return v


def _number(key: str, v, low: float, high: float, low_open: bool = False) -> float:
    if not _is_number(v) or v < low or v > high or (low_open and v == low):
        raise ValueError(f"config {key} must be a number in {'(' if low_open else '['}{low:g}, {high:g}], got {v!r}")
    return float(v)


def _choice(key: str, v, options) -> str:
    if v not in options or not isinstance(v, str):
        raise ValueError(f"config {key} must be one of {', '.join(options)}, got {v!r}")
    return v


def _pair(key: str, v) -> list[float]:
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(_is_number(x) for x in v)):
        raise ValueError(f"config {key} must be a [low, high] pair of numbers, got {v!r}")
    return [float(v[0]), float(v[1])]


def _table(key: str, v) -> dict:
    if not isinstance(v, dict) or not all(isinstance(k, str) for k in v):
        raise ValueError(f"config {key} must be a table of arguments, got {v!r}")
    return dict(v)


def _in_range(key: str, v, spec) -> None:
    integer, low, high, low_open = spec
    if integer:
        _integer(key, v, low, high)
    else:
        _number(key, v, low, high, low_open)


def _unknown_arguments(what: str, given: dict, fn, ignore: set, algo: str) -> None:
    valid = set(inspect.signature(fn).parameters) - ignore - {"self"}
    unknown = sorted(set(given) - valid)
    if unknown:
        raise ValueError(f"unknown {what} {unknown} for {algo}; valid: {', '.join(sorted(valid))}")


# ----------------------------------------------------------------------------- the sections
@dataclass
class EnvSection:
    """``[env]``: what the run trains on (the task, its batched simulator, the training ranges, noise and reward)."""

    task: str = "crash"                 # crash (CrashSeat-v1) | ride-crash (CrashSeatRide-v1: flight, maybe a crash)
    num_envs: int = 256                 # systems in the one batched simulator (rollouts of 256 x 128 steps)
    # training ranges (per episode): the env's randomize=True ranges, scenarios.DEFAULT_RANDOMIZATION
    occupant_mass_kg: list = field(default_factory=lambda: list(DEFAULT_RANDOMIZATION["occupant_mass_kg"]))
    dv_ftps: list = field(default_factory=lambda: list(DEFAULT_RANDOMIZATION["dv_ftps"]))
    peak_g: list = field(default_factory=lambda: list(DEFAULT_RANDOMIZATION["peak_g"]))
    equipment_kg: list = field(default_factory=lambda: list(DEFAULT_RANDOMIZATION["equipment_kg"]))
    range_sampling: str = "uniform"     # uniform | arcsine (draws the ends of every range more often)
    mr_lag_s: list = field(default_factory=lambda: [0.0, 0.0])   # e.g. [0.0, 0.02] for robustness training
    sensor_noise_std: float = 0.0       # scaled observation units
    reward_weights: dict | None = None  # any of crashseat_env.tasks.task.RewardWeights (None: the task's defaults)
    # ride-crash only (crashseat_env.tasks.ride_task.RideConfig; None / empty: its defaults)
    segment_s: float | None = None      # flight segment (episode) length, s (RideConfig: 3.0)
    crash_probability: float | None = None   # chance a segment ends in a crash (RideConfig: 0.5)
    ride_env: dict = field(default_factory=dict)   # other RideConfig arguments (RIDE_ENV_KEYS)


@dataclass
class ModelSection:
    """``[model]``: what the run trains and how (the algorithm, its network and arguments, the control pipeline
    saved with the model) and on which device."""

    algo: str = "ppo"                   # ppo | sac | td3
    total_timesteps: int = 6_000_000    # decisions over all systems (x action_repeat = system-steps of 1 ms)
    net: list = field(default_factory=lambda: [64, 64])   # hidden layers of policy and value networks
    lr_schedule: str = "constant"       # constant | linear (learning rate decays linearly to 0 over the budget)
    log_std_schedule: list | None = None   # PPO: [start, end] log std of the action noise, linear over the budget
    initial_action_mean: float | None = None   # PPO: the fresh policy's mean action (its action_net bias; None:
    #                                     SB3's, ~0 = 7.5 kN); ride-crash wants -1 or below: 0 N, soft in flight
    algo_kwargs: dict = field(default_factory=dict)    # overrides of agents/hyperparams.py (e.g. gamma, use_sde)
    policy_kwargs: dict = field(default_factory=dict)  # extra policy arguments (e.g. log_std_init); not net_arch
    # the control pipeline (agents/pipeline.py)
    observe: str | None = None          # crash task: basic (what a seat senses, its default) | stopping
    #                                     (+ stop deceleration) | full (+ body); ride-crash: ride (12 values)
    action_mapping: str = "absolute"    # absolute (action spans 0-15 kN) | relative (scales a reference force)
    #                                     | cubic (15 kN * ((a + 1) / 2)^3: fine near 0 N, the ride band)
    action_repeat: int = 1              # control steps each decision is held for (1 = decide every 1 ms)
    history_lags: list = field(default_factory=lambda: [2, 5, 10, 20])  # also the observations this many
    #                                     decisions ago ([] = memoryless)
    normalize_obs: bool = True          # VecNormalize on observations (statistics saved with the model)
    device: str = "cpu"                 # cpu | cuda | auto
    torch_threads: int = 1              # small MLPs train fastest on one thread (docs/TRAINING_STUDY.md)


@dataclass
class SelectionSection:
    """``[selection]``: how the run's models are evaluated and the best one kept, and the final evaluation."""

    select_by: str = "validation"       # best model: validation (mean + worst peak/bound on crashes drawn from
    #                                     the training ranges) | iarv (mean peak/IARV + hits on the default grid)
    #                                     | oracle (mean of peak/bound + hit on the default grid)
    validation_scenarios: int = 48      # size of the validation set of select_by validation (agents/selection.py)
    eval_condition: str = "training"    # grid evaluations: training (its sensor noise, mean MR lag) | nominal
    eval_every: int = 250_000           # timesteps between the evaluations that keep the best model (select_by)
    final_eval_grid: str = "default"    # default (presets x 4 pulses x equipment 0/20) | paper (presets, paper)
    final_eval_flight_systems: int = 105     # flight segments of 10 s in the final ride table (docs: 1053)


@dataclass
class ImitationSection:
    """``[imitation]``: the cloning warm start before RL (agents/warmstart.py)."""

    imitation_scenarios: int = 0        # > 0: clone the teacher on this many training scenarios (per round) before
    #                                     RL (PPO); ride-crash: segments, and an imitation_teacher is needed
    imitation_epochs: int = 30          # passes over those demonstrations (after each round)
    imitation_teacher: str = ""         # "": the oracle (crash task) | a causal controller reading the task's
    #                                     observation, e.g. ride-crash-switched+pretrained (agents/imitation.py)
    imitation_rounds: int = 1           # with a teacher: DAgger rounds (1: the teacher flies; later: the clone
    #                                     flies, the teacher labels)


@dataclass
class RunSection:
    """``[run]``: where and how the run runs (its seed, folder, checkpoints and worker processes)."""

    seed: int = 0
    out: str = "runs"                   # parent folder of run directories
    name: str | None = None             # run directory name (default: <algo>-seed<seed>)
    checkpoint_every: int = 250_000
    keep_checkpoints: bool = False      # also keep every checkpoint as checkpoints/step<N>.zip
    background_workers: int = 1         # processes that solve the oracle bounds and the final table's baselines
    #                                     while the policy trains (0: in the main process; agents/prefetch.py)


#: The sections of a config and their types: TrainConfig's fields, a config file's tables (e.g. ``[env]``) or
#: JSON objects.  A config file may give a key in its section or at the top level (the flat names of config.json,
#: the command line's flags and sweep specs), not both.
SECTION_TYPES = {"env": EnvSection, "model": ModelSection, "selection": SelectionSection,
                 "imitation": ImitationSection, "run": RunSection}
#: The keys of each section, each key in one.
SECTIONS = {name: tuple(f.name for f in fields(section_type)) for name, section_type in SECTION_TYPES.items()}
_SECTION_OF = {key: name for name, keys in SECTIONS.items() for key in keys}
#: The order of the flat keys (config.json, DEFAULT_CONFIG): that of the flat config before it had sections, so a
#: run's config.json keeps its bytes.
FLAT_KEY_ORDER = ("task", "algo", "num_envs", "total_timesteps", "seed", "occupant_mass_kg", "dv_ftps", "peak_g",
                  "equipment_kg", "range_sampling", "mr_lag_s", "sensor_noise_std", "reward_weights", "action_repeat",
                  "normalize_obs", "observe", "action_mapping", "history_lags", "net", "lr_schedule",
                  "log_std_schedule", "initial_action_mean", "algo_kwargs", "policy_kwargs", "select_by",
                  "validation_scenarios", "eval_condition", "imitation_scenarios", "imitation_epochs",
                  "imitation_teacher", "imitation_rounds", "eval_every", "checkpoint_every", "keep_checkpoints",
                  "final_eval_grid", "out", "name", "device", "segment_s", "crash_probability", "ride_env",
                  "final_eval_flight_systems", "torch_threads", "background_workers")


def flatten_sections(data, where: str = "config") -> dict:
    """A config table with its sections (:data:`SECTIONS`) opened into flat keys.  A section that is not a
    table, a key in the wrong section, and a key given both in its section and at the top level are errors
    naming the key and ``where``; unknown keys pass through (``TrainConfig.from_dict`` names them)."""
    if not isinstance(data, dict):
        raise ValueError(f"{where} must hold a table of config keys, got {data!r}")
    flat = {key: value for key, value in data.items() if key not in SECTIONS}
    for name in SECTIONS:
        if name not in data:
            continue
        table = data[name]
        if not isinstance(table, dict):
            raise ValueError(f"{where}: [{name}] must be a table of config keys, got {table!r}")
        for key, value in table.items():
            if _SECTION_OF.get(key) != name:
                home = f"belongs in [{_SECTION_OF[key]}]" if key in _SECTION_OF else "is not a config key"
                raise ValueError(f"{where}: {name}.{key}: {key!r} {home}; [{name}] takes "
                                 f"{', '.join(SECTIONS[name])}")
            if key in flat:
                raise ValueError(f"{where}: {key!r} is given twice, at the top level and in [{name}]")
            flat[key] = value
    return flat


# ----------------------------------------------------------------------------- the config
@dataclass
class TrainConfig:
    """A train.py run, in its sections (:data:`SECTION_TYPES`): read a key as ``config.env.num_envs``.  Build one
    from flat keys with :meth:`from_flat` or from a config table with :meth:`from_dict`.  The defaults are
    train.py's; agents/hyperparams.py has each algorithm's own."""

    env: EnvSection = field(default_factory=EnvSection)
    model: ModelSection = field(default_factory=ModelSection)
    selection: SelectionSection = field(default_factory=SelectionSection)
    imitation: ImitationSection = field(default_factory=ImitationSection)
    run: RunSection = field(default_factory=RunSection)

    @property
    def task_spec(self) -> tasks.Task:
        """The run's task as a value (:data:`crashseat_env.tasks.registry.TASKS`)."""
        return tasks.get(self.env.task)

    def __post_init__(self):
        for name, section_type in SECTION_TYPES.items():
            if not isinstance(getattr(self, name), section_type):
                raise ValueError(f"config {name} must be of type {section_type.__name__}, got {getattr(self, name)!r}")
        env, model, selection, imitation, run = self.env, self.model, self.selection, self.imitation, self.run
        _choice("task", env.task, TASKS)
        self._check_task_keys()
        _choice("algo", model.algo, ALGORITHMS)
        big = 10 ** 12
        for section, key, low, high in (
                (env, "num_envs", 1, 100_000), (model, "total_timesteps", 1, big), (run, "seed", 0, MAX_SEED),
                (selection, "eval_every", 1, big), (run, "checkpoint_every", 1, big),
                (model, "torch_threads", 1, MAX_TORCH_THREADS), (imitation, "imitation_scenarios", 0, 100_000),
                (imitation, "imitation_epochs", 1, 100_000), (imitation, "imitation_rounds", 1, 1000),
                (selection, "validation_scenarios", 1, 100_000),
                (selection, "final_eval_flight_systems", 1, 100_000), (run, "background_workers", 0, 8)):
            _integer(key, getattr(section, key), low, high)
        if not isinstance(imitation.imitation_teacher, str):
            raise ValueError(f"config imitation_teacher must be a policy name (or \"\" for the oracle), got "
                             f"{imitation.imitation_teacher!r}")
        imitation.imitation_teacher = imitation.imitation_teacher.strip()
        if imitation.imitation_teacher == "oracle":
            imitation.imitation_teacher = ""
        teacher, scenarios = imitation.imitation_teacher, imitation.imitation_scenarios
        if scenarios and not teacher and not self.task_spec.starts_at_impact:
            raise ValueError(f"config imitation_scenarios without imitation_teacher clones the crash task's oracle; "
                             f"task {env.task!r} needs an imitation_teacher (e.g. ride-crash-switched+pretrained), "
                             f"got imitation_scenarios {scenarios!r}")
        if scenarios and not teacher and model.action_mapping == "cubic":
            raise ValueError("config imitation_scenarios clones the oracle's commands as absolute or relative actions; "
                             "action_mapping 'cubic' takes none (set it to 0) or an imitation_teacher")
        if scenarios and teacher and model.action_mapping == "relative":
            raise ValueError(f"config imitation_teacher {teacher!r} is cloned as absolute or cubic actions; "
                             "action_mapping 'relative' takes the oracle only (imitation_teacher \"\")")
        if imitation.imitation_rounds > 1 and not teacher:
            raise ValueError(f"config imitation_rounds > 1 (DAgger) needs an imitation_teacher that labels the clone's "
                             f"states; the oracle plans once per crash, got imitation_rounds "
                             f"{imitation.imitation_rounds!r}")
        if scenarios and (model.algo != "ppo" or model.action_repeat != 1):
            raise ValueError("config imitation_scenarios needs algo ppo and action_repeat 1 (it clones the teacher's "
                             f"1 ms commands into a PPO policy), got algo {model.algo!r}, action_repeat "
                             f"{model.action_repeat!r}")
        for key in RANGE_KEYS:
            setattr(env, key, _pair(key, getattr(env, key)))
        if not _is_number(env.sensor_noise_std) or env.sensor_noise_std < 0:
            raise ValueError(f"config sensor_noise_std must be a non-negative number, got {env.sensor_noise_std!r}")
        env.sensor_noise_std = float(env.sensor_noise_std)
        weights_type = self.task_spec.weights_type
        if env.reward_weights is None:     # the task's own defaults, the env's, written out for the record
            env.reward_weights = asdict(weights_type())
        if not isinstance(env.reward_weights, dict):
            raise ValueError(f"config reward_weights must be a table of weights, got {env.reward_weights!r}")
        for key, v in env.reward_weights.items():
            _number(f"reward_weights.{key}", v, 0.0, MAX_REWARD_WEIGHT)
        if "ride" in env.reward_weights and "ride" not in {f.name for f in fields(weights_type)}:
            raise ValueError("config reward_weights.ride weighs the ride-crash task's flight; set task = 'ride-crash'")
        weights_type.from_dict(env.reward_weights)  # names
        for section, key in ((model, "normalize_obs"), (run, "keep_checkpoints")):
            if not isinstance(getattr(section, key), bool):
                raise ValueError(f"config {key} must be true or false, got {getattr(section, key)!r}")
        try:
            pipeline = self.pipeline
        except ValueError as exc:
            raise ValueError(f"config {exc}") from None
        model.history_lags = list(pipeline.history_lags)
        if not (isinstance(model.net, (list, tuple)) and model.net and all(
                isinstance(x, int) and not isinstance(x, bool) and 1 <= x <= 65536 for x in model.net)):
            raise ValueError(f"config net must be a list of positive layer sizes, got {model.net!r}")
        model.net = list(model.net)
        _choice("lr_schedule", model.lr_schedule, ("constant", "linear"))
        model.algo_kwargs = _table("algo_kwargs", model.algo_kwargs)
        model.policy_kwargs = _table("policy_kwargs", model.policy_kwargs)
        self._check_sb3_arguments()
        if model.log_std_schedule is not None:
            s = model.log_std_schedule
            if not (isinstance(s, (list, tuple)) and len(s) == 2 and all(_is_number(x) and -10 <= x <= 2 for x in s)):
                raise ValueError(f"config log_std_schedule must be a [start, end] pair of numbers in [-10, 2], "
                                 f"got {s!r}")
            if model.algo != "ppo" or model.algo_kwargs.get("use_sde"):
                raise ValueError("config log_std_schedule applies to PPO without gSDE only")
            model.log_std_schedule = [float(s[0]), float(s[1])]
        if model.initial_action_mean is not None:
            _number("initial_action_mean", model.initial_action_mean, -3.0, 3.0)
            if model.algo != "ppo":
                raise ValueError(f"config initial_action_mean applies to PPO only, got algo {model.algo!r}")
            model.initial_action_mean = float(model.initial_action_mean)
        _choice("select_by", selection.select_by, SELECT_BY)
        if not self.task_spec.starts_at_impact and selection.select_by != "validation":
            raise ValueError(f"config select_by must be 'validation' for task ride-crash (the mean return on "
                             f"validation segments; the crash grids of iarv / oracle do not apply), got "
                             f"{selection.select_by!r}")
        _choice("range_sampling", env.range_sampling, RANDOMIZE_SAMPLINGS)
        if selection.eval_condition not in ("training", "nominal"):
            raise ValueError(f"config eval_condition must be 'training' or 'nominal', got "
                             f"{selection.eval_condition!r}")
        if selection.final_eval_grid not in ("default", "paper"):
            raise ValueError(f"config final_eval_grid must be 'default' or 'paper', got "
                             f"{selection.final_eval_grid!r}")
        _choice("device", model.device, ("cpu", "cuda", "auto"))
        if not isinstance(run.out, str) or not run.out:
            raise ValueError(f"config out must be a folder path, got {run.out!r}")
        name = run.name
        if name is not None and (not isinstance(name, str) or not name or "/" in name or "\\" in name
                                 or name in (".", "..")):
            raise ValueError(f"config name must be a plain folder name (no path), got {name!r}")
        try:
            self.env_config()                   # the env's own checks, on the env this run trains in
        except ValueError as exc:
            raise ValueError(f"config {exc}") from None

    def _check_task_keys(self) -> None:
        """The default observation follows the task; the ride keys belong to the ride task only."""
        env, model = self.env, self.model
        if model.observe is None:
            model.observe = TASK_OBSERVE[env.task]
        spec = self.task_spec
        if spec.config_type is not EnvConfig:
            if model.observe not in spec.observe_modes:
                raise ValueError(f"config observe must be 'ride' for task ride-crash (basic / stopping / full are "
                                 f"the crash task's observations), got {model.observe!r}")
            if model.action_mapping == "relative":
                raise ValueError(f"config action_mapping must be 'absolute' or 'cubic' for task ride-crash (relative "
                                 f"scales a crash's reference force), got {model.action_mapping!r}")
            env.ride_env = _table("ride_env", env.ride_env)
            unknown = sorted(set(env.ride_env) - set(RIDE_ENV_KEYS))
            if unknown:
                raise ValueError(f"unknown config ride_env key(s) {unknown}; valid: {', '.join(RIDE_ENV_KEYS)}")
            for key in ("segment_s", "crash_probability"):
                v = getattr(env, key)
                if v is not None and (not _is_number(v) or v < 0):
                    raise ValueError(f"config {key} must be a non-negative number, got {v!r}")
            if env.segment_s is not None:
                env.segment_s = float(env.segment_s)
            if env.crash_probability is not None:
                env.crash_probability = float(env.crash_probability)
            return
        if model.observe in tasks.OBSERVE_MODES and tasks.for_observe(model.observe) is not spec:
            raise ValueError("config observe 'ride' is the ride-crash task's observation; set task = 'ride-crash'")
        for key in ("segment_s", "crash_probability", "ride_env"):
            if getattr(env, key):
                raise ValueError(f"config {key} applies to task ride-crash only, got {getattr(env, key)!r} with "
                                 f"task {env.task!r}")

    def _check_sb3_arguments(self) -> None:
        """Every key of algo_kwargs must be an argument of the algorithm's constructor (policy_kwargs: of its
        policy); the numeric ones must be numbers in their range.  SB3 is imported only when there is a key to
        check, so the default config (and the command line's parser) loads neither SB3 nor torch."""
        model = self.model
        if not model.algo_kwargs and not model.policy_kwargs:
            return
        import stable_baselines3 as sb3

        algo = getattr(sb3, model.algo.upper())
        _unknown_arguments("algo_kwargs", model.algo_kwargs, algo.__init__,
                           {"policy", "env", "policy_kwargs", "seed", "device", "verbose", "tensorboard_log",
                            "_init_setup_model"}, model.algo)
        defaults = hyperparams(model.algo)
        for key, value in model.algo_kwargs.items():
            if key in ALGO_NUMBERS and not (key == "target_kl" and value is None):
                _in_range(f"algo_kwargs.{key}", value, ALGO_NUMBERS[key])
            default = defaults.get(key)
            if isinstance(default, (int, float)) and not isinstance(default, bool) and not _is_number(value):
                raise ValueError(f"config algo_kwargs.{key} must be a finite number, got {value!r}")
            if key in ("use_sde", "normalize_advantage", "optimize_memory_usage") and not isinstance(value, bool):
                raise ValueError(f"config algo_kwargs.{key} must be true or false, got {value!r}")
        _unknown_arguments("policy_kwargs", model.policy_kwargs, algo.policy_aliases["MlpPolicy"].__init__,
                           {"observation_space", "action_space", "lr_schedule", "net_arch"}, model.algo)
        for key, value in model.policy_kwargs.items():
            if key in POLICY_NUMBERS:
                _in_range(f"policy_kwargs.{key}", value, POLICY_NUMBERS[key])

    # ------------------------------------------------------------------ construction and views
    @classmethod
    def from_flat(cls, **keys) -> "TrainConfig":
        """A config from flat keys (config.json's names, e.g. ``TrainConfig.from_flat(num_envs=8, seed=3)``; the
        keys not given take their defaults, unknown keys are an error naming them)."""
        return cls._from_flat(keys, "config")

    @classmethod
    def from_dict(cls, data, where: str = "config") -> "TrainConfig":
        """A config from a table of keys, flat or in their sections (:func:`flatten_sections`; unknown keys are
        an error naming them and ``where``)."""
        return cls._from_flat(flatten_sections(data, where), where)

    @classmethod
    def _from_flat(cls, keys: dict, where: str) -> "TrainConfig":
        unknown = sorted(set(keys) - set(_SECTION_OF))
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown} in {where}; valid: {', '.join(FLAT_KEY_ORDER)}")
        return cls(**{name: section_type(**{key: keys[key] for key in SECTIONS[name] if key in keys})
                      for name, section_type in SECTION_TYPES.items()})

    def to_dict(self) -> dict:
        """The config as JSON-ready values, flat (the run's config.json), in :data:`FLAT_KEY_ORDER`."""
        flat = {key: value for section in self.to_nested().values() for key, value in section.items()}
        return {key: flat[key] for key in FLAT_KEY_ORDER}

    def section(self, name: str) -> dict:
        """The keys of one section (:data:`SECTIONS`) and their values."""
        if name not in SECTIONS:
            raise ValueError(f"config section must be one of {', '.join(SECTIONS)}, got {name!r}")
        return asdict(getattr(self, name))

    def to_nested(self) -> dict:
        """The config grouped by section: what a sectioned config file holds."""
        return asdict(self)

    def resumed(self, overrides: dict, where: str = "--resume") -> "TrainConfig":
        """This (saved) run's config for a resumed segment, given the flat keys set again on the command line: a
        larger or equal ``total_timesteps`` is taken (the run trains on to it), and so is a key of
        :data:`RUNTIME_KEYS`; any other key whose value differs from the run's (``algo``, ``seed``, ``num_envs``,
        ... or a smaller budget) is a ``ValueError`` naming the flag, both values and ``where``: a resumed run
        keeps its configuration."""
        unknown = sorted(set(overrides) - set(_SECTION_OF))
        if unknown:
            raise ValueError(f"unknown config key(s) {unknown} in {where}")
        config = TrainConfig.from_dict(self.to_dict())
        for key, value in overrides.items():
            old = config.section(_SECTION_OF[key])[key]
            if key == "total_timesteps" and _is_number(value) and value >= old:
                config.model.total_timesteps = _integer("total_timesteps", value, 1, 10 ** 12)
            elif key in RUNTIME_KEYS:
                config = TrainConfig.from_dict({**config.to_dict(), key: value})
            elif value != old:
                flag = "--" + key.replace("_", "-")
                raise ValueError(f"{where}: {flag} {value!r} conflicts with the run's {key} {old!r}; a resumed run "
                                 "keeps its configuration (only a larger --total-timesteps is taken)")
        return config

    @property
    def run_name(self) -> str:
        return self.run.name or f"{self.model.algo}-seed{self.run.seed}"

    @property
    def pipeline(self) -> ControlPipeline:
        """The control pipeline of this run's model: built into the training env, saved with the model."""
        model = self.model
        return ControlPipeline(observe=model.observe, action_mapping=model.action_mapping,
                               action_repeat=model.action_repeat, history_lags=tuple(model.history_lags),
                               normalize_obs=model.normalize_obs, clip_obs=10.0)

    def env_config(self) -> EnvConfig:
        """The training env's :class:`~crashseat_env.tasks.config.EnvConfig` (validated): for task ride-crash a
        :class:`~crashseat_env.tasks.ride_task.RideConfig`."""
        return self.task_spec.make_config(**self.env_kwargs())

    def env_kwargs(self) -> dict:
        """The keyword arguments of the training env (``crashseat_env.make_sb3_vec_env``)."""
        env = self.env
        return {"randomize": {k: tuple(getattr(env, k)) for k in RANGE_KEYS},
                "randomize_sampling": env.range_sampling, "sensor_noise_std": env.sensor_noise_std,
                "reward_weights": env.reward_weights or None, "observe": self.model.observe, **self.ride_kwargs()}

    def ride_kwargs(self) -> dict:
        """The ride task's own env arguments this run sets (empty for the crash task)."""
        if self.task_spec.config_type is EnvConfig:
            return {}
        env = self.env
        given = {"segment_s": env.segment_s, "crash_probability": env.crash_probability}
        return {**{k: v for k, v in given.items() if v is not None}, **env.ride_env}


#: The defaults as a plain flat table (the keys a config file may set; ``reward_weights`` None: the run's task
#: decides: its env's default weights).
DEFAULT_CONFIG = {**TrainConfig().to_dict(), "reward_weights": None}
