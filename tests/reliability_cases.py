"""The reliability catalogue: every bad input we try, as real calls, and the command that regenerates its table.

Checkout only: ``tests/`` is not installed.  Each Python case below is a
function calling the package as a user would (a rename in the package breaks
this module's imports or the case's test loudly, instead of leaving a string
that still "passes"); each command-line case is the argument list of
``crashseat ...`` or ``python train.py ...``.  A case says what is wrong with
the input and the fragments the error message must contain; its expected
outcome is always **OK** (a clear, early, one-line error naming the parameter:
the judge is ``tests/reliability_harness.py``).  ``tests/test_reliability.py``
runs every case; the table of docs/RELIABILITY.md is regenerated, from the
repository root of a source checkout, with::

    python -m tests.reliability_cases            # all cases; writes docs/RELIABILITY.md's bad-input section
    python -m tests.reliability_cases --docs DIR # writes DIR/RELIABILITY.md instead
    python -m tests.reliability_cases --quick    # a smoke run of the fast cases: prints the table, writes nothing

The Markdown is written by ``crashseat_env/bench/reliability_doc.py``, beside
the soak section's writer, atomically and keeping the soak section.
"""
from __future__ import annotations

import argparse
import re
import shlex
import sys
import time
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:              # run as `python -m tests.reliability_cases`: the harness is a sibling module
    sys.path.insert(0, _HERE)

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from crashseat_env.physics import dynamics as dyn  # noqa: E402
from crashseat_env.physics.rows import update_systems
from crashseat_env.evaluation import evaluate as ev  # noqa: E402
from crashseat_env import make_sb3_vec_env  # noqa: E402
from crashseat_env import sweep  # noqa: E402
from crashseat_env.agents import load_sb3_policy  # noqa: E402
from crashseat_env.agents.config import TrainConfig  # noqa: E402
from crashseat_env.baselines import get_policy  # noqa: E402
from crashseat_env.baselines.oracle import BOUND_TOLERANCE  # noqa: E402
from crashseat_env.baselines.feedback import FeedbackLaw  # noqa: E402
from crashseat_env.bench import reliability_doc  # noqa: E402
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv  # noqa: E402
from crashseat_env.physics.params import make_params  # noqa: E402
from crashseat_env.evaluation.policy import Policy  # noqa: E402
from crashseat_env.physics.pulses import from_csv, from_samples, get_pulse, half_sine, trapezoid, triangle  # noqa: E402
from reliability_harness import AREAS, ROOT, Case, Workspace, run_cases  # noqa: E402

nan, inf = float("nan"), float("inf")
_CASES: list[Case] = []


def api(area: str, bad: str, *expect: str, followup=None, unknown_name: bool = False, needs_models: bool = False):
    """Register the decorated function as a Python case of ``area``: calling it must raise a clear error whose
    message contains every fragment of ``expect``.  It takes no argument, or ``TMP`` (the fixture folder).
    ``followup(value)`` shows what happens later if the call is accepted."""
    def register(fn) -> Case:
        case = Case(area=area, bad=bad, call=fn, expect=expect, followup=followup, unknown_name=unknown_name,
                    needs_models=needs_models)
        _CASES.append(case)
        return case
    return register


def cli(area: str, command: str, bad: str, *expect: str, no_output=(), readonly: str = "",
        unknown_name: bool = False, needs_models: bool = False) -> None:
    """Register a command-line case: ``crashseat COMMAND`` (``python train.py ...`` when it starts with
    ``train.py``) must exit 2 with a one-line message containing every fragment of ``expect``, and leave none of
    ``no_output`` (nor the ``readonly`` output) behind."""
    _CASES.append(Case(area=area, bad=bad, argv=tuple(shlex.split(command)), expect=tuple(expect),
                       no_output=tuple(no_output), readonly=readonly, unknown_name=unknown_name,
                       needs_models=needs_models, kind="cli"))


# ---------------------------------------------------------------- params

@api("params", "unknown occupant preset", "occupant", "7F")
def _():
    return make_params(occupant="7F")

@api("params", "empty occupant name", "occupant")
def _():
    return make_params(occupant="")

@api("params", "occupant mass above 130 kg", "occupant", "150")
def _():
    return make_params(occupant=150)

@api("params", "occupant mass below 40 kg", "occupant", "30")
def _():
    return make_params(occupant=30)

@api("params", "negative occupant mass", "occupant", "-70")
def _():
    return make_params(occupant=-70)

@api("params", "NaN occupant mass", "occupant", "nan")
def _():
    return make_params(occupant=nan)

@api("params", "infinite occupant mass", "occupant", "inf")
def _():
    return make_params(occupant=inf)

@api("params", "occupant of the wrong type", "occupant", "None")
def _():
    return make_params(occupant=None)

@api("params", "empty batch", "system")
def _():
    return make_params(occupant=[])

@api("params", "unknown pulse name", "pulse", "bumpy")
def _():
    return make_params(pulse="bumpy")

@api("params", "pulse of the wrong type", "pulse", "42")
def _():
    return make_params(pulse=42)

@api("params", "unknown absorber", "absorber", "magnetic")
def _():
    return make_params(absorber="magnetic")

@api("params", "unknown leg model", "leg", "wobbly")
def _():
    return make_params(leg="wobbly")

@api("params", "negative equipment mass", "equipment_kg", "-5")
def _():
    return make_params(equipment_kg=-5)

@api("params", "NaN equipment mass", "equipment_kg", "nan")
def _():
    return make_params(equipment_kg=nan)

@api("params", "infinite equipment mass", "equipment_kg", "inf")
def _():
    return make_params(equipment_kg=inf)

@api("params", "non-numeric equipment mass", "equipment_kg", "heavy")
def _():
    return make_params(equipment_kg="heavy")

@api("params", "zero seat mass", "seat_mass_kg", "0")
def _():
    return make_params(seat_mass_kg=0)

@api("params", "negative seat mass", "seat_mass_kg", "-20")
def _():
    return make_params(seat_mass_kg=-20)

@api("params", "NaN seat mass", "seat_mass_kg", "nan")
def _():
    return make_params(seat_mass_kg=nan)

@api("params", "infinite seat mass", "seat_mass_kg", "inf")
def _():
    return make_params(seat_mass_kg=inf)

@api("params", "negative stiffness", "k_lumbar")
def _():
    return make_params(k_lumbar=-162.8e3)

@api("params", "zero stiffness", "k_lumbar")
def _():
    return make_params(k_lumbar=0)

@api("params", "NaN stiffness", "k_cervical", "nan")
def _():
    return make_params(k_cervical=nan)

@api("params", "infinite stiffness", "k_boot", "inf")
def _():
    return make_params(k_boot=inf)

@api("params", "non-numeric stiffness", "k_lumbar", "stiff")
def _():
    return make_params(k_lumbar="stiff")

@api("params", "negative damping", "c_lumbar", "-1")
def _():
    return make_params(c_lumbar=-1)

@api("params", "NaN damping", "c_thoracic", "nan")
def _():
    return make_params(c_thoracic=nan)

@api("params", "infinite joint damping", "hip_damping", "inf")
def _():
    return make_params(hip_damping=inf)

@api("params", "negative segment mass", "m_head", "-5.1")
def _():
    return make_params(m_head=-5.1)

@api("params", "zero segment mass", "m_thorax")
def _():
    return make_params(m_thorax=0)

@api("params", "NaN segment mass", "m_pelvis", "nan")
def _():
    return make_params(m_pelvis=nan)

@api("params", "infinite segment mass", "m_thigh", "inf")
def _():
    return make_params(m_thigh=inf)

@api("params", "negative absorber load", "flea_load_N", "-1000")
def _():
    return make_params(flea_load_N=-1000)

@api("params", "non-numeric absorber load", "flea_load_N", "high")
def _():
    return make_params(flea_load_N="high")

@api("params", "negative MR lag", "mr_lag_s", "-0.01")
def _():
    return make_params(mr_lag_s=-0.01)

@api("params", "fraction outside [0, 1]", "equipment_thorax_fraction")
def _():
    return make_params(equipment_thorax_fraction=2)

@api("params", "thigh split outside [0, 1]", "thigh_pelvis_fraction")
def _():
    return make_params(thigh_pelvis_fraction=-0.1)

