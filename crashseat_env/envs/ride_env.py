"""Gymnasium environments of the ride-and-crash task: ``CrashSeatRideVectorEnv`` and ``CrashSeatRideEnv``.

This module owns the task's named constructors and their documentation: each is the crash task's environment
(:mod:`crashseat_env.envs.env`: seeding, scenario draws, auto-reset, sensor noise and delay, infos) given the
ride-and-crash task, :data:`crashseat_env.tasks.registry.RIDE_CRASH` (its flight segments, observation, reward term and
summary are :mod:`crashseat_env.tasks.ride_task`): ``CrashSeatRideVectorEnv(n, ...)`` is
``CrashSeatVectorEnv(n, task=RIDE_CRASH, ...)`` with two read-outs of its segments, ``segment_s`` and
``crash_onset_s``.  It overrides nothing of the crash env.
"""
from __future__ import annotations

import numpy as np

from crashseat_env.tasks import registry as tasks
from .env import CrashSeatEnv, CrashSeatVectorEnv


class CrashSeatRideVectorEnv(CrashSeatVectorEnv):
    """One seat, two jobs: ride out rotor vibration softly in flight, then protect the spine in a crash that may
    come at any moment.  N systems advanced in one array step.

    ## Description
    The crash seat of :class:`~crashseat_env.envs.env.CrashSeatVectorEnv` on a flight suspension: a spring with
    preload (16 kN/m, ~2 Hz with the 50th-percentile male; 40 mm ride travel) in parallel with the MREA
    (docs/MODEL.md, "Seat suspension for flight").  An episode is a flight segment of ``segment_s`` (6 s) with
    rotor-harmonic floor vibration (4/rev of a four-blade rotor at 17.2 Hz with two harmonics, plus broadband
    content; ``vibration`` changes it, or replaces it with a user time history).  With probability
    ``crash_probability`` (0.5) the scenario's crash pulse arrives at a random control step between
    ``crash_time_range_s`` (default: from 0.5 s to 0.25 s before the segment's end); nothing in the
    observation says when.  Soft damping isolates the vibration; a crash needs the absorber's full authority
    within milliseconds.

    ## Action space
    As the crash task's: ``Box(-1, 1, (1,))`` mapped to an MR force command in [0, 15 kN] (``"normalized"``)
    or ``Box(0, MR_MAX_FORCE_N, (1,))`` (15 kN) in newtons.  The device opposes the stroke in both directions
    (it damps the suspension's extension as well as its compression).

    ## Observation space
    ``Box(-10, 10, (12,), float32)`` (``observe="ride"``), each value in SI units over its scale
    (:data:`crashseat_env.tasks.ride_task.RIDE_OBS`; ``env.observation_names``):

    ===  =======================  =========================================  ==========
    idx  name                     quantity                                   scale
    ===  =======================  =========================================  ==========
    0    stroke                   seat stroke below the ride position (m)    0.381 m
    1    stroke_rate              stroke rate (m/s, positive down)           10 m/s
    2    seat_velocity            seat absolute velocity (m/s, z up)         15 m/s
    3    seat_acceleration        seat absolute acceleration (m/s^2)         50 g
    4    floor_velocity           floor velocity (m/s)                       15 m/s
    5    floor_acceleration       floor acceleration (m/s^2)                 50 g
    6    damper_force             delivered MREA force (N)                   15000 N
    7    seat_pan_weight          seat-pan weight at 1 g (N)                 1500 N
    8    descent_velocity         floor velocity at the segment's start      15 m/s
    9    seat_acceleration_ride   index 3 at ride scale                      1 g
    10   floor_acceleration_ride  index 5 at ride scale                      1 g
    11   stroke_ride              index 0 over the ride travel (40 mm)       0.04 m
    ===  =======================  =========================================  ==========

    Every segment is flown at the descent rate of the scenario's pulse (its velocity change), crash or not, so
    index 8 tells the sink rate but not whether or when the ground arrives.  Optional ``sensor_noise_std`` and
    ``sensor_delay_steps`` as in the crash task.

    ## Rewards
    The crash task's three terms (``reward_peak``, ``reward_iarv``, ``reward_end_stop``; its weights) plus
    ``reward_ride``: ``-ride * a_w(t)^2 * dt`` in each flight step, ``a_w`` the W_k-weighted seat acceleration
    (m/s^2, ISO 2631-1) and ``ride`` (default 1) its weight, so a segment's ride terms sum to ``-ride x`` its
    flight seconds ``x`` a_w(RMS)^2.  Flight is from ``ride_settle_s`` to the crash's onset: by default
    (``"auto"``) each system's own settling time, once the start-up transient from the 1 g rest has decayed to
    2 % (:func:`crashseat_env.physics.ride.settle_time_s`: its suspension's mode and the W_k filter's start-up; 2.2 s
    for 5F without equipment to 3.5 s for 95M with 20 kg), so the records and the reward see the ride, not the
    start; a number sets one time for every system.

    ## Starting state
    1 g static equilibrium on the suspension at the ride position (stroke 0), the spring carrying the weight,
    the floor moving down at the descent rate.

    ## Episode end
    Truncated at the segment's end (``segment_s``; ``max_episode_s`` or ``max_episode_steps`` may set another
    length).  Terminated by the crash task's rest test once the crash pulse is over, or, with
    ``terminate_on_end_stop_mps``, at a fast end-stop entry.  The last step's info holds the crash task's
    summary (``peak_lumbar_N``, ``lumbar_iarv_ratio``, ``end_stop_hit``, ...: over the whole episode) and the
    ride summary: ``crash``, ``crash_time_s`` (NaN without a crash), ``ride_settle_s`` (when the records
    started), ``flight_s`` (settled flight), ``ride_aw_mps2``,
    ``ride_vdv`` (m/s^1.75), ``ride_floor_aw_mps2``, ``ride_seat_pct`` (SEAT %), ``ride_travel_max_m`` and
    ``ride_travel_exceeded`` (the stroke left the ride travel in flight).

    ## Info
    As the crash task's (reset: ``occupant_mass_kg``, ``iarv_N``, ``pulse_dv_mps`` -- here the descent rate --
    and ``equipment_kg``; every step: ``t_s``, ``lumbar_N``, ``stroke_m``, ``ea_force_N`` and the reward
    terms, ``reward_ride`` among them; the summary keys above at an episode's end).

    ## Arguments
    The env is ``CrashSeatVectorEnv(num_envs, config, task="ride-crash", ...)``
    (:data:`crashseat_env.tasks.registry.RIDE_CRASH`), bitwise, with ``segment_s`` and ``crash_onset_s`` added.
    ``num_envs``, then ``config``, a :class:`~crashseat_env.tasks.ride_task.RideConfig`, or its fields as keywords:
    every argument of the crash task (scenario, ``randomize``, noise, delay, ``reward_weights`` with the extra
    ``ride`` weight, ...) and ``segment_s``, ``crash_probability``, ``crash_time_range_s``, ``ride_settle_s``,
    ``vibration`` (a dict of :func:`crashseat_env.physics.ride.rotor_vibration` arguments: ``n_blades``,
    ``rotor_rpm``, ``harmonic_g``, ``broadband_g_rms``, ``broadband_band_hz``, ``time_history``),
    ``suspension_stiffness_N_per_m``, ``suspension_travel_m``, ``suspension_preload_fraction``.

    ## Seeding
    As the crash task's: system i of ``reset(seed=s)`` draws from seed ``s + i``; the crash's coming and its
    time (stream 20) and the vibration (stream 19) are counter-based on (seed, episode), so a system's segment
    depends neither on the batch nor on when it reset.

    ## Version history
    * v1: the records and the ride reward start once each system has settled (``ride_settle_s="auto"``, was
      a fixed 0.5 s, which left 43-51 % of the mode's start-up amplitude), and segments last 6 s (were 3 s) so
      that every system of the default ranges flies 2 s or more settled; ``ride_settle_s`` in the summary.
      Observation, action and physics are v0's, so a controller trained on v0 loads
      (:attr:`crashseat_env.tasks.registry.Task.compatible_env_ids`).  ``CrashSeatRide-v0`` stays registered with its
      defaults (``segment_s=3.0, ride_settle_s=0.5``).
    * v0: initial release.
    """

    TASK = tasks.RIDE_CRASH
    CONFIG = TASK.config_type
    REWARD_TERMS = TASK.reward_terms
    SUMMARY_FIELDS = TASK.summary_fields

    @property
    def segment_s(self) -> float:
        """The segment (episode) length, s."""
        return float(self.config.episode_s)

    @property
    def crash_onset_s(self) -> np.ndarray:
        """Each system's crash onset in its current segment (s; inf without a crash), a copy.  For evaluation
        (detection latency); a controller must not read it.  After an auto-reset it is the new segment's: read
        it at the segment's start."""
        return self.task_state.onset_s.copy()


class CrashSeatRideEnv(CrashSeatEnv):
    """The single-system ride-and-crash environment: :class:`CrashSeatRideVectorEnv` with one system (its
    docstring says everything); ``CrashSeatEnv(task="ride-crash")`` is the same env."""

    VECTOR_ENV = CrashSeatRideVectorEnv
    TASK = tasks.RIDE_CRASH
