"""Gymnasium environments: ``CrashSeatVectorEnv`` (native, batched) and ``CrashSeatEnv`` (single), of any task.

This module owns the Gymnasium face of a task: spaces, seeding, scenario
selection (drawn by :mod:`crashseat_env.tasks.scenarios`), auto-reset, infos, rendering.
The physics is :mod:`crashseat_env.physics.dynamics`; the task is a value, a
:class:`~crashseat_env.tasks.registry.Task` given as ``task=`` (the crash task by default;
:mod:`crashseat_env.tasks.registry`):
its episode preparation, observation (through the env's
:class:`~crashseat_env.tasks.registry.ObservationStage`, with sensor noise and delay), reward, termination and summary.
The env calls the task's functions and tells no task apart by name.  The single environment *is* the vector
environment with one system, so the two agree by construction.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from crashseat_env.physics import dynamics as dyn
from crashseat_env.common import rng
from crashseat_env.tasks import task, registry as tasks
from crashseat_env.tasks.config import ACTION_SPACES, DEFAULT_MAX_EPISODE_S, EnvConfig  # noqa: F401 - re-exported
from crashseat_env.physics.injury import new_summary, reset_summary_rows, update_summary
from crashseat_env.physics.params import MR_MAX_FORCE_N
from crashseat_env.physics.rollout import restart_function, row_copy, step_function
from crashseat_env.tasks.scenarios import (DEFAULT_RANDOMIZATION, RANDOMIZABLE, RANDOMIZE_LIMITS,  # noqa: F401
                                               RANDOMIZE_SAMPLINGS, SCENARIO_KEYS, ScenarioSampler, check_randomize,
                                               per_system)
from crashseat_env.tasks.task import OBS_BOUND

RESET_OPTION_KEYS = SCENARIO_KEYS + ("reset_mask", "randomize")
#: The info of a (re)started episode, each a field of SimParams (the docstring's *Info*).
RESET_INFO_KEYS = ("occupant_mass_kg", "iarv_N", "pulse_dv_mps", "equipment_kg")


class CrashSeatVectorEnv(VectorEnv):
    """Crash seat with a semi-active MR energy absorber: N systems advanced in one array step.

    ## Description
    A helicopter crew seat strokes down its rails on an energy absorber during
    a vertical crash (ARL-TR-6892).  The agent commands the MR absorber's
    force every control step (1 ms) so that the occupant's lumbar load stays
    under its injury limit (IARV) without the seat hitting its end-stop.
    The physics is the six-mass seat-occupant model of docs/MODEL.md.

    ## Action space
    ``Box(-1, 1, (1,), float32)`` per system, mapped affinely to a force
    command in [0, 15 kN] (``action_space="normalized"``, default), or
    ``Box(0, MR_MAX_FORCE_N, (1,), float32)`` (15 kN) in newtons
    (``action_space="newtons"``).  Values outside the box are clipped; NaN or
    inf raise ``ValueError``.  The command sets the MR yield force, clipped to
    [0, 15 kN] (``mr_max_force_N``).
    The device delivers it semi-actively: the yield force only opposes the
    stroke, may lag (``mr_lag_s``), and is joined by the off-state viscous
    force (300 N s/m x stroke rate); the delivered force, yield plus viscous
    (``info["ea_force_N"]``), is itself held within 15 kN: where the two would
    exceed it, the device delivers 15 kN.

    ## Observation space
    ``Box(-10, 10, (10,), float32)`` (``observe="basic"``): what a seat
    controller can measure, each value in SI units divided by its scale
    (:data:`crashseat_env.tasks.task.BASIC_OBS`; ``env.observation_names``):

    ===  ======================  ==================================  ==========
    idx  name                    quantity                            scale
    ===  ======================  ==================================  ==========
    0    stroke                  seat stroke (m, positive down)      0.381 m
    1    stroke_rate             stroke rate (m/s)                   10 m/s
    2    seat_velocity           seat absolute velocity (m/s)        15 m/s
    3    seat_acceleration       seat absolute acceleration (m/s^2)  50 g
    4    floor_velocity          floor velocity (m/s)                15 m/s
    5    floor_acceleration      floor acceleration (m/s^2)          50 g
    6    damper_force            delivered MREA force (N)            15000 N
    7    time_since_impact       time since impact (s)               0.25 s
    8    seat_pan_weight         seat-pan weight at 1 g (N)          1500 N
    9    impact_floor_velocity   floor velocity latched at impact    15 m/s
    ===  ======================  ==================================  ==========

    ``observe="full"`` adds the internal state, the lumbar load over IARV,
    the leg and end-stop forces (``Box(-10, 10, (27,))``); ``observe="stopping"``
    adds the deceleration that would stop the stroke at the end-stop
    (``Box(-10, 10, (11,))``).  Optional Gaussian ``sensor_noise_std`` (in
    scaled units) and ``sensor_delay_steps``.

    ## Rewards
    Per step, three telescoping terms (``info["reward_peak"]`` etc.):
    the rise of the running peak lumbar load over IARV (``peak``), the rise
    of its exceedance of IARV plus a one-off penalty when it first exceeds
    (``iarv``, ``iarv_event``), and a one-off end-stop penalty plus the impact
    energy (``end_stop_event``, ``end_stop_energy`` per kJ).  With the
    default weights (``peak`` 3, the training default) an episode under IARV
    with no end-stop hit scores in (-3, 0], 3 per unit rise of the peak over
    IARV; every other pays at least 1 more than its peak's rise costs, and
    one over IARV always scores below every safe one (a low-energy end-stop
    hit need not: see :func:`crashseat_env.tasks.task.reward`).
    Weights: ``reward_weights={...}``.

    ## Starting state
    1 g static equilibrium at the moment of impact, the floor moving down at
    the pulse's velocity change; the absorber holds the seat.

    ## Episode end
    Terminated when, after the pulse, the seat has been at rest relative to
    the floor (absorber sticking, stroke rate exactly 0) with the lumbar load
    setting no new episode peak for 10 consecutive steps, or, if ``terminate_on_end_stop_mps`` is set, when the seat
    enters the end-stop faster than that.  Truncated at ``max_episode_s`` (0.25 s,
    long enough for every shipped pulse); ``max_episode_steps`` (the
    registered 250, which ``gym.make_vec`` passes) sets it in steps when
    ``max_episode_s`` is not given.  ``gym.make`` wraps the single env in a
    TimeLimit of the registered 250 steps: with another length pass
    ``max_episode_steps`` to ``gym.make`` too.  The last step's ``info`` holds
    the episode summary: ``peak_lumbar_N``, ``iarv_N``, ``lumbar_iarv_ratio``,
    ``stroke_max_m``, ``end_stop_hit``, ``end_stop_impact_mps``, ``dri_seat``
    (DRI driven by the seat pan's acceleration), ``dri_pelvis`` (driven by the
    pelvis acceleration), ``energy_absorbed_J`` (all the absorber dissipated,
    yield and viscous parts), ``ea_force_max_N``, ``leg_over_centre`` (the
    hip went below the ankle, outside the leg model's valid range).

    ## Info
    Arrays of one value per system, each with its Gymnasium mask ``"_" + key``.
    Reset (and, with auto-reset, the step that starts a new episode):
    ``occupant_mass_kg``, ``iarv_N``, ``pulse_dv_mps``, ``equipment_kg``.
    Every step: ``t_s``, ``lumbar_N``, ``stroke_m``, ``ea_force_N`` (delivered
    absorber force) and the reward terms ``reward_peak``, ``reward_iarv``,
    ``reward_end_stop``.  The step that ends an episode adds the summary keys
    of *Episode end*.  ``SAME_STEP`` auto-reset puts the finished systems'
    step info under ``final_info`` and their last observation under
    ``final_obs``, as ``SyncVectorEnv`` does.

    ## Arguments
    ``num_envs``, then ``config``, an :class:`~crashseat_env.tasks.config.EnvConfig`
    holding every argument below (typed and validated when it is made), or the
    same names as keyword arguments (``gym.make`` passes those; given both, the
    keywords change the config).  The config in use is ``env.config``.
    ``task``: the task this env runs, a :class:`~crashseat_env.tasks.registry.Task` or
    its name in :data:`~crashseat_env.tasks.registry.TASKS` (default: the task of the
    config's type, else ``"crash"``, this docstring's); ``task="ride-crash"``
    is :class:`~crashseat_env.envs.ride_env.CrashSeatRideVectorEnv`'s, whose
    docstring says what changes (config, observation, reward, summary).  Its
    config, reward terms and summary keys are ``env.task.config_type``,
    ``env.REWARD_TERMS`` and ``env.SUMMARY_FIELDS``; the default reward
    weights are the task's (``env.task.default_weights``), the ones
    ``train.py`` uses unless its config sets others.
    Scenario: ``occupant`` (``"5F"``, ``"50M"``, ``"95M"`` or a
    mass in kg), ``equipment_kg``, ``seat_mass_kg``, ``pulse`` (name, CSV
    path, :class:`~crashseat_env.physics.pulses.Pulse` or dict), ``absorber``
    (``"mrea"`` or ``"passive"``), ``leg``, ``mr_lag_s`` -- each a scalar or
    one value per system; ``randomize`` (``True`` for
    :data:`DEFAULT_RANDOMIZATION`, or a dict of ranges over
    :data:`RANDOMIZABLE`; ``None`` = fixed scenarios); ``randomize_sampling``
    (``"uniform"`` in each range, or ``"arcsine"``: density
    1 / (pi sqrt(x (1 - x))) over the range's fraction x, so the edges and
    corners of the box are drawn more often); ``randomize_resolution``
    (the grid the drawn occupant, equipment and seat masses are rounded to,
    :data:`~crashseat_env.tasks.scenarios.DEFAULT_RANDOMIZE_RESOLUTION`, 1 kg
    each; a dict may set a step per key, 0 for continuous draws): systems
    drawn on the grid share their built propagators, so an autoreset copies
    rows instead of building them; ``dt``,
    ``max_episode_s``, ``action_space``, ``observe``, ``sensor_noise_std``,
    ``sensor_delay_steps``, ``reward_weights``, ``terminate_on_end_stop_mps``,
    ``autoreset_mode`` (``NEXT_STEP`` default, ``SAME_STEP``, ``DISABLED``),
    ``render_mode`` (``"rgb_array"``: ``render()`` returns a tuple of one
    (H, W, 3) frame per system, Gymnasium's vector convention -- one
    Matplotlib drawing each, so render small batches; ``"human"`` shows
    system 0 in a window), ``render_speed`` (playback speed of the frames
    against real time: ``metadata["render_fps"]`` is ``render_speed / dt``,
    1000 fps for 1 ms steps by default, so a video of an episode lasts as
    long as the crash; 0.05 plays it at 50 fps, 20 times slower than real
    time), ``backend`` (the simulator step: ``"numba"``, the compiled kernel of
    :mod:`crashseat_env.physics.kernel` and the default, or ``"numpy"``, the
    readable reference, :func:`crashseat_env.physics.dynamics.step`; the two are
    equal bit for bit, and the env's ``backend`` attribute says which one
    runs; Numba is imported only for the kernel).  The ranges can change between episodes with
    ``set_scenario_ranges(...)`` (or by assigning ``randomize``), validated at
    once.  ``reset(options=...)`` takes any scenario key (scalar
    or per system), ``randomize`` (bool) and, in the vector env,
    ``reset_mask``; options apply to that reset only, and one that a
    randomised range would replace (``occupant`` while ``occupant_mass_kg``
    is drawn, ``pulse`` while ``dv_ftps`` or ``peak_g`` is) is an error unless
    the options also say ``randomize: False``.

    ## Seeding
    ``reset(seed=s)`` gives system i the seed ``s + i`` (as Gymnasium's
    ``SyncVectorEnv`` does for its sub-environments) and restarts its
    episode count; every random number (scenario draws, sensor noise) is a
    counter-based hash of (seed, episode, stream, counter), so system i's
    trajectory depends neither on N nor on the other systems.  Without a
    seed, the first reset draws one from the operating system.

    ## Version history
    * v1 (2026-12-24 change): the default reward weight ``peak`` is 3 (was
      1), the weight ``train.py`` and the shipped models use, so
      ``gym.make("CrashSeat-v1")`` optimises the shipped models' reward;
      ``reward_weights={"peak": 1.0}`` restores the old one.  Physics, spaces
      and episodes unchanged.
    * v1 (2026-12-17 change): randomised occupant, equipment and seat masses
      are drawn on a 1 kg grid (``randomize_resolution``; ``{key: 0}``
      restores continuous draws).  Fixed scenarios are unchanged.
    * v1: the physics corrected: the delivered MR force, yield plus
      viscous, never exceeds ``mr_max_force_N`` (v0 let the viscous term add
      up to ~1.9 kN on top of a full command); ``energy_absorbed_J`` books the
      viscous part too; the summary's ``dri`` became ``dri_seat`` beside the new
      ``dri_pelvis``, with ``ea_force_max_N`` and ``leg_over_centre``; peaks
      include the integrator's end-stop sub-steps; the rest test that ends an
      episode also waits for the lumbar load to stop setting new peaks (a body
      still loading a seat stopped on the end-stop is not at rest).  Observation and action
      spaces unchanged; agents trained on v0 see a different device.
    * v0: initial release (before the first tagged release the basic
      observation gained index 9, the floor velocity latched at impact;
      models trained on the 9-value observation must be retrained; later
      the optional ``observe="stopping"`` mode was added, leaving the
      default observation unchanged).
    """

    #: ``render_fps`` here is the class default (real time at the default 1 ms step); an instance's
    #: ``metadata["render_fps"]`` is ``render_speed / dt`` and ``metadata["render_speed"]`` its speed.
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 1000, "render_speed": 1.0,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    #: The task of a named constructor (:class:`~crashseat_env.envs.ride_env.CrashSeatRideVectorEnv` sets the
    #: ride-and-crash task); None here: the ``task`` argument's, else the config's, else the crash task.
    TASK: tasks.Task | None = None
    #: The crash task's config type, reward terms and summary keys (an instance's are its task's).
    CONFIG = tasks.CRASH.config_type
    REWARD_TERMS = tasks.CRASH.reward_terms
    SUMMARY_FIELDS = tasks.CRASH.summary_fields

    def __init__(self, num_envs: int = 1, config: EnvConfig | None = None, *, task: tasks.Task | str | None = None,
                 autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs):
        self.task = the_task = _task_of(self.TASK, task, config)
        cfg = the_task.make_config(config, **kwargs)
        self.CONFIG, self.REWARD_TERMS, self.SUMMARY_FIELDS = (the_task.config_type, the_task.reward_terms,
                                                               the_task.summary_fields)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if num_envs > MAX_NUM_ENVS:
            raise ValueError(f"num_envs must be at most {MAX_NUM_ENVS} (about 9 kB of memory a system on the crash "
                             f"task, more with a longer episode), got {num_envs!r}")
        n = int(num_envs)
        self.num_envs = n
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, "
                             f"got {autoreset_mode!r}") from None
        self.config = cfg
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.render_mode = cfg.render_mode
        self.render_speed = float(cfg.render_speed)
        self.action_mode = cfg.action_space
        self.observe_mode = cfg.observe
        self.max_episode_s = float(cfg.episode_s)
        self.sensor_noise_std = float(cfg.sensor_noise_std)
        self.sensor_delay_steps = int(cfg.sensor_delay_steps)
        self.reward_weights = cfg.weights
        self.terminate_on_end_stop_mps = (None if cfg.terminate_on_end_stop_mps is None
                                          else float(cfg.terminate_on_end_stop_mps))
        self.randomize_sampling = cfg.randomize_sampling
        self.backend = cfg.backend
        self._sim_step = step_function(cfg.backend)
        self._restart = restart_function(cfg.backend)    # an autoreset's state rows and their first outputs
        dt = float(cfg.dt)
        base_specs = [{k: per_system(v, n, k)[i] for k, v in cfg.scenario.items()} for i in range(n)]
        self._scenarios = ScenarioSampler(base_specs, cfg.randomize_ranges, cfg.randomize_sampling, dt,
                                          resolution=cfg.randomize_resolution,
                                          model_params=the_task.model_params(cfg))
        self._scenarios.row_copy = row_copy(cfg.backend)
        #: the observation's names, scales, sensor noise and delay line
        #: (:class:`~crashseat_env.tasks.registry.ObservationStage`)
        self.observation_stage = tasks.ObservationStage(the_task, cfg, n)

        d = self.observation_stage.size
        self.single_observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (d,), np.float32)
        if self.action_mode == "normalized":
            self.single_action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        else:
            self.single_action_space = spaces.Box(0.0, MR_MAX_FORCE_N, (1,), np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n, d), np.float32)
        self.action_space = spaces.Box(np.tile(self.single_action_space.low, (n, 1)),
                                       np.tile(self.single_action_space.high, (n, 1)), (n, 1), np.float32)

        self._seeds = np.zeros(n, dtype=np.uint64)
        self._episode = np.zeros(n, dtype=np.int64)
        self._seeded = False
        self.model = dyn.build_model(self._scenarios.initial_params(), dt)
        self.dt = self.model.dt
        self.metadata["render_fps"] = self.render_speed / self.dt
        self.metadata["render_speed"] = self.render_speed
        self._max_steps = int(round(self.max_episode_s / self.dt))
        self._state = dyn.initial_state(self.model)
        self._summary = new_summary(n)
        self._task_state = the_task.new_state(cfg, self.model)
        self._steps = np.zeros(n, dtype=np.int64)
        self._autoreset = np.zeros(n, dtype=bool)
        self._needs_reset = True
        self._history = None
        self._out = None
        self._last_obs = None

    @property
    def randomize(self) -> dict:
        """The randomisation ranges ``{key: (low, high)}`` that every later episode is drawn from (empty: fixed
        scenarios).  Assigning it (None, True, or a dict over :data:`RANDOMIZABLE`) validates the ranges at
        once and applies from the next reset or autoreset on."""
        return self._scenarios.randomize

    @randomize.setter
    def randomize(self, value) -> None:
        self._scenarios.randomize = check_randomize(value)
        self._scenarios.clear_stage()

    #: The info of a (re)started episode, each a field of SimParams (the docstring's *Info*).
    RESET_INFO_KEYS = RESET_INFO_KEYS

    # ------------------------------------------------------------- episodes --
    def _reset_systems(self, mask: np.ndarray, options: dict, first: bool = False):
        """Start the next episode of the ``mask`` systems; with ``first``, returns their state rows and first
        outputs (:func:`~crashseat_env.physics.rollout.restart_function`), else None."""
        idx = np.nonzero(mask)[0]
        self._episode[idx] += 1
        self.task.prepare(self._task_state, self.config, self.model, self._scenarios, idx, self._seeds[idx],
                          self._episode[idx], options)
        self._scenarios.refill(self._seeds, self._episode)
        started = None                      # (the state's rows are reset in place: the env owns its arrays)
        if first:
            started = self._restart(self.model, self._state, idx)
        else:
            dyn.reset_system_rows(self.model, self._state, idx)
        # in place, the reset rows only: the env owns these arrays (update_summary and the task's
        # reward/termination make new ones every step)
        reset_summary_rows(self._summary, idx)
        self.task.reset_rows(self._task_state, self.config, self.model, idx)
        self._steps[idx] = 0
        self._autoreset[idx] = False
        return started

    def _initial_outputs(self) -> dyn.StepOutputs:
        return dyn.initial_outputs(self.model, self._state)

    def _observe_rows(self, idx: np.ndarray, started: tuple) -> np.ndarray:
        """The first observation (len(idx), d) of systems ``idx``, which have just been reset (``started``: their
        state rows and first outputs): bitwise their rows of ``_observe(_initial_outputs(), mask, only_fresh=True)``,
        computed for those systems only."""
        if not self.observation_stage.started:
            mask = np.zeros(self.num_envs, dtype=bool)
            mask[idx] = True
            return self._observe(self._initial_outputs(), mask, only_fresh=True)[idx]
        state, first = started
        return self.observation_stage.rows(dyn.model_rows(self.model, idx), state, first, idx, self._seeds[idx],
                                           self._episode[idx], self._steps[idx])

    def _observe(self, out: dyn.StepOutputs, fresh: np.ndarray, only_fresh: bool = False) -> np.ndarray:
        """Observation with noise and delay.  ``fresh`` systems (re)started their episode; with
        ``only_fresh`` the others' delay history is left untouched (their rows are then meaningless)."""
        return self.observation_stage(self.model, self._state, out, self._seeds, self._episode, self._steps, fresh,
                                      only_fresh)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset every system (or those in ``options["reset_mask"]``); returns (obs (N, d), info)."""
        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: {', '.join(RESET_OPTION_KEYS)}")
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        else:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},), "
                                 f"got dtype {mask.dtype} shape {mask.shape}")
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
            seeds = rng.system_keys(seed, self.num_envs)
            self._seeds[mask] = seeds[mask]
            self._episode[mask] = -1
            self._seeded = True
        elif not self._seeded:
            self._seeds[:] = np.uint64(rng.seed_from_entropy()) + np.arange(self.num_envs, dtype=np.uint64)
            self._episode[:] = -1
            self._seeded = True
        if "randomize" in options and not isinstance(options["randomize"], bool):
            raise ValueError(f"reset option randomize must be a bool, got {options['randomize']!r}")
        self._reset_systems(mask, options)
        self._needs_reset = False
        out = self._initial_outputs()
        self._out = out
        obs = self._observe(out, mask, only_fresh=not mask.all())
        if self._last_obs is None:
            self._last_obs = obs.copy()
        self._last_obs[mask] = obs[mask]
        self._start_history(mask)
        info = self._reset_info(mask)
        return self._last_obs.copy(), info

    def _reset_info(self, mask) -> dict:
        p = self.model.params
        info = {}
        for key in self.RESET_INFO_KEYS:
            info[key] = np.where(mask, getattr(p, key), 0.0)
            info["_" + key] = mask.copy()
        return info

    def _action_to_force(self, actions) -> np.ndarray:
        a = real_array(actions, "actions")
        n = self.num_envs
        if a.shape not in ((n, 1), (n,)):
            raise ValueError(f"actions must have shape ({n}, 1), got {a.shape}")
        a = a.reshape(n)
        if not np.isfinite(a).all():
            i = int(np.argmax(~np.isfinite(a)))
            raise ValueError(f"actions must be finite, got {a[i]!r} for system {i}")
        lo, hi = float(self.single_action_space.low[0]), float(self.single_action_space.high[0])
        a = np.clip(a, lo, hi)
        return task.action_to_force_N(a) if self.action_mode == "normalized" else a

    def _autoreset_systems(self, mask: np.ndarray, obs: np.ndarray, info: dict) -> None:
        """Start the next episode of the ``mask`` systems inside a step: their rows of ``obs`` become the
        first observation and their reset info is merged into ``info`` (both in place)."""
        idx = np.nonzero(mask)[0]
        started = self._reset_systems(mask, {}, first=True)
        obs[idx] = self._observe_rows(idx, started)     # the reset systems' first observations, for them only
        p = self.model.params
        for key in self.RESET_INFO_KEYS:
            # as merging _reset_info(mask): the reset rows take their value, the others keep info's (or 0)
            info[key] = np.where(mask, getattr(p, key), info[key] if key in info else 0.0)
            flag = "_" + key
            info[flag] = mask.copy() if flag not in info else info[flag] | mask
        self._start_history(mask)

    def step(self, actions):
        if self._needs_reset:
            raise RuntimeError("call reset() before step()")
        force = self._action_to_force(actions)
        n = self.num_envs
        if self.autoreset_mode == AutoresetMode.DISABLED and self._autoreset.any():
            idx = np.nonzero(self._autoreset)[0].tolist()
            raise ValueError(f"systems {idx} have finished their episodes; in DISABLED autoreset mode call "
                             "reset(options={'reset_mask': mask}) for them before stepping")
        self._state, out = self._sim_step(self.model, self._state, force)
        self._steps += 1
        self._summary = update_summary(self._summary, out)
        rew, terms, self._task_state = self.task.reward(self._task_state, self.reward_weights, self.config,
                                                        self.model, out)
        terminated, self._task_state = self.task.terminate(self._task_state, self.config, self.model, out,
                                                           self.terminate_on_end_stop_mps)
        truncated = (self._steps >= self._max_steps) & ~terminated
        done = terminated | truncated
        self._out = out
        obs = self._observe(out, np.zeros(n, dtype=bool))
        self._record_history(out)
        info = {"t_s": out.t_s.copy(), "lumbar_N": out.lumbar_N.copy(), "stroke_m": out.stroke_m.copy(),
                "ea_force_N": out.ea_force_N.copy()}
        info.update(terms)
        every = np.ones(n, dtype=bool)
        step_keys = list(info)
        for key in step_keys:
            info["_" + key] = every.copy()
        any_done = bool(done.any())
        summary_keys = []
        if any_done:
            for key, arr in self._episode_summary().items():
                summary_keys.append(key)
                info[key] = np.where(done, arr, arr.dtype.type(0))      # (0 or False, of the array's dtype)
                info["_" + key] = done.copy()

        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            prev = self._autoreset.copy()
            if prev.any():
                # systems that ended on the previous step start their next episode now
                rew = np.where(prev, 0.0, rew)
                running = ~prev
                terminated = terminated & running
                truncated = truncated & running
                for key in step_keys:           # (every system's flag was set)
                    info["_" + key] = running.copy()
                for key in summary_keys:
                    info["_" + key] = info["_" + key] & running
                self._autoreset_systems(prev, obs, info)
                done = terminated | truncated
            self._autoreset = done.copy()
        elif self.autoreset_mode == AutoresetMode.SAME_STEP:
            if any_done:
                # the final info holds the finished systems' values (the arrays are new this step, and the top level
                # replaces rather than writes into them, so the two share them); every flag is then ``done``: the
                # step's keys flagged every system, the summary's the finished ones
                final_info = dict(info)
                running = ~done
                for key in step_keys:
                    final_info["_" + key] = done.copy()
                    info["_" + key] = running.copy()
                for key in summary_keys:
                    final_info["_" + key] = done.copy()
                    info["_" + key] = np.zeros(n, dtype=bool)
                info["final_obs"] = np.where(done[:, None], obs, np.float32(0.0))   # float32, a new array
                info["_final_obs"] = done.copy()
                info["final_info"] = final_info
                info["_final_info"] = done.copy()
                # at the top level, finished systems carry only their reset info (as SyncVectorEnv does)
                self._autoreset_systems(done, obs, info)
        else:
            self._autoreset = done.copy()
        self._last_obs = obs
        return obs.copy(), rew.astype(np.float64), terminated, truncated, info

    # ----------------------------------------------------------- attributes --
    @property
    def observation_names(self) -> tuple[str, ...]:
        """What each index of an observation is (units and scales: ``env.observation_stage.spec``)."""
        return self.observation_stage.names

    def set_scenario_ranges(self, ranges) -> dict:
        """Change the distribution later episodes are drawn from (a curriculum): ``ranges`` is None, True or a
        dict over :data:`RANDOMIZABLE`, validated at once; it applies from the next reset or autoreset on.
        Reachable through SB3 as ``vec.env_method("set_scenario_ranges", {...})``.  Returns the new ranges."""
        self.randomize = ranges
        return dict(self.randomize)

    @property
    def scenarios(self) -> list[dict]:
        """The current scenario of every system (occupant, mass, pulse, absorber, leg, equipment, seat)."""
        p = self.model.params
        out = []
        for i in range(self.num_envs):
            d = p.scenario(i)
            d.update({"iarv_N": float(p.iarv_N[i]), "pulse_dv_mps": float(p.pulse_dv_mps[i]),
                      "pulse_peak_g": float(p.pulse_peak_g[i]), "pulse_duration_s": float(p.pulse_duration_s[i])})
            out.append(d)
        return out

    def draw_state(self) -> dict:
        """Where every system's random draws stand, JSON-ready: ``{"seeds": [...], "episodes": [...]}``
        (system i's seed and the index of its current episode; empty lists before the first reset).
        Given to :meth:`restore_draw_state` in a new env, the next reset there draws every system's next
        episode, as this env's next autoreset would, instead of replaying episode 0 (a resumed training run)."""
        if not self._seeded:
            return {"seeds": [], "episodes": []}
        return {"seeds": [int(s) for s in self._seeds], "episodes": [int(e) for e in self._episode]}

    def restore_draw_state(self, state) -> None:
        """Continue the draws of :meth:`draw_state`: the next ``reset()`` without a seed starts episode
        ``episodes[i] + 1`` of seed ``seeds[i]`` for every system.  ``state`` must come from an env with the
        same ``num_envs``."""
        if not isinstance(state, dict) or set(state) != {"seeds", "episodes"}:
            raise ValueError(f"draw state must be a dict with keys 'seeds' and 'episodes', got {state!r:.200}")
        n = self.num_envs
        arrays = {}
        for key, low, high in (("seeds", 0, 2**64 - 1), ("episodes", -1, 2**62)):
            values = state[key]
            if not isinstance(values, (list, tuple)) or len(values) != n or not all(
                    isinstance(v, (int, np.integer)) and not isinstance(v, bool) and low <= v <= high
                    for v in values):
                raise ValueError(f"draw state {key!r} must be {n} integers in [{low}, {high}] (one per system), "
                                 f"got {values!r:.200}")
            arrays[key] = values
        self._seeds[:] = np.array(arrays["seeds"], dtype=np.uint64)
        self._episode[:] = np.array(arrays["episodes"], dtype=np.int64)
        self._seeded = True
        self._needs_reset = True

    @property
    def time_s(self) -> np.ndarray:
        """Time since impact of every system (s), a copy."""
        return self._state.t.copy()

    @property
    def episode_summary(self) -> dict:
        """Running summary of the current episode of every system (arrays (N,))."""
        return self._episode_summary()

    def _episode_summary(self) -> dict:
        return self.task.summary(self._task_state, self.config, self.model, self._summary)

    @property
    def task_state(self):
        """The task's per-system state (:attr:`crashseat_env.tasks.registry.Task.new_state`), owned by this env: for
        reading (evaluation), not for a controller."""
        return self._task_state

    # ------------------------------------------------------------ rendering --
    def _start_history(self, mask):
        if self.render_mode is None:
            return
        if self._history is None:
            self._history = [[] for _ in range(self.num_envs)]
        for i in np.nonzero(mask)[0]:
            self._history[i] = []

    def _record_history(self, out):
        if self.render_mode is None or self._history is None:
            return
        t, lumbar, stroke, force = (np.asarray(a, dtype=np.float64).tolist()
                                    for a in (out.t_s, out.lumbar_N, out.stroke_m, out.ea_force_N))
        for i, h in enumerate(self._history):
            h.append((t[i], lumbar[i], stroke[i], force[i]))

    def render(self):
        """``rgb_array``: a tuple of ``num_envs`` (H, W, 3) uint8 frames, system i's the frame that the
        single env of system i's scenario and seed draws (Gymnasium's ``VectorEnv.render`` convention, as
        ``SyncVectorEnv`` returns).  ``human``: shows system 0 and returns ``None``.  Without a render mode:
        a warning and ``None``."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        from .render import render_frame

        history = self._history or [[] for _ in range(self.num_envs)]
        if self.render_mode == "human":
            from .render import show
            show(render_frame(self.model, self._state, history[0], 0))
            return None
        return tuple(render_frame(self.model, self._state, history[i], i) for i in range(self.num_envs))

    def close_extras(self, **kwargs):
        self._history = None


class CrashSeatEnv(gym.Env):
    """The single-system crash-seat environment: :class:`CrashSeatVectorEnv` with one system.

    Spaces, reward, episode end, arguments and seeding are those of
    :class:`CrashSeatVectorEnv` (see its docstring); ``reset(seed=s)`` here
    gives the same trajectory as system 0 of a vector env reset with ``s``,
    and as system i of a vector env reset with ``s - i``.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 1000, "render_speed": 1.0}
    #: the vector env this is one system of
    VECTOR_ENV = CrashSeatVectorEnv
    #: The task of a named constructor (as :attr:`CrashSeatVectorEnv.TASK`).
    TASK: tasks.Task | None = None

    def __init__(self, config: EnvConfig | None = None, *, task: tasks.Task | str | None = None, **kwargs):
        if "num_envs" in kwargs or "autoreset_mode" in kwargs:
            raise TypeError(f"{type(self).__name__} takes no num_envs/autoreset_mode; use "
                            f"{self.VECTOR_ENV.__name__} or make_vec")
        self._vec = self.VECTOR_ENV(1, config, task=_task_of(self.TASK, task, config),
                                       autoreset_mode=AutoresetMode.DISABLED, **kwargs)
        self.task = self._vec.task
        self.config = self._vec.config
        self.render_mode = self.config.render_mode
        self.metadata = {**self.metadata, "render_fps": self._vec.metadata["render_fps"],
                         "render_speed": self._vec.render_speed}
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self._done = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        seed = None if seed is None else int(seed)     # NumPy integers too (Gymnasium's own seeding takes int)
        super().reset(seed=seed)
        options = dict(options or {})
        if "reset_mask" in options:
            raise ValueError("reset_mask is a vector-env option; the single env always resets its one system")
        obs, info = self._vec.reset(seed=seed, options=options)
        self._done = False
        return obs[0], {k: v[0].item() for k, v in info.items() if not k.startswith("_")}

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode has ended: call reset() before step()")
        a = real_array(action, "action")
        if a.size != 1:
            raise ValueError(f"action must have shape (1,), got {np.shape(action)}")
        obs, rew, term, trunc, info = self._vec.step(a.reshape(1, 1))
        self._done = bool(term[0] or trunc[0])
        single = {k: (v[0].item() if isinstance(v, np.ndarray) else v) for k, v in info.items()
                  if not k.startswith("_") and info.get("_" + k, np.ones(1, bool))[0]}
        return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), single

    @property
    def scenario(self) -> dict:
        return self._vec.scenarios[0]

    @property
    def episode_summary(self) -> dict:
        return {k: v[0].item() for k, v in self._vec.episode_summary.items()}

    def render(self):
        """The frame of the one system (``rgb_array``), or ``None`` (``human``, or no render mode)."""
        frames = self._vec.render()
        return frames[0] if frames is not None else None