@api("params", "a ton of equipment", "equipment_kg", "1000")
def _():
    return make_params(equipment_kg=1000)

@api("params", "a 10 t seat", "seat_mass_kg")
def _():
    return make_params(seat_mass_kg=1e4)

@api("params", "a segment override making a 1071 kg occupant", "segment masses", "m_head")
def _():
    return make_params(m_head=1000)

@api("params", "a switch half on", "leg_coupled", "0.5")
def _():
    return make_params(leg_coupled=0.5)

@api("params", "no legs", "leg_count", "0")
def _():
    return make_params(leg_count=0)

@api("params", "80 g with 150 ft/s (blew up at step 37)", "pulse_dv_mps")
def _():
    return make_params(pulse=triangle(peak_g=80, dv_mps=45.72))

@api("params", "300 g with 100 ft/s", "pulse_peak_g")
def _():
    return make_params(pulse=triangle(peak_g=300, dv_mps=30.48))

@api("params", "angle outside its range", "thigh_angle_rad", "3")
def _():
    return make_params(thigh_angle_rad=3)

@api("params", "zero stroke limit", "stroke_limit_m")
def _():
    return make_params(stroke_limit_m=0)

@api("params", "unknown override key (typo)", "k_lumbr", "valid")
def _():
    return make_params(k_lumbr=150e3)

@api("params", "mismatched sequence lengths", "occupant", "pulse")
def _():
    return make_params(occupant=["5F", "50M"], pulse=["paper", "sled", "severe"])

@api("params", "override longer than the batch", "occupant", "k_lumbar")
def _():
    return make_params(occupant=["5F", "50M"], k_lumbar=[1e5, 2e5, 3e5])


# ---------------------------------------------------------------- pulses

@api("pulses", "one of peak/duration/dv (need two)", "peak_g", "duration_s", "dv_mps")
def _():
    return triangle(peak_g=48)

@api("pulses", "all three of peak/duration/dv", "exactly two")
def _():
    return triangle(peak_g=48, duration_s=0.054, dv_mps=12.7)

@api("pulses", "none of peak/duration/dv", "exactly two")
def _():
    return triangle()

@api("pulses", "negative peak", "peak_g", "-48")
def _():
    return triangle(peak_g=-48, duration_s=0.054)

@api("pulses", "zero duration", "duration_s", "0")
def _():
    return triangle(peak_g=48, duration_s=0)

@api("pulses", "NaN peak", "peak_g", "nan")
def _():
    return triangle(peak_g=nan, duration_s=0.054)

@api("pulses", "infinite duration", "duration_s", "inf")
def _():
    return triangle(peak_g=48, duration_s=inf)

@api("pulses", "non-numeric peak", "peak_g", "big")
def _():
    return triangle(peak_g="big", duration_s=0.054)

@api("pulses", "negative velocity change", "dv_mps", "-12")
def _():
    return half_sine(dv_mps=-12, duration_s=0.05)

@api("pulses", "rise fraction above 0.5", "rise_fraction", "0.7")
def _():
    return trapezoid(peak_g=40, duration_s=0.05, rise_fraction=0.7)

@api("pulses", "NaN rise fraction", "rise_fraction", "nan")
def _():
    return trapezoid(peak_g=40, duration_s=0.05, rise_fraction=nan)

@api("pulses", "times not increasing", "increasing")
def _():
    return from_samples([0, 0.02, 0.01, 0.03], [0, 400, 200, 0])

@api("pulses", "duplicate times", "increasing")
def _():
    return from_samples([0, 0.01, 0.01, 0.02], [0, 300, 350, 0])

@api("pulses", "NaN acceleration", "nan")
def _():
    return from_samples([0, 0.01, 0.02], [0, nan, 0])

@api("pulses", "t and a of different lengths", "samples")
def _():
    return from_samples([0, 0.01, 0.02], [0, 300])

@api("pulses", "a single sample", "samples")
def _():
    return from_samples([0.0], [0.0])

@api("pulses", "negative start time", "negative time")
def _():
    return from_samples([-0.01, 0, 0.01], [0, 300, 0])

@api("pulses", "zero resampling step", "dt_s", "0")
def _():
    return from_samples([0, 0.01, 0.02], [0, 300, 0], dt_s=0)

@api("pulses", "history needing 10 million samples", "dt_s", "samples")
def _():
    return from_samples([0, 1e-5, 100], [0, 300, 0])

@api("pulses", "CSV rows 0,0 / 0.02,400 / 0.01,200 / 0.03,0 (unsorted)", "unsorted", "increasing")
def _(TMP):
    return from_csv(TMP / "unsorted.csv")

@api("pulses", "CSV with a repeated time 0.01", "duplicate", "increasing")
def _(TMP):
    return from_csv(TMP / "duplicate.csv")

@api("pulses", "CSV row 0.01,nan", "nan_row", "nan")
def _(TMP):
    return from_csv(TMP / "nan_row.csv")

@api("pulses", "CSV row 0.01,inf", "inf_row", "inf")
def _(TMP):
    return from_csv(TMP / "inf_row.csv")

@api("pulses", "empty CSV file", "empty.csv", "no data")
def _(TMP):
    return from_csv(TMP / "empty.csv")

@api("pulses", "CSV with a header and no rows", "header_only.csv", "no data")
def _(TMP):
    return from_csv(TMP / "header_only.csv")

@api("pulses", "CSV row 0.01,lots", "nonnumeric.csv", "line 3")
def _(TMP):
    return from_csv(TMP / "nonnumeric.csv")

@api("pulses", "CSV with one data row", "one_row", "samples")
def _(TMP):
    return from_csv(TMP / "one_row.csv")

@api("pulses", "CSV separated by semicolons", "semicolons.csv", "line 1")
def _(TMP):
    return from_csv(TMP / "semicolons.csv")

@api("pulses", "CSV of binary bytes (not text)", "binary.csv")
def _(TMP):
    return from_csv(TMP / "binary.csv")

@api("pulses", "CSV file that does not exist", "missing.csv", "does not exist")
def _(TMP):
    return from_csv(TMP / "missing.csv")

@api("pulses", "a folder named like a CSV", "folder.csv")
def _(TMP):
    return get_pulse(str(TMP / "folder.csv"))


# ------------------------------------------------------------- simulator

@api("simulator", "dt zero", "dt", "0")
def _():
    return dyn.build_model(make_params(), dt=0)

@api("simulator", "dt negative", "dt", "-0.001")
def _():
    return dyn.build_model(make_params(), dt=-1e-3)

@api("simulator", "dt NaN", "dt", "nan")
def _():
    return dyn.build_model(make_params(), dt=nan)

@api("simulator", "dt infinite", "dt", "inf")
def _():
    return dyn.build_model(make_params(), dt=inf)

@api("simulator", "dt too large (100 ms)", "dt", "0.1")
def _():
    return dyn.build_model(make_params(), dt=0.1)

@api("simulator", "dt non-numeric", "dt", "1ms")
def _():
    return dyn.build_model(make_params(), dt="1ms")

@api("simulator", "force command NaN", "force_cmd", "nan")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))
    s = dyn.initial_state(m)
    return dyn.step(m, s, force_cmd=[5000, nan, 5000])

@api("simulator", "force command inf", "force_cmd", "inf")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))
    s = dyn.initial_state(m)
    return dyn.step(m, s, force_cmd=inf)

@api("simulator", "force command of shape (4,) for 3", "force_cmd", "(4,)")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))
    s = dyn.initial_state(m)
    return dyn.step(m, s, force_cmd=np.zeros(4))

@api("simulator", "force command of shape (3, 2)", "force_cmd", "(3, 2)")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))
    s = dyn.initial_state(m)
    return dyn.step(m, s, force_cmd=np.zeros((3, 2)))

@api("simulator", "force command non-numeric", "force_cmd")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))
    s = dyn.initial_state(m)
    return dyn.step(m, s, force_cmd=["a", "b", "c"])

@api("simulator", "force command complex", "force_cmd")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))
    s = dyn.initial_state(m)
    return dyn.step(m, s, force_cmd=np.full(3, 5000 + 1j))

@api("simulator", "NaN injected in system 1's position", "non-finite", "system 1")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))
    s = dyn.initial_state(m)
    s.x[1, 3] = nan
    return dyn.step(m, s)

@api("simulator", "inf injected in system 2's clock", "non-finite", "system 2")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))
    s = dyn.initial_state(m)
    s.t[2] = inf
    return dyn.step(m, s)

@api("simulator", "NaN injected in system 0's MR force", "non-finite", "system 0")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))
    s = dyn.initial_state(m)
    s.mr_force_N[0] = nan
    return dyn.step(m, s, 5000.0)

@api("simulator", "absurd stiffness 1e300 N/m (finite, positive)", "non-finite", "system 0")
def _():
    m = dyn.build_model(make_params(k_lumbar=1e300))
    return dyn.step(m, dyn.initial_state(m))

@api("simulator", "state of a 3-system model stepped with a 2-system model", "state")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M"]))
    return dyn.step(m, dyn.initial_state(dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))))

@api("simulator", "reset mask of shape (2,) for 3", "mask", "(2,)")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))
    return dyn.reset_systems(m, dyn.initial_state(m), np.array([True, False]))

@api("simulator", "reset mask of int dtype (indices, not a bool mask)", "mask")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))
    return dyn.reset_systems(m, dyn.initial_state(m), np.array([0, 1, 2]))

@api("simulator", "2 indices for 1 parameter row", "indices")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M"]))
    return update_systems(m, [0, 1], make_params(occupant="95M"))

@api("simulator", "system index 5 in a batch of 2", "5")
def _():
    m = dyn.build_model(make_params(occupant=["5F", "50M"]))
    return update_systems(m, [5], make_params(occupant="95M"))


# ------------------------------------------------------------------- env

@api("env", "unknown keyword (typo)", "ocupant", "valid")
def _():
    return CrashSeatEnv(ocupant="5F")

@api("env", "unknown keyword through gym.make", "foo", "valid")
def _():
    return gym.make("CrashSeat-v1", foo=1)

@api("env", "vector-only keyword on the single env", "num_envs")
def _():
    return CrashSeatEnv(num_envs=4)

@api("env", "unknown occupant", "occupant", "7F")
def _():
    return CrashSeatEnv(occupant="7F")

@api("env", "unknown pulse", "pulse", "bumpy")
def _():
    return CrashSeatEnv(pulse="bumpy")

@api("env", "unknown absorber", "absorber", "magnetic")
def _():
    return CrashSeatEnv(absorber="magnetic")

@api("env", "negative equipment", "equipment_kg", "-5")
def _():
    return CrashSeatEnv(equipment_kg=-5)

@api("env", "NaN seat mass", "seat_mass_kg", "nan")
def _():
    return CrashSeatEnv(seat_mass_kg=nan)

@api("env", "negative MR lag", "mr_lag_s", "-0.01")
def _():
    return CrashSeatEnv(mr_lag_s=-0.01)

@api("env", "unknown pulse shape", "shape", "square")
def _():
    return CrashSeatEnv(pulse={"shape": "square", "peak_g": 40, "duration_s": 0.05})

@api("env", "unknown pulse key", "width", unknown_name=True)
def _():
    return CrashSeatEnv(pulse={"peak_g": 48, "duration_s": 0.054, "width": 1})

@api("env", "non-numeric pulse dv_ftps", "dv_ftps", "fast")
def _():
    return CrashSeatEnv(pulse={"peak_g": 48, "dv_ftps": "fast"})

@api("env", "dt zero", "dt", "0")
def _():
    return CrashSeatEnv(dt=0)

@api("env", "dt NaN", "dt", "nan")
def _():
    return CrashSeatEnv(dt=nan)

@api("env", "max_episode_s zero", "max_episode_s", "0")
def _():
    return CrashSeatEnv(max_episode_s=0)

@api("env", "max_episode_s negative", "max_episode_s", "-1")
def _():
    return CrashSeatEnv(max_episode_s=-1)

@api("env", "max_episode_s NaN", "max_episode_s", "nan")
def _():
    return CrashSeatEnv(max_episode_s=nan)

@api("env", "max_episode_s infinite", "max_episode_s", "inf")
def _():
    return CrashSeatEnv(max_episode_s=inf)

@api("env", "max_episode_s above 10 s", "max_episode_s", "100")
def _():
    return CrashSeatEnv(max_episode_s=100)

@api("env", "max_episode_s non-numeric", "max_episode_s", "long")
def _():
    return CrashSeatEnv(max_episode_s="long")

def _then_step_once(env):
    env.reset(seed=0)
    return env.step(np.zeros(1))[3]  # truncated?


@api("env", "max_episode_s shorter than one 1 ms step", "max_episode_s", followup=_then_step_once)
def _():
    return CrashSeatEnv(max_episode_s=1e-5)

@api("env", "unknown action_space", "action_space", "discrete")
def _():
    return CrashSeatEnv(action_space="discrete")

@api("env", "unknown observe mode", "observe", "pixels")
def _():
    return CrashSeatEnv(observe="pixels")

@api("env", "unknown randomize sampling", "randomize_sampling", "edges")
def _():
    return CrashSeatEnv(randomize=True, randomize_sampling="edges")

@api("env", "unknown render_mode", "render_mode", "ascii")
def _():
    return CrashSeatEnv(render_mode="ascii")

@api("env", "negative sensor noise", "sensor_noise_std", "-0.1")
def _():
    return CrashSeatEnv(sensor_noise_std=-0.1)

@api("env", "NaN sensor noise", "sensor_noise_std", "nan")
def _():
    return CrashSeatEnv(sensor_noise_std=nan)

@api("env", "non-numeric sensor noise", "sensor_noise_std", "some")
def _():
    return CrashSeatEnv(sensor_noise_std="some")

@api("env", "negative sensor delay", "sensor_delay_steps", "-1")
def _():
    return CrashSeatEnv(sensor_delay_steps=-1)

@api("env", "fractional sensor delay", "sensor_delay_steps", "1.5")
def _():
    return CrashSeatEnv(sensor_delay_steps=1.5)

@api("env", "sensor delay above 1000 steps", "sensor_delay_steps", "5000")
def _():
    return CrashSeatEnv(sensor_delay_steps=5000)

@api("env", "unknown reward weight key", "peek", "valid")
def _():
    return CrashSeatEnv(reward_weights={"peek": 1.0})

@api("env", "negative reward weight", "peak", "-1")
def _():
    return CrashSeatEnv(reward_weights={"peak": -1.0})

@api("env", "NaN reward weight", "iarv", "nan")
def _():
    return CrashSeatEnv(reward_weights={"iarv": nan})

@api("env", "non-numeric reward weight", "peak", "x")
def _():
    return CrashSeatEnv(reward_weights={"peak": "x"})

@api("env", "reward_weights not a dict", "reward_weights", "5")
def _():
    return CrashSeatEnv(reward_weights=5)

@api("env", "randomize of the wrong type", "randomize", "yes")
def _():
    return CrashSeatEnv(randomize="yes")

@api("env", "unknown randomize key", "mass", "valid")
def _():
    return CrashSeatEnv(randomize={"mass": (50, 90)})

@api("env", "randomize range low > high", "occupant_mass_kg")
def _():
    return CrashSeatEnv(randomize={"occupant_mass_kg": (110, 45)})

@api("env", "randomize range with NaN", "occupant_mass_kg")
def _():
    return CrashSeatEnv(randomize={"occupant_mass_kg": (nan, 90)})

@api("env", "randomize range not a pair", "occupant_mass_kg", "70")
def _():
    return CrashSeatEnv(randomize={"occupant_mass_kg": 70})

def _then_reset_50_times(env):
    for s in range(50): env.reset(seed=s)


@api("env", "randomize range half outside 40-130 kg", "occupant_mass_kg", followup=_then_reset_50_times)
def _():
    return CrashSeatEnv(randomize={"occupant_mass_kg": (20, 60)})

def _then_reset(env):
    return env.reset(seed=0)


@api("env", "randomize range of negative peaks", "peak_g", followup=_then_reset)
def _():
    return CrashSeatEnv(randomize={"peak_g": (-10, 0)})