#: The most systems one vector env holds: 2**20, about 9 GB on the crash task (8.7 kB a system, measured with
#: 65,536 systems); a ride segment of 10 s needs about 0.64 MB a system.
MAX_NUM_ENVS = 2 ** 20


def real_array(values, label: str) -> np.ndarray:
    """``values`` as a float64 array, or a ``ValueError`` naming ``label`` for anything but real numbers
    (complex values are refused, not silently cut to their real part)."""
    try:
        raw = np.asarray(values)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be numeric, got {values!r:.200}") from None
    if raw.dtype.kind == "c":
        raise ValueError(f"{label} must be real numbers, got complex values ({raw.reshape(-1)[:1]!r:.80})")
    if raw.dtype.kind in "biuf":
        return raw.astype(np.float64, copy=False)
    try:        # an object array of numbers; never text
        if raw.dtype.kind == "O" and not any(isinstance(v, (str, bytes, complex)) for v in raw.reshape(-1)):
            return raw.astype(np.float64)
    except (TypeError, ValueError):
        pass
    raise ValueError(f"{label} must be real numbers, got {values!r:.200}")


def _task_of(fixed, task, config) -> tasks.Task:
    """The task of an env: ``fixed`` (a named constructor's), else ``task`` (a Task or its name), else the one
    whose config type ``config`` is, else the crash task."""
    if fixed is not None:
        if task is not None and tasks.get(task) is not fixed:
            raise ValueError(f"this env runs task {fixed.name!r}; got task {task!r}")
        return fixed
    return tasks.get(task) if task is not None else tasks.for_config(config)


#: every argument name of the two envs besides ``num_envs`` and ``autoreset_mode``: the fields of EnvConfig
VALID_ENV_KWARGS = EnvConfig.names()