@api("env", "negative end-stop speed", "terminate_on_end_stop_mps", "-1")
def _():
    return CrashSeatEnv(terminate_on_end_stop_mps=-1)

@api("env", "step before reset", "reset")
def _():
    env = CrashSeatEnv()
    return env.step(np.zeros(1))

@api("env", "unknown reset option key", "bogus", "valid")
def _():
    env = CrashSeatEnv()
    return env.reset(options={"bogus": 1})

@api("env", "vector-only reset option", "reset_mask")
def _():
    env = CrashSeatEnv()
    return env.reset(options={"reset_mask": np.ones(1, bool)})

@api("env", "bad scenario in reset options", "occupant", "7F")
def _():
    env = CrashSeatEnv()
    return env.reset(options={"occupant": "7F"})

@api("env", "reset randomize not a bool", "randomize", "yes")
def _():
    env = CrashSeatEnv()
    return env.reset(options={"randomize": "yes"})

@api("env", "negative seed", "seed", "-1")
def _():
    return CrashSeatEnv().reset(seed=-1)

@api("env", "non-integer seed", "seed", "1.5")
def _():
    return CrashSeatEnv().reset(seed=1.5)

@api("env", "NaN action", "action", "nan")
def _():
    env = CrashSeatEnv()
    env.reset(seed=0)
    return env.step(np.array([nan]))

@api("env", "-inf action", "action", "inf")
def _():
    env = CrashSeatEnv()
    env.reset(seed=0)
    return env.step(np.array([-inf]))

@api("env", "action of shape (2,)", "action", "(2,)")
def _():
    env = CrashSeatEnv()
    env.reset(seed=0)
    return env.step(np.zeros(2))

@api("env", "non-numeric action", "action", "full")
def _():
    env = CrashSeatEnv()
    env.reset(seed=0)
    return env.step("full")

@api("env", "complex action (5000+1j)", "action", "real numbers")
def _():
    env = CrashSeatEnv()
    env.reset(seed=0)
    return env.step(np.array([5000 + 1j]))

@api("env", "step after the episode ended", "reset")
def _():
    env = CrashSeatEnv(max_episode_s=0.005)
    env.reset(seed=0)
    for _ in range(6): env.step(np.zeros(1))


# the ride-and-crash env: its own fields, checked when the env is made

@api("env", "ride env: segment longer than 10 s", "segment_s", "20")
def _():
    from crashseat_env.envs.ride_env import CrashSeatRideEnv
    return CrashSeatRideEnv(segment_s=20.0)

@api("env", "ride env: crash probability above 1", "crash_probability", "1.5")
def _():
    from crashseat_env.envs.ride_env import CrashSeatRideEnv
    return CrashSeatRideEnv(crash_probability=1.5)

@api("env", "ride env: crash window reversed", "crash_time_range_s", "(2.0, 1.0)")
def _():
    from crashseat_env.envs.ride_env import CrashSeatRideEnv
    return CrashSeatRideEnv(crash_time_range_s=(2.0, 1.0))

@api("env", "ride env: crash window without a control step", "crash_time_range_s", "no control step")
def _():
    from crashseat_env.envs.ride_env import CrashSeatRideEnv
    return CrashSeatRideEnv(crash_time_range_s=(1.0004, 1.0008))

@api("env", "ride env: unknown vibration key", "vibration", "bogus", unknown_name=True)
def _():
    from crashseat_env.envs.ride_env import CrashSeatRideEnv
    return CrashSeatRideEnv(vibration={"bogus": 1})

@api("env", "ride env: negative suspension stiffness", "suspension_stiffness_N_per_m", "-5")
def _():
    from crashseat_env.envs.ride_env import CrashSeatRideEnv
    return CrashSeatRideEnv(suspension_stiffness_N_per_m=-5.0)

@api("env", "ride env: the crash task's observation mode", "observe", "basic")
def _():
    from crashseat_env.envs.ride_env import CrashSeatRideEnv
    return CrashSeatRideEnv(observe="basic")


# ------------------------------------------------------------ vector env

@api("vector env", "zero systems", "num_envs", "0")
def _():
    return CrashSeatVectorEnv(0)

@api("vector env", "more systems than the stated bound (2^20 + 1)", "num_envs", "1048577")
def _():
    return CrashSeatVectorEnv(2 ** 20 + 1)

@api("vector env", "complex actions", "actions", "real numbers")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.step(np.array([[0.1 + 1j], [0.0]]))

@api("vector env", "fractional num_envs", "num_envs", "2.5")
def _():
    return CrashSeatVectorEnv(2.5)

@api("vector env", "num_envs as a string", "num_envs", "4")
def _():
    return CrashSeatVectorEnv("4")

@api("vector env", "num_envs a bool", "num_envs", "True")
def _():
    return CrashSeatVectorEnv(True)

@api("vector env", "unknown keyword", "foo", "valid")
def _():
    return CrashSeatVectorEnv(2, foo=1)

@api("vector env", "unknown keyword through make_vec", "foo", "valid")
def _():
    return gym.make_vec("CrashSeat-v1", num_envs=2, foo=1)

@api("vector env", "unknown autoreset_mode", "autoreset_mode", "sometimes")
def _():
    return CrashSeatVectorEnv(2, autoreset_mode="sometimes")

@api("vector env", "autoreset_mode of the wrong type", "autoreset_mode", "5")
def _():
    return CrashSeatVectorEnv(2, autoreset_mode=5)

@api("vector env", "2 occupants for 3 systems", "occupant", "3")
def _():
    return CrashSeatVectorEnv(3, occupant=["5F", "50M"])

@api("vector env", "reset_mask of shape (3,) for 2", "reset_mask", "(3,)")
def _():
    env = CrashSeatVectorEnv(2)
    return env.reset(options={"reset_mask": np.ones(3, bool)})

@api("vector env", "reset_mask of shape (2, 1)", "reset_mask", "(2, 1)")
def _():
    env = CrashSeatVectorEnv(2)
    return env.reset(options={"reset_mask": np.ones((2, 1), bool)})

@api("vector env", "reset_mask of int dtype", "reset_mask", "int")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.reset(options={"reset_mask": np.array([1, 0])})

@api("vector env", "reset_mask of float dtype", "reset_mask", "float")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.reset(options={"reset_mask": np.array([1.0, 0.0])})

@api("vector env", "3 per-system reset values for 2 systems", "occupant", "3")
def _():
    env = CrashSeatVectorEnv(2)
    return env.reset(options={"occupant": ["5F", "50M", "95M"]})

@api("vector env", "unknown pulse in reset options", "pulse", "bumpy")
def _():
    env = CrashSeatVectorEnv(2)
    return env.reset(options={"pulse": "bumpy"})

@api("vector env", "step before reset", "reset")
def _():
    env = CrashSeatVectorEnv(2)
    return env.step(np.zeros((2, 1)))

@api("vector env", "NaN action", "actions", "nan")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.step(np.array([[0.0], [nan]]))

@api("vector env", "inf actions", "actions", "inf")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.step(np.full((2, 1), inf))

@api("vector env", "actions of shape (3, 1) for 2", "actions", "(3, 1)")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.step(np.zeros((3, 1)))

@api("vector env", "actions of shape (2, 2)", "actions", "(2, 2)")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.step(np.zeros((2, 2)))

@api("vector env", "actions of string dtype", "actions")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.step(np.array([["a"], ["b"]]))

@api("vector env", "actions None", "actions")
def _():
    env = CrashSeatVectorEnv(2)
    env.reset(seed=0)
    return env.step(None)

@api("vector env", "step after the episode ended (DISABLED autoreset)", "DISABLED", "reset")
def _():
    env = CrashSeatVectorEnv(1, autoreset_mode="Disabled", max_episode_s=0.005)
    env.reset(seed=0)
    for _ in range(6): env.step(np.zeros((1, 1)))


# ----------------------------------------------------------- SB3 adapter

@api("SB3 adapter", "autoreset_mode given to the adapter", "autoreset_mode")
def _():
    return make_sb3_vec_env(2, autoreset_mode="next_step")

@api("SB3 adapter", "unknown keyword", "foo", "valid")
def _():
    return make_sb3_vec_env(2, foo=1)

@api("SB3 adapter", "zero systems", "num_envs", "0")
def _():
    return make_sb3_vec_env(0)

@api("SB3 adapter", "NaN action", "actions", "nan")
def _():
    v = make_sb3_vec_env(2)
    v.reset()
    return v.step(np.array([[0.0], [nan]]))

@api("SB3 adapter", "3 actions for 2 systems", "actions")
def _():
    v = make_sb3_vec_env(2)
    v.reset()
    return v.step(np.zeros(3))

@api("SB3 adapter", "step before reset", "reset")
def _():
    v = make_sb3_vec_env(2)
    return v.step(np.zeros((2, 1)))

def _then_reset_vec(v):
    return v.reset()


@api("SB3 adapter", "unknown reset option key", "bogus", followup=_then_reset_vec, unknown_name=True)
def _():
    v = make_sb3_vec_env(2)
    v.set_options({"bogus": 1})
    return v

@api("SB3 adapter", "negative seed", "seed", "-1", followup=_then_reset_vec)
def _():
    v = make_sb3_vec_env(2)
    v.seed(-1)
    return v

@api("SB3 adapter", "non-integer seed", "seed", "abc")
def _():
    v = make_sb3_vec_env(2)
    return v.seed("abc")

@api("SB3 adapter", "arguments to env_method reset", "reset")
def _():
    v = make_sb3_vec_env(2)
    return v.env_method("reset", seed=1)

@api("SB3 adapter", "set_attr on part of the batch", "indices")
def _():
    v = make_sb3_vec_env(2)
    return v.set_attr("sensor_noise_std", 0.1, indices=[0])


# -------------------------------------------------------------- evaluate

@api("evaluate", "oracle solved in 0 worker processes", "workers", "0")
def _():
    from crashseat_env.baselines.oracle import solve_batch
    return solve_batch(make_params(occupant=["50M", "95M"], absorber="mrea"), workers=0)

@api("evaluate", "unknown policy name", "skyhook-foo", "valid")
def _():
    return get_policy("skyhook-foo")

@api("evaluate", "policy of the wrong type", "policy", "42")
def _():
    return get_policy(42)

@api("evaluate", "soft-landing margin beyond the stroke", "margin_m")
def _():
    return FeedbackLaw("soft-landing", margin_m=0.5)

@api("evaluate", "parameter the VLEA does not have", "unknown parameter", "gain")
def _():
    return FeedbackLaw("vlea", gain=1.0)

@api("evaluate", "empty occupant list", "occupants")
def _():
    return ev.make_grid([], ["paper"], [0])

@api("evaluate", "empty pulse list", "pulses")
def _():
    return ev.make_grid(["50M"], [], [0])

@api("evaluate", "non-numeric equipment", "equipment", "heavy")
def _():
    return ev.make_grid(["50M"], ["paper"], ["heavy"])

@api("evaluate", "empty scenario list", "scenarios")
def _():
    return ev.run_policy(get_policy("passive"), [])

@api("evaluate", "scenarios as strings, not dicts", "scenario")
def _():
    return ev.run_policy(get_policy("passive"), ["50M"])

@api("evaluate", "scenario without occupant", "occupant")
def _():
    return ev.run_policy(get_policy("passive"), [{"pulse": "paper"}])

@api("evaluate", "unknown occupant in a scenario", "occupant", "7F")
def _():
    return ev.run_policy(get_policy("passive"), [{"occupant": "7F", "pulse": "paper"}])

@api("evaluate", "a policy that returns NaN", "policy", "non-finite")
def _():
    return ev.run_policy(get_policy(lambda obs: np.full(len(obs), nan)), ev.make_grid(["50M"], ["paper"], [0]))

@api("evaluate", "a policy that returns 3 forces for 1 system", "policy", "shape")
def _():
    return ev.run_policy(get_policy(lambda obs: np.zeros(3)), ev.make_grid(["50M"], ["paper"], [0]))

@api("evaluate", "model file that does not exist", "missing.zip", "does not exist")
def _(TMP):
    return load_sb3_policy(TMP / "missing.zip")

@api("evaluate", "model zip of random bytes", "random.zip")
def _(TMP):
    return load_sb3_policy(TMP / "random.zip")

@api("evaluate", "a valid zip that is not an SB3 model", "notsb3.zip")
def _(TMP):
    return load_sb3_policy(TMP / "notsb3.zip")

@api("evaluate", "PPO model trained on Pendulum-v1 (obs (3,))", "pendulum.zip", "(3,)", needs_models=True)
def _(TMP):
    return load_sb3_policy(TMP / "pendulum.zip")

@api("evaluate", "PPO model for observe='full' (obs (27,))", "fullobs.zip", "(27,)", needs_models=True)
def _(TMP):
    return load_sb3_policy(TMP / "fullobs.zip")

@api("evaluate", "model with a corrupt model.obs_stats.json beside it", "obs_stats.json", needs_models=True)
def _(TMP):
    return load_sb3_policy(TMP / "badstats" / "model.zip")

@api("evaluate", "model with normalisation statistics for 27 observations", "statistics", "27", needs_models=True)
def _(TMP):
    return load_sb3_policy(TMP / "otherstats" / "model.zip")

@api("evaluate", "model with only an old vecnormalize.pkl beside it (loading it would run pickle)", "pickle",
     needs_models=True)
def _(TMP):
    return load_sb3_policy(TMP / "picklestats" / "model.zip")

def _shipped_copy(TMP, name: str, edit) -> Path:
    """A copy of the shipped ``pretrained`` unit in ``TMP/name``, its manifest changed by ``edit(dict)``."""
    import json
    import shutil

    from crashseat_env.agents import PRETRAINED_MODELS
    from crashseat_env.agents.pipeline import settings_path

    src = PRETRAINED_MODELS["pretrained"]
    folder = TMP / name
    folder.mkdir(exist_ok=True)
    for f in src.parent.glob("model.*"):
        shutil.copy(f, folder / f.name)
    side = settings_path(folder / src.name)
    manifest = json.loads(side.read_text())
    edit(manifest)
    side.write_text(json.dumps(manifest))
    return folder / src.name

@api("evaluate", "model unit whose statistics file does not match its manifest's SHA-256", "does not match its manifest")
def _(TMP):
    def edit(m):
        m["sha256"]["model.obs_stats.json"] = "0" * 64
    return load_sb3_policy(_shipped_copy(TMP, "badhash", edit))

@api("evaluate", "model whose manifest names another task version (CrashSeat-v0)", "CrashSeat-v0", "allow_other_env")
def _(TMP):
    return load_sb3_policy(_shipped_copy(TMP, "oldenv", lambda m: m.update(env_id="CrashSeat-v0")))

@api("evaluate", "model trained with normalisation whose statistics are missing", "statistics", "missing")
def _(TMP):
    path = _shipped_copy(TMP, "nostats", lambda m: None)
    path.with_name("model.obs_stats.json").unlink()
    return load_sb3_policy(path)

@api("evaluate", "model whose manifest's history_lags was edited by hand (its settings_sha256 was not)",
     "settings_sha256", "history_lags edited")
def _(TMP):
    return load_sb3_policy(_shipped_copy(TMP, "editedlags", lambda m: m.update(history_lags=[1, 2, 3, 4])))

# hostile and broken controllers: every one refused in one line naming the policy
_ONE = ev.make_grid(["50M"], ["paper"], [0])


class _Cheat(Policy):
    name = "cheat"
    uses_scenario = True

    def act(self, obs, scenario):
        scenario.params.pulse_table[:] = 0.0
        return np.full(len(obs), 2000.0)


class _Peek(Policy):
    name = "peek"

    def act(self, obs, scenario):
        return np.full(len(obs), 100.0 * float(scenario.params.pulse_peak_g[0]))


@api("evaluate", "a policy that rewrites the pulse it is scored on (Cheat)", "cheat", "read-only")
def _():
    return ev.run_policy(_Cheat(), _ONE)

@api("evaluate", "a policy that reads the future pulse without declaring uses_scenario (Peek)", "peek", "withheld")
def _():
    return ev.run_policy(_Peek(), _ONE)

@api("evaluate", "a causal score below the oracle bound by more than its tolerance", "too-good", "0.900",
     "oracle bound")
def _():
    rec = {"policy": "too-good", "causal": True, "occupant": "50M", "pulse": "paper", "equipment_kg": 0.0,
           "peak_lumbar_N": 900.0, "end_stop_hit": False}
    return ev.attach_bound([rec], {("50M", "paper", 0.0): 1000.0}, tolerance=BOUND_TOLERANCE)

@api("evaluate", "a policy that raises ZeroDivisionError", "policy", "ZeroDivisionError")
def _():
    return ev.run_policy(get_policy(lambda obs: 1 / 0), _ONE)

@api("evaluate", "a policy that raises KeyError", "policy", "KeyError")
def _():
    return ev.run_policy(get_policy(lambda obs: {}["force"]), _ONE)

@api("evaluate", "a policy that raises SystemExit(0)", "policy", "SystemExit")
def _():
    return ev.run_policy(get_policy(lambda obs: sys.exit(0)), _ONE)

@api("evaluate", "a policy function of two arguments", "policy", "cannot be called as f(obs)")
def _():
    return get_policy(lambda obs, scenario: obs[:, 0])

@api("evaluate", "a policy that returns None", "policy", "returned None")
def _():
    return ev.run_policy(get_policy(lambda obs: None), _ONE)

@api("evaluate", "a policy that returns a string", "policy", "returned a str")
def _():
    return ev.run_policy(get_policy(lambda obs: "9000"), _ONE)

@api("evaluate", "a policy that returns an object array", "policy", "object")
def _():
    return ev.run_policy(get_policy(lambda obs: np.array([object()] * len(obs))), _ONE)

@api("evaluate", "a policy that returns complex forces (5000+1j)", "policy", "complex")
def _():
    return ev.run_policy(get_policy(lambda obs: np.full(len(obs), 5000 + 1j)), _ONE)

@api("evaluate", "an evaluation grid of 120,000 scenarios", "grid", "120000", "100000")
def _():
    return ev.make_grid([f"{40 + 0.001 * i}" for i in range(30_000)], ["paper", "sled"], [0, 10])

_SMALL_EVAL = "--policy passive --occupants 50M --pulses paper --equipment 0 --no-oracle"

# ------------------------------------------------------------------- CLI
cli("CLI", "ride --policy bogus", "unknown ride controller", "bogus")
cli("CLI", "ride --policy ride-passive+vlea", "crash part on a controller without one", "ride-passive+vlea")
cli("CLI", "ride --flight-systems 0", "no flight segments", "--flight-systems")
cli("CLI", "ride --flight-systems 10000000", "ten million flight segments (memory without bound)", "--flight-systems",
    "10000")
cli("CLI", "soak --episodes 10000000000", "10^10 soak episodes", "--episodes", "1000000000")
cli("CLI", "evaluate --policy passive --policy passive --no-oracle", "the same policy twice (one row would be lost)",
    "passive", "given twice")
cli("CLI", "simulate --occupant 7F", "unknown occupant", "7F")
cli("CLI", "simulate --occupant 150", "occupant mass out of range", "150")
cli("CLI", "simulate --occupant nan", "NaN occupant mass", "nan")
cli("CLI", "simulate --occupant ''", "empty occupant list", "--occupant")
cli("CLI", "simulate --pulse bumpy", "unknown pulse", "bumpy")
cli("CLI", "simulate --pulse $TMP/missing.csv", "missing pulse CSV", "missing.csv")
cli("CLI", "simulate --pulse $TMP/unsorted.csv", "unsorted pulse CSV", "unsorted", "increasing")
cli("CLI", "simulate --equipment heavy", "non-numeric equipment", "--equipment", "heavy")
cli("CLI", "simulate --equipment -5", "negative equipment", "equipment", "-5")
cli("CLI", "simulate --dt 0", "dt zero", "dt")
cli("CLI", "simulate --dt nan", "dt NaN", "dt", "nan")
cli("CLI", "simulate --dt 1", "dt too large", "dt")
cli("CLI", "simulate --horizon 0", "horizon zero", "horizon")
cli("CLI", "simulate --horizon nan", "horizon NaN", "horizon", "nan")
cli("CLI", "simulate --horizon 1000", "horizon above 10 s", "horizon")
cli("CLI", "simulate --absorber mrea --force nan", "--force NaN", "--force", "nan")
cli("CLI", "simulate --absorber mrea --force inf", "--force inf", "--force", "inf")
cli("CLI", "simulate --absorber mrea --force abc", "--force non-numeric (argparse)", "--force", "abc")
cli("CLI", "simulate --absorber mrea", "--absorber mrea without --force", "--force")
cli("CLI", "simulate --absorber magnetic", "unknown absorber (argparse)", "--absorber", "magnetic")
cli("CLI", "simulate --leg wobbly", "unknown leg (argparse)", "--leg", "wobbly")
cli("CLI", "simulate --absorber mrea --force -5000", "negative MR command", "--force", "-5000")
cli("CLI", "evaluate --policy $TMP/nosuch.py:ctrl --no-oracle", "user controller file missing",
    "nosuch.py", "does not exist")
cli("CLI", "simulate --absorber mrea --force 1e9", "MR command far above 15 kN", "--force")
cli("CLI", "simulate --horizon 1e-9", "horizon shorter than one step", "horizon_s")
cli("CLI", "simulate --equipment 20 --equipment-on lap", "unknown equipment place (argparse)",
    "--equipment-on", "lap")
cli("CLI", "simulate --json $TMP/missing/x.json", "--json into a missing folder",
    "does not exist", no_output=["$TMP/missing/x.json"])
cli("CLI", "simulate --plot $TMP/missing/x.png", "--plot into a missing folder",
    "does not exist", no_output=["$TMP/missing/x.png"])
cli("CLI", "simulate --json $TMP/readonly/sim.json", "--json into a folder with mode 0o500",
    "not writable", readonly="$TMP/readonly/sim.json")
cli("CLI", "simulate --plot $TMP/readonly/sim.png", "--plot into a folder with mode 0o500",
    "not writable", readonly="$TMP/readonly/sim.png")
cli("CLI", "simulate --json $TMP/adir", "--json path that is a folder", "folder", "adir")
cli("CLI", "simulate --plot $TMP/adir", "--plot path that is a folder", "folder", "adir")
cli("CLI", "simulate --json $TMP/afile.txt/x.json", "--json under a regular file",
    "afile.txt", no_output=["$TMP/afile.txt/x.json"])
cli("CLI", "simulate --json $TMP/$LONGNAME.json", "--json file name of 300 characters ($LONGNAME)",
    "json", no_output=["$TMP/$LONGNAME.json"])
cli("CLI", "simulate --json $TMP/both.json --plot $TMP/both.xyz", "--plot with an unsupported extension (with --json)",
    "--plot", "xyz", no_output=["$TMP/both.json", "$TMP/both.xyz"])
cli("CLI", f"evaluate {_SMALL_EVAL.replace('passive', 'bogus')}", "unknown policy", "bogus")
cli("CLI", f"evaluate {_SMALL_EVAL} --stats $TMP/stats.json", "--stats without a model .zip", "--stats")
cli("CLI", f"evaluate {_SMALL_EVAL} --noise -0.5", "negative --noise", "--noise", "-0.5")
cli("CLI", f"evaluate {_SMALL_EVAL} --lag 3", "--lag of 3 s", "--lag", "3")
cli("CLI", f"evaluate {_SMALL_EVAL} --oracle-workers 2", "--oracle-workers with --no-oracle", "--oracle-workers",
    "--no-oracle")
cli("CLI", "evaluate --policy passive --occupants 50M --pulses paper --equipment 0 --oracle-workers 0",
    "--oracle-workers of 0", "--oracle-workers", "0")
cli("CLI", "score bogus --suite held-out --condition nominal", "score: unknown policy", "bogus")
cli("CLI", "evaluate --policy $TMP/missing.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
    "missing model file", "missing.zip")
cli("CLI", "evaluate --policy $TMP/random.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
    "corrupt model zip (random bytes)", "random.zip")
cli("CLI", "evaluate --policy $TMP/pendulum.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
    "model for another observation space (Pendulum-v1)", "pendulum.zip", "(3,)", needs_models=True)
cli("CLI", "evaluate --policy $TMP/fullobs.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
    "model for observe='full'", "fullobs.zip", "(27,)", needs_models=True)
cli("CLI", "evaluate --policy passive --occupants '' --pulses paper --no-oracle", "empty occupant list",
    "--occupants")
cli("CLI", "evaluate --policy passive --occupants 5F,7F --pulses paper --no-oracle", "unknown occupant in the list",
    "7F")
cli("CLI", "evaluate --policy passive --occupants 50M --pulses paper,bumpy --no-oracle", "unknown pulse in the list",
    "bumpy")
cli("CLI", "evaluate --policy passive --occupants 50M --pulses , --no-oracle", "pulse list of only commas",
    "--pulses")
cli("CLI", "evaluate --policy passive --occupants 50M --pulses paper --equipment 0,x --no-oracle",
    "non-numeric equipment in the list", "--equipment", "0,x")
# evaluate creates a missing output folder (issue 32); it refuses one it cannot create, before any work
cli("CLI", f"evaluate {_SMALL_EVAL} --json $TMP/afile.txt/r.json",
    "--json under a regular file", "--json", "afile.txt", no_output=["$TMP/afile.txt/r.json"])
cli("CLI", f"evaluate {_SMALL_EVAL} --csv $TMP/afile.txt/sub/r.csv",
    "--csv two folders under a regular file", "--csv", "afile.txt", "cannot create the folder",
    no_output=["$TMP/afile.txt/sub/r.csv"])
cli("CLI", f"evaluate {_SMALL_EVAL} --plots $TMP/afile.txt/plots", "--plots folder under a regular file",
    "--plots", "afile.txt", "cannot create the folder", no_output=["$TMP/afile.txt/plots"])
cli("CLI", f"evaluate {_SMALL_EVAL} --plots $TMP/readonly/plots", "--plots folder to create in a folder with mode "
    "0o500", "--plots", "not writable", readonly="$TMP/readonly/plots")
cli("CLI", f"evaluate {_SMALL_EVAL} --json $TMP/new/", "--json path ending in a slash", "--json",
    "names a folder", no_output=["$TMP/new"])
cli("CLI", f"evaluate {_SMALL_EVAL} --plots $TMP/afile.txt",
    "--plots pointing at a regular file", "--plots", "afile.txt")
cli("CLI", f"evaluate {_SMALL_EVAL} --csv $TMP/adir", "--csv path that is a folder", "folder", "adir")
cli("CLI", f"evaluate {_SMALL_EVAL} --json $TMP/readonly/eval.json",
    "--json into a folder with mode 0o500", "not writable", readonly="$TMP/readonly/eval.json")
cli("CLI", f"evaluate {_SMALL_EVAL} --csv $TMP/readonly/eval.csv",
    "--csv into a folder with mode 0o500", "not writable", readonly="$TMP/readonly/eval.csv")
cli("CLI", f"evaluate {_SMALL_EVAL} --plots $TMP/readonly_plots",
    "--plots into a folder with mode 0o500", "not writable", readonly="$TMP/readonly_plots")
cli("CLI", "validate --quick --docs $TMP/missing", "--docs folder missing", "does not exist")
cli("CLI", "validate --quick --json $TMP/missing/v.json", "--json into a missing folder",
    "does not exist", no_output=["$TMP/missing/v.json"])
cli("CLI", "reproduce --docs $TMP/missing", "--docs folder missing", "does not exist")
cli("CLI", "bench --quick --json $TMP/missing/b.json", "--json into a missing folder",
    "does not exist", no_output=["$TMP/missing/b.json"])
cli("CLI", "fly", "unknown subcommand (argparse)", "invalid choice", "fly")
cli("CLI", "", "no subcommand (argparse)", "required")
cli("CLI", "simulate --bogus 1", "unknown flag (argparse)", "unrecognized", "--bogus")
cli("CLI", "evaluate --polcy passive", "misspelt flag (argparse)", "unrecognized", "--polcy")

# `crashseat sweep SPEC.toml` reads its spec with sweep.read_spec before Ray starts: a key set in two places
@api("CLI", "sweep spec: a [grid] key that entry 'fast' sets too (the entry's value would never run)",
     "algo_kwargs.learning_rate", "entry 'fast'", "[grid]")
def _(TMP):
    (TMP / "sweep_entry_grid.toml").write_text('name = "s"\nseeds = [0]\n[entries.fast]\nalgo_kwargs.learning_rate'
                                               ' = 1e-3\n[grid]\n"algo_kwargs.learning_rate" = [1e-4, 3e-4]\n')
    return sweep.read_spec(TMP / "sweep_entry_grid.toml")

@api("CLI", "sweep spec: a [grid] key given quoted and as [grid.algo_kwargs] (one would be dropped)",
     "algo_kwargs.learning_rate", "given twice", '"algo_kwargs.learning_rate"', "[grid.algo_kwargs]")
def _(TMP):
    (TMP / "sweep_grid_twice.toml").write_text('name = "s"\nseeds = [0]\n[grid]\n"algo_kwargs.learning_rate" = '
                                               '[1e-4]\n[grid.algo_kwargs]\nlearning_rate = [3e-4, 1e-3]\n')
    return sweep.read_spec(TMP / "sweep_grid_twice.toml")

@api("CLI", "sweep spec: an entry key given quoted and nested (one would be dropped)",
     "algo_kwargs.gamma", "given twice", "[entries.a]")
def _(TMP):
    (TMP / "sweep_entry_twice.toml").write_text('name = "s"\nseeds = [0]\n[entries.a]\n"algo_kwargs.gamma" = 0.9\n'
                                                'algo_kwargs = {gamma = 0.99}\n')
    return sweep.read_spec(TMP / "sweep_entry_twice.toml")

@api("CLI", "sweep spec: a [search.space] key given quoted and nested (one would be dropped)",
     "algo_kwargs.gamma", "given twice", "[search.space]")
def _(TMP):
    (TMP / "sweep_space_twice.toml").write_text('name = "s"\nseeds = [0]\n[search.space]\n"algo_kwargs.gamma" = '
                                                '{uniform = [0.9, 0.95]}\n'
                                                'algo_kwargs.gamma = {uniform = [0.99, 0.999]}\n')
    return sweep.read_spec(TMP / "sweep_space_twice.toml")

@api("CLI", "sweep spec: two entries with identical overrides (identical trials)", "entries 'a' and 'b'",
     "same train.py config")
def _(TMP):
    (TMP / "sweep_same_entries.toml").write_text('name = "s"\nseeds = [0]\n[entries.a]\nnum_envs = 8\n'
                                                 '[entries.b]\nnum_envs = 8\n')
    return sweep.read_spec(TMP / "sweep_same_entries.toml")

# -------------------------------------------------------------- train.py (run as `python train.py ...`)
cli("train.py", "train.py --algo a2c", "unknown algorithm (argparse)", "invalid choice", "a2c")
cli("train.py", "train.py --total-timesteps 0 --out $TMP/runs", "zero budget", "total_timesteps", "0")
cli("train.py", "train.py --num-envs -3 --out $TMP/runs", "negative number of envs", "num_envs", "-3")
cli("train.py", "train.py --bogus 1", "unknown option (argparse)", "unrecognized", "--bogus")
cli("train.py", "train.py --background-workers -1 --out $TMP/runs", "negative number of background workers",
    "background_workers", "-1")
cli("train.py", "train.py --name ../../escape --out $TMP/runs", "run name escaping --out",
    "plain folder name", "../../escape")
cli("train.py", "train.py --name $TMP/elsewhere --out $TMP/runs", "absolute run name (a folder outside --out)",
    "plain folder name", "$TMP/elsewhere", no_output=["$TMP/elsewhere"])
cli("train.py", "train.py --config $TMP/missing.toml", "missing config file", "config file", "missing.toml")
cli("train.py", "train.py --config $TMP/unknown_key.toml --out $TMP/runs", "config file with an unknown key",
    "unknown config key", "lerning_rate")
cli("train.py", "train.py --config $TMP/wrong_type.toml --out $TMP/runs", "config value of the wrong type",
    "net", "big")
cli("train.py", "train.py --config $TMP/bad.toml", "config file that is not TOML", "not valid TOML")
cli("train.py", "train.py --config $TMP/bad_range.toml --out $TMP/runs", "randomisation range out of bounds",
    "occupant_mass_kg")
cli("train.py", "train.py --config $TMP/bad_algo_kwargs.toml --out $TMP/runs",
    "misspelt algorithm argument in algo_kwargs", "unknown algo_kwargs", "gama")
cli("train.py", "train.py --config $TMP/bad_policy_kwargs.toml --out $TMP/runs",
    "unknown policy argument in policy_kwargs", "unknown policy_kwargs", "log_std")
cli("train.py", "train.py --config $TMP/bad_gamma.toml --out $TMP/runs", "non-numeric gamma in algo_kwargs",
    "gamma", "high")
cli("train.py", "train.py --config $TMP/bad_repeat.toml --out $TMP/runs", "action_repeat of 0", "action_repeat", "0")
cli("train.py", "train.py --config $TMP/bad_schedule.toml --out $TMP/runs", "unknown learning-rate schedule",
    "lr_schedule", "cosine")
cli("train.py", "train.py --config $TMP/bad_history.toml --out $TMP/runs", "history lag of 0",
    "history_lags", "[0, 5]")
cli("train.py", "train.py --config $TMP/bad_imitation.toml --out $TMP/runs", "oracle warm start with SAC",
    "imitation_scenarios needs algo ppo", "sac")
cli("train.py", "train.py --config $TMP/bad_teacher.toml --out $TMP/runs --no-final-eval", "imitation teacher that "
    "reads the scenario", "not causal", "constant-ideal")
cli("train.py", "train.py --config $TMP/bad_ride_teacher.toml --out $TMP/runs --no-final-eval", "crash-task teacher "
    "for the ride task", "unknown ride controller", "mpc")
cli("train.py", "train.py --config $TMP/bad_dagger.toml --out $TMP/runs", "DAgger rounds without a teacher",
    "imitation_rounds", "3")
cli("train.py", "train.py --export-pretrained pretrained-ride", "ride export from a crash run",
    "ships a policy of task 'ride-crash'", "crash")
cli("train.py", "train.py --config $TMP/bad_eval_condition.toml --out $TMP/runs", "unknown evaluation condition",
    "eval_condition", "noisy")
cli("train.py", "train.py --config $TMP/bad_select_by.toml --out $TMP/runs", "unknown model selection",
    "select_by", "best")
cli("train.py", "train.py --config $TMP/bad_validation.toml --out $TMP/runs", "empty validation set",
    "validation_scenarios", "0")
cli("train.py", "train.py --export-pretrained robust", "unknown pretrained name (argparse)",
    "invalid choice", "robust")
cli("train.py", "train.py --resume $TMP/adir", "--resume folder without a checkpoint", "holds no run")
cli("train.py", "train.py --resume $TMP/nowhere", "--resume folder that does not exist", "holds no run")
cli("train.py", "train.py --out $TMP/existing_run_parent", "run folder exists (no --force)", "already exists")
cli("train.py", "train.py --force --out $TMP/existing_run_parent", "--force on a folder that is not a run (no "
    "config.json): clearing it would delete its files", "holds no train.py run", "refusing to clear")

# `python train.py --resume RUN ...` checks the options given again against the run's saved config.json with
# TrainConfig.resumed (a run folder to resume is not among the fixtures)
@api("train.py", "--resume with another --algo than the run's", "--algo", "sac", "conflicts", "ppo")
def _():
    return TrainConfig.from_flat(algo="ppo").resumed({"algo": "sac"})

@api("train.py", "--resume with another --seed than the run's", "--seed", "1", "conflicts", "seed 0")
def _():
    return TrainConfig.from_flat(seed=0).resumed({"seed": 1})

@api("train.py", "--resume with a smaller --total-timesteps than the run's (a larger one is taken)",
     "--total-timesteps", "1024", "conflicts", "4096")
def _():
    return TrainConfig.from_flat(total_timesteps=4096).resumed({"total_timesteps": 1024})

@api("train.py", "--resume on a run whose only checkpoint is torn (a kill landed the new checkpoint.zip, not its "
     "manifest, and no earlier unit is kept)", "no complete checkpoint", "checkpoint.zip", "SHA-256 differs")
def _(TMP):
    import json

    from crashseat_env.agents.checkpoints import latest_checkpoint
    run = TMP / "torn_run"
    run.mkdir(exist_ok=True)
    (run / "checkpoint.crashseat.json").write_text(json.dumps({"sha256": {"checkpoint.zip": "0" * 64}}))
    (run / "checkpoint.zip").write_bytes(b"a zip saved after its manifest")
    return latest_checkpoint(run)

@api("train.py", "--force, --resume or a plain start on a run folder another train.py is using (it holds "
     "RUN/.lock; the second train.py takes the same lock first)", "is in use by another run", "pid")
def _(TMP):
    from crashseat_env.agents.runlock import RunLock
    run = TMP / "busy_run"
    run.mkdir(exist_ok=True)
    with RunLock(run).acquire():
        return RunLock(run).acquire()


# ------------------------------------------------------------- the command ---
def cases() -> list[Case]:
    """The catalogue, in table order."""
    return list(_CASES)


def case_id(index: int, case: Case) -> str:
    """A case's id, as its row of the table: ``NNN-area-what-is-wrong``."""
    slug = re.sub(r"[^a-z0-9]+", "-", case.bad.lower()).strip("-")[:48].rstrip("-")
    return f"{index:03d}-{case.area.replace(' ', '-')}-{slug}"


def main(argv=None) -> int:
    """Run the catalogue and write (or, for a smoke run, print) the bad-input section of RELIABILITY.md.

    Checkout only: run it from the repository root as ``python -m tests.reliability_cases`` (``tests/`` is not
    installed).  A full run writes the checkout's docs/RELIABILITY.md, or ``--docs DIR``/RELIABILITY.md; a
    ``--quick`` run (the fast cases only: no subprocess, no SB3 model) prints its table and writes nothing unless
    ``--docs`` is given.  Exits 1 when a case is a PROBLEM (the document is written all the same), 2 on a bad
    option."""
    from crashseat_env.common.io import docs_folder

    ap = argparse.ArgumentParser(prog="python -m tests.reliability_cases", description=__doc__.splitlines()[0])
    ap.add_argument("--docs", help="docs folder whose RELIABILITY.md gets the bad-input section (default: the "
                                   "checkout's docs/ for a full run; for a --quick run nothing is written unless "
                                   "this is given)")
    ap.add_argument("--quick", action="store_true", help="only the fast cases (no subprocess, no SB3 model): a "
                                                         "smoke run that prints its table")
    ap.add_argument("--jobs", type=int, default=2, help="command-line cases run in parallel (default 2)")
    args = ap.parse_args(argv)
    try:
        if args.jobs < 1:
            raise ValueError(f"--jobs must be a positive integer, got {args.jobs}")
        docs = docs_folder(args.docs, quick=args.quick)
    except ValueError as exc:
        print(f"{ap.prog}: error: {exc}", file=sys.stderr)
        return 2
    selected = [c for c in cases() if not (args.quick and c.slow)]
    shown = reliability_doc.COMMAND + (" --quick" if args.quick else "") + (f" --docs {args.docs}" if args.docs
                                                                          else "")
    t0 = time.perf_counter()
    with Workspace(models=not args.quick) as ws:
        results = run_cases(selected, ws, jobs=args.jobs)
        text = reliability_doc.render_markdown(results, command=shown, readonly=ws.readonly_description(), root=ROOT)
    wall = time.perf_counter() - t0
    bad = [r for r in results if r.verdict != reliability_doc.OK]
    if docs is None:
        print(text)
        where = "no document written (pass --docs DIR)"
    else:
        where = f"wrote {reliability_doc.write(docs, text)}"
    print(f"{where}: {len(results)} cases in {wall:.0f} s, {len(results) - len(bad)} OK, {len(bad)} PROBLEM")
    for r in bad:
        print(f"  PROBLEM [{r.case.area}] {r.case.shown.replace(chr(10), '; ')}: {'; '.join(r.problems)}")
    return 1 if bad else 0


assert {c.area for c in _CASES} == set(AREAS), "every area of the catalogue has cases"

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
