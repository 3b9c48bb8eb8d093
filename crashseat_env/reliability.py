"""Reliability audit: every bad input we try, the error it gets, and ``docs/RELIABILITY.md``.

This module owns the catalogue of bad inputs (:func:`cases`: names, types,
ranges, NaN/inf, wrong shapes and dtypes, malformed CSV pulses, corrupt and
mismatched model files, unusable output paths, unknown keys), the harness
that performs each one and judges what happened (:func:`run_case`,
:func:`run_cases`), and the generator of ``docs/RELIABILITY.md``
(:func:`render_markdown`, :func:`main`).  Nothing in it is typed by hand into
the document; rerun it with::

    python -m crashseat_env.reliability [--out docs/RELIABILITY.md]

The project standard being checked: bad input gets a clear error naming the
parameter and the value, raised early -- never a NumPy traceback, silent NaN,
a hang, or a half-written file.  A case is **OK** when it raises
``ValueError``, ``TypeError``, ``RuntimeError`` or ``NonFiniteStateError``
(the CLI: exits 2 with a one-line message and no traceback) whose message
contains every fragment the case expects (the parameter and, where it is
printed verbatim, the value), raised from the package's own code (following
the exception's cause chain), with no NumPy ``RuntimeWarning`` on the way, no
output printed before the error (CLI) and no file or temporary file left
behind.  Anything else -- an ``IndexError``/``KeyError``/``UnicodeDecodeError``,
an error raised inside NumPy/SciPy/the standard library, a message that does
not say which parameter, a call that is accepted (silently, with NaN, or only
to fail later), a hang past the time limit, a partial file -- is a **PROBLEM**.

API cases run in-process (a ``SIGALRM`` time limit where available); CLI
cases run as ``python -m crashseat_env ...`` subprocesses of the working tree
with a timeout.  Fixture files (CSV pulses, a folder with mode 0o500, corrupt
and mismatched SB3 models) live in a fresh temporary folder, ``TMP`` in the
Python calls and ``$TMP`` on the command lines.
"""
from __future__ import annotations

import argparse
import ast
import contextlib
import datetime
import json
import math
import os
import platform
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import traceback
import warnings
import zipfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .io import source_checkout

#: The source checkout the ``train.py`` cases run in; None from an installed package (those cases are then
#: not run, and say so).
ROOT = source_checkout()
OK, PROBLEM = "OK", "PROBLEM"
API_TIMEOUT_S = 30.0
CLI_TIMEOUT_S = 120.0
MESSAGE_CHARS = 160
LONG_NAME = "a" * 300          # a file name over every common file system's 255-byte limit
COMMAND = "python -m crashseat_env.reliability"
AREAS = ("params", "pulses", "simulator", "env", "vector env", "SB3 adapter", "evaluate", "CLI", "train.py")


# ------------------------------------------------------------------ cases ---
@dataclass(frozen=True)
class Case:
    """One bad input.  API cases give ``call`` (Python source run with the names of
    :func:`namespace`); CLI cases give ``argv`` (after ``python -m crashseat_env``)."""

    area: str
    bad: str                      # what is wrong with the input, in words
    call: str = ""                # API: statements; the last expression's value is the result
    argv: tuple = ()              # CLI: arguments ($TMP and $LONGNAME are substituted)
    expect: tuple = ()            # fragments the message must contain (case-insensitive)
    followup: str = ""            # API: run if ``call`` is accepted, to show what happens later
    no_output: tuple = ()         # CLI: paths that must not exist afterwards (nor their temporary files)
    readonly: str = ""            # CLI: the output written into the 0o500 folder ($TMP/readonly/...)
    kind: str = "api"             # "api" or "cli"

    @property
    def shown(self) -> str:
        """The call or command line as shown in the table."""
        if self.kind == "api":
            return self.call
        words = [_shell_word(a) for a in self.argv]
        if self.argv[:1] == ("train.py",):
            return " ".join(["python"] + words)
        return " ".join(["crashseat"] + words)


def _shell_word(word: str) -> str:
    """``word`` as typed in a shell, leaving ``$TMP`` / ``$LONGNAME`` expandable."""
    if word and all(ch.isalnum() or ch in "@%+=:,./$_-" for ch in word):
        return word
    return shlex.quote(word)


def _a(area, call, bad, *expect, followup=""):
    return Case(area=area, bad=bad, call=call, expect=tuple(expect), followup=followup)


def _c(area, command, bad, *expect, no_output=(), readonly=""):
    return Case(area=area, bad=bad, argv=tuple(shlex.split(command)), expect=tuple(expect),
                no_output=tuple(no_output), readonly=readonly, kind="cli")


_SMALL_EVAL = "--policy passive --occupants 50M --pulses paper --equipment 0 --no-oracle"


def cases() -> list[Case]:
    """The catalogue of bad inputs, in table order."""
    P = "params"
    out = [
        # ------------------------------------------------------------ params
        _a(P, 'make_params(occupant="7F")', "unknown occupant preset", "occupant", "7F"),
        _a(P, 'make_params(occupant="")', "empty occupant name", "occupant"),
        _a(P, 'make_params(occupant=150)', "occupant mass above 130 kg", "occupant", "150"),
        _a(P, 'make_params(occupant=30)', "occupant mass below 40 kg", "occupant", "30"),
        _a(P, 'make_params(occupant=-70)', "negative occupant mass", "occupant", "-70"),
        _a(P, 'make_params(occupant=nan)', "NaN occupant mass", "occupant", "nan"),
        _a(P, 'make_params(occupant=inf)', "infinite occupant mass", "occupant", "inf"),
        _a(P, 'make_params(occupant=None)', "occupant of the wrong type", "occupant", "None"),
        _a(P, 'make_params(occupant=[])', "empty batch", "system"),
        _a(P, 'make_params(pulse="bumpy")', "unknown pulse name", "pulse", "bumpy"),
        _a(P, 'make_params(pulse=42)', "pulse of the wrong type", "pulse", "42"),
        _a(P, 'make_params(absorber="magnetic")', "unknown absorber", "absorber", "magnetic"),
        _a(P, 'make_params(leg="wobbly")', "unknown leg model", "leg", "wobbly"),
        _a(P, 'make_params(equipment_kg=-5)', "negative equipment mass", "equipment_kg", "-5"),
        _a(P, 'make_params(equipment_kg=nan)', "NaN equipment mass", "equipment_kg", "nan"),
        _a(P, 'make_params(equipment_kg=inf)', "infinite equipment mass", "equipment_kg", "inf"),
        _a(P, 'make_params(equipment_kg="heavy")', "non-numeric equipment mass", "equipment_kg", "heavy"),
        _a(P, 'make_params(seat_mass_kg=0)', "zero seat mass", "seat_mass_kg", "0"),
        _a(P, 'make_params(seat_mass_kg=-20)', "negative seat mass", "seat_mass_kg", "-20"),
        _a(P, 'make_params(seat_mass_kg=nan)', "NaN seat mass", "seat_mass_kg", "nan"),
        _a(P, 'make_params(seat_mass_kg=inf)', "infinite seat mass", "seat_mass_kg", "inf"),
        _a(P, 'make_params(k_lumbar=-162.8e3)', "negative stiffness", "k_lumbar"),
        _a(P, 'make_params(k_lumbar=0)', "zero stiffness", "k_lumbar"),
        _a(P, 'make_params(k_cervical=nan)', "NaN stiffness", "k_cervical", "nan"),
        _a(P, 'make_params(k_boot=inf)', "infinite stiffness", "k_boot", "inf"),
        _a(P, 'make_params(k_lumbar="stiff")', "non-numeric stiffness", "k_lumbar", "stiff"),
        _a(P, 'make_params(c_lumbar=-1)', "negative damping", "c_lumbar", "-1"),
        _a(P, 'make_params(c_thoracic=nan)', "NaN damping", "c_thoracic", "nan"),
        _a(P, 'make_params(hip_damping=inf)', "infinite joint damping", "hip_damping", "inf"),
        _a(P, 'make_params(m_head=-5.1)', "negative segment mass", "m_head", "-5.1"),
        _a(P, 'make_params(m_thorax=0)', "zero segment mass", "m_thorax"),
        _a(P, 'make_params(m_pelvis=nan)', "NaN segment mass", "m_pelvis", "nan"),
        _a(P, 'make_params(m_thigh=inf)', "infinite segment mass", "m_thigh", "inf"),
        _a(P, 'make_params(flea_load_N=-1000)', "negative absorber load", "flea_load_N", "-1000"),
        _a(P, 'make_params(flea_load_N="high")', "non-numeric absorber load", "flea_load_N", "high"),
        _a(P, 'make_params(mr_lag_s=-0.01)', "negative MR lag", "mr_lag_s", "-0.01"),
        _a(P, 'make_params(equipment_thorax_fraction=2)', "fraction outside [0, 1]", "equipment_thorax_fraction"),
        _a(P, 'make_params(thigh_pelvis_fraction=-0.1)', "thigh split outside [0, 1]", "thigh_pelvis_fraction"),
        _a(P, 'make_params(equipment_kg=1000)', "a ton of equipment", "equipment_kg", "1000"),
        _a(P, 'make_params(seat_mass_kg=1e4)', "a 10 t seat", "seat_mass_kg"),
        _a(P, 'make_params(m_head=1000)', "a segment override making a 1071 kg occupant", "segment masses",
           "m_head"),
        _a(P, 'make_params(leg_coupled=0.5)', "a switch half on", "leg_coupled", "0.5"),
        _a(P, 'make_params(leg_count=0)', "no legs", "leg_count", "0"),
        _a(P, 'make_params(pulse=triangle(peak_g=80, dv_mps=45.72))', "80 g with 150 ft/s (blew up at step 37)",
           "pulse_dv_mps"),
        _a(P, 'make_params(pulse=triangle(peak_g=300, dv_mps=30.48))', "300 g with 100 ft/s", "pulse_peak_g"),
        _a(P, 'make_params(thigh_angle_rad=3)', "angle outside its range", "thigh_angle_rad", "3"),
        _a(P, 'make_params(stroke_limit_m=0)', "zero stroke limit", "stroke_limit_m"),
        _a(P, 'make_params(k_lumbr=150e3)', "unknown override key (typo)", "k_lumbr", "valid"),
        _a(P, 'make_params(occupant=["5F", "50M"], pulse=["paper", "sled", "severe"])',
           "mismatched sequence lengths", "occupant", "pulse"),
        _a(P, 'make_params(occupant=["5F", "50M"], k_lumbar=[1e5, 2e5, 3e5])',
           "override longer than the batch", "occupant", "k_lumbar"),
        # ------------------------------------------------------------ pulses
        _a("pulses", 'triangle(peak_g=48)', "one of peak/duration/dv (need two)", "peak_g", "duration_s", "dv_mps"),
        _a("pulses", 'triangle(peak_g=48, duration_s=0.054, dv_mps=12.7)', "all three of peak/duration/dv",
           "exactly two"),
        _a("pulses", 'triangle()', "none of peak/duration/dv", "exactly two"),
        _a("pulses", 'triangle(peak_g=-48, duration_s=0.054)', "negative peak", "peak_g", "-48"),
        _a("pulses", 'triangle(peak_g=48, duration_s=0)', "zero duration", "duration_s", "0"),
        _a("pulses", 'triangle(peak_g=nan, duration_s=0.054)', "NaN peak", "peak_g", "nan"),
        _a("pulses", 'triangle(peak_g=48, duration_s=inf)', "infinite duration", "duration_s", "inf"),
        _a("pulses", 'triangle(peak_g="big", duration_s=0.054)', "non-numeric peak", "peak_g", "big"),
        _a("pulses", 'half_sine(dv_mps=-12, duration_s=0.05)', "negative velocity change", "dv_mps", "-12"),
        _a("pulses", 'trapezoid(peak_g=40, duration_s=0.05, rise_fraction=0.7)', "rise fraction above 0.5",
           "rise_fraction", "0.7"),
        _a("pulses", 'trapezoid(peak_g=40, duration_s=0.05, rise_fraction=nan)', "NaN rise fraction",
           "rise_fraction", "nan"),
        _a("pulses", 'from_samples([0, 0.02, 0.01, 0.03], [0, 400, 200, 0])', "times not increasing",
           "increasing"),
        _a("pulses", 'from_samples([0, 0.01, 0.01, 0.02], [0, 300, 350, 0])', "duplicate times", "increasing"),
        _a("pulses", 'from_samples([0, 0.01, 0.02], [0, nan, 0])', "NaN acceleration", "nan"),
        _a("pulses", 'from_samples([0, 0.01, 0.02], [0, 300])', "t and a of different lengths", "samples"),
        _a("pulses", 'from_samples([0.0], [0.0])', "a single sample", "samples"),
        _a("pulses", 'from_samples([-0.01, 0, 0.01], [0, 300, 0])', "negative start time", "negative time"),
        _a("pulses", 'from_samples([0, 0.01, 0.02], [0, 300, 0], dt_s=0)', "zero resampling step", "dt_s", "0"),
        _a("pulses", 'from_samples([0, 1e-5, 100], [0, 300, 0])', "history needing 10 million samples",
           "dt_s", "samples"),
        _a("pulses", 'from_csv(TMP / "unsorted.csv")', "CSV rows 0,0 / 0.02,400 / 0.01,200 / 0.03,0 (unsorted)",
           "unsorted", "increasing"),
        _a("pulses", 'from_csv(TMP / "duplicate.csv")', "CSV with a repeated time 0.01", "duplicate",
           "increasing"),
        _a("pulses", 'from_csv(TMP / "nan_row.csv")', "CSV row 0.01,nan", "nan_row", "nan"),
        _a("pulses", 'from_csv(TMP / "inf_row.csv")', "CSV row 0.01,inf", "inf_row", "inf"),
        _a("pulses", 'from_csv(TMP / "empty.csv")', "empty CSV file", "empty.csv", "no data"),
        _a("pulses", 'from_csv(TMP / "header_only.csv")', "CSV with a header and no rows", "header_only.csv",
           "no data"),
        _a("pulses", 'from_csv(TMP / "nonnumeric.csv")', "CSV row 0.01,lots", "nonnumeric.csv", "line 3"),
        _a("pulses", 'from_csv(TMP / "one_row.csv")', "CSV with one data row", "one_row", "samples"),
        _a("pulses", 'from_csv(TMP / "semicolons.csv")', "CSV separated by semicolons", "semicolons.csv",
           "line 1"),
        _a("pulses", 'from_csv(TMP / "binary.csv")', "CSV of binary bytes (not text)", "binary.csv"),
        _a("pulses", 'from_csv(TMP / "missing.csv")', "CSV file that does not exist", "missing.csv",
           "does not exist"),
        _a("pulses", 'get_pulse(str(TMP / "folder.csv"))', "a folder named like a CSV", "folder.csv"),
        # --------------------------------------------------------- simulator
        _a("simulator", 'dyn.build_model(make_params(), dt=0)', "dt zero", "dt", "0"),
        _a("simulator", 'dyn.build_model(make_params(), dt=-1e-3)', "dt negative", "dt", "-0.001"),
        _a("simulator", 'dyn.build_model(make_params(), dt=nan)', "dt NaN", "dt", "nan"),
        _a("simulator", 'dyn.build_model(make_params(), dt=inf)', "dt infinite", "dt", "inf"),
        _a("simulator", 'dyn.build_model(make_params(), dt=0.1)', "dt too large (100 ms)", "dt", "0.1"),
        _a("simulator", 'dyn.build_model(make_params(), dt="1ms")', "dt non-numeric", "dt", "1ms"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))\n'
           's = dyn.initial_state(m)\ndyn.step(m, s, force_cmd=[5000, nan, 5000])', "force command NaN",
           "force_cmd", "nan"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))\n'
           's = dyn.initial_state(m)\ndyn.step(m, s, force_cmd=inf)', "force command inf", "force_cmd", "inf"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))\n'
           's = dyn.initial_state(m)\ndyn.step(m, s, force_cmd=np.zeros(4))', "force command of shape (4,) for 3",
           "force_cmd", "(4,)"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))\n'
           's = dyn.initial_state(m)\ndyn.step(m, s, force_cmd=np.zeros((3, 2)))', "force command of shape (3, 2)",
           "force_cmd", "(3, 2)"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))\n'
           's = dyn.initial_state(m)\ndyn.step(m, s, force_cmd=["a", "b", "c"])', "force command non-numeric",
           "force_cmd"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))\n'
           's = dyn.initial_state(m)\ndyn.step(m, s, force_cmd=np.full(3, 5000 + 1j))', "force command complex",
           "force_cmd"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))\n'
           's = dyn.initial_state(m)\ns.x[1, 3] = nan\ndyn.step(m, s)', "NaN injected in system 1's position",
           "non-finite", "system 1"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))\n'
           's = dyn.initial_state(m)\ns.t[2] = inf\ndyn.step(m, s)', "inf injected in system 2's clock",
           "non-finite", "system 2"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"], absorber="mrea"))\n'
           's = dyn.initial_state(m)\ns.mr_force_N[0] = nan\ndyn.step(m, s, 5000.0)',
           "NaN injected in system 0's MR force", "non-finite", "system 0"),
        _a("simulator", 'm = dyn.build_model(make_params(k_lumbar=1e300))\ndyn.step(m, dyn.initial_state(m))',
           "absurd stiffness 1e300 N/m (finite, positive)", "non-finite", "system 0"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M"]))\n'
           'dyn.step(m, dyn.initial_state(dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))))',
           "state of a 3-system model stepped with a 2-system model", "state"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))\n'
           'dyn.reset_systems(m, dyn.initial_state(m), np.array([True, False]))', "reset mask of shape (2,) for 3",
           "mask", "(2,)"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M", "95M"]))\n'
           'dyn.reset_systems(m, dyn.initial_state(m), np.array([0, 1, 2]))',
           "reset mask of int dtype (indices, not a bool mask)", "mask"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M"]))\n'
           'dyn.update_systems(m, [0, 1], make_params(occupant="95M"))', "2 indices for 1 parameter row", "indices"),
        _a("simulator", 'm = dyn.build_model(make_params(occupant=["5F", "50M"]))\n'
           'dyn.update_systems(m, [5], make_params(occupant="95M"))', "system index 5 in a batch of 2", "5"),
        # --------------------------------------------------------------- env
        _a("env", 'CrashSeatEnv(ocupant="5F")', "unknown keyword (typo)", "ocupant", "valid"),
        _a("env", 'gym.make("CrashSeat-v1", foo=1)', "unknown keyword through gym.make", "foo", "valid"),
        _a("env", 'CrashSeatEnv(num_envs=4)', "vector-only keyword on the single env", "num_envs"),
        _a("env", 'CrashSeatEnv(occupant="7F")', "unknown occupant", "occupant", "7F"),
        _a("env", 'CrashSeatEnv(pulse="bumpy")', "unknown pulse", "pulse", "bumpy"),
        _a("env", 'CrashSeatEnv(absorber="magnetic")', "unknown absorber", "absorber", "magnetic"),
        _a("env", 'CrashSeatEnv(equipment_kg=-5)', "negative equipment", "equipment_kg", "-5"),
        _a("env", 'CrashSeatEnv(seat_mass_kg=nan)', "NaN seat mass", "seat_mass_kg", "nan"),
        _a("env", 'CrashSeatEnv(mr_lag_s=-0.01)', "negative MR lag", "mr_lag_s", "-0.01"),
        _a("env", 'CrashSeatEnv(pulse={"shape": "square", "peak_g": 40, "duration_s": 0.05})',
           "unknown pulse shape", "shape", "square"),
        _a("env", 'CrashSeatEnv(pulse={"peak_g": 48, "duration_s": 0.054, "width": 1})', "unknown pulse key",
           "width"),
        _a("env", 'CrashSeatEnv(pulse={"peak_g": 48, "dv_ftps": "fast"})', "non-numeric pulse dv_ftps",
           "dv_ftps", "fast"),
        _a("env", 'CrashSeatEnv(dt=0)', "dt zero", "dt", "0"),
        _a("env", 'CrashSeatEnv(dt=nan)', "dt NaN", "dt", "nan"),
        _a("env", 'CrashSeatEnv(max_episode_s=0)', "max_episode_s zero", "max_episode_s", "0"),
        _a("env", 'CrashSeatEnv(max_episode_s=-1)', "max_episode_s negative", "max_episode_s", "-1"),
        _a("env", 'CrashSeatEnv(max_episode_s=nan)', "max_episode_s NaN", "max_episode_s", "nan"),
        _a("env", 'CrashSeatEnv(max_episode_s=inf)', "max_episode_s infinite", "max_episode_s", "inf"),
        _a("env", 'CrashSeatEnv(max_episode_s=100)', "max_episode_s above 10 s", "max_episode_s", "100"),
        _a("env", 'CrashSeatEnv(max_episode_s="long")', "max_episode_s non-numeric", "max_episode_s", "long"),
        _a("env", 'CrashSeatEnv(max_episode_s=1e-5)', "max_episode_s shorter than one 1 ms step",
           "max_episode_s", followup='env = _; env.reset(seed=0); env.step(np.zeros(1))[3]  # truncated?'),
        _a("env", 'CrashSeatEnv(action_space="discrete")', "unknown action_space", "action_space", "discrete"),
        _a("env", 'CrashSeatEnv(observe="pixels")', "unknown observe mode", "observe", "pixels"),
        _a("env", 'CrashSeatEnv(randomize=True, randomize_sampling="edges")', "unknown randomize sampling",
           "randomize_sampling", "edges"),
        _a("env", 'CrashSeatEnv(render_mode="ascii")', "unknown render_mode", "render_mode", "ascii"),
        _a("env", 'CrashSeatEnv(sensor_noise_std=-0.1)', "negative sensor noise", "sensor_noise_std", "-0.1"),
        _a("env", 'CrashSeatEnv(sensor_noise_std=nan)', "NaN sensor noise", "sensor_noise_std", "nan"),
        _a("env", 'CrashSeatEnv(sensor_noise_std="some")', "non-numeric sensor noise", "sensor_noise_std", "some"),
        _a("env", 'CrashSeatEnv(sensor_delay_steps=-1)', "negative sensor delay", "sensor_delay_steps", "-1"),
        _a("env", 'CrashSeatEnv(sensor_delay_steps=1.5)', "fractional sensor delay", "sensor_delay_steps", "1.5"),
        _a("env", 'CrashSeatEnv(sensor_delay_steps=5000)', "sensor delay above 1000 steps", "sensor_delay_steps",
           "5000"),
        _a("env", 'CrashSeatEnv(reward_weights={"peek": 1.0})', "unknown reward weight key", "peek", "valid"),
        _a("env", 'CrashSeatEnv(reward_weights={"peak": -1.0})', "negative reward weight", "peak", "-1"),
        _a("env", 'CrashSeatEnv(reward_weights={"iarv": nan})', "NaN reward weight", "iarv", "nan"),
        _a("env", 'CrashSeatEnv(reward_weights={"peak": "x"})', "non-numeric reward weight", "peak", "x"),
        _a("env", 'CrashSeatEnv(reward_weights=5)', "reward_weights not a dict", "reward_weights", "5"),
        _a("env", 'CrashSeatEnv(randomize="yes")', "randomize of the wrong type", "randomize", "yes"),
        _a("env", 'CrashSeatEnv(randomize={"mass": (50, 90)})', "unknown randomize key", "mass", "valid"),
        _a("env", 'CrashSeatEnv(randomize={"occupant_mass_kg": (110, 45)})', "randomize range low > high",
           "occupant_mass_kg"),
        _a("env", 'CrashSeatEnv(randomize={"occupant_mass_kg": (nan, 90)})', "randomize range with NaN",
           "occupant_mass_kg"),
        _a("env", 'CrashSeatEnv(randomize={"occupant_mass_kg": 70})', "randomize range not a pair",
           "occupant_mass_kg", "70"),
        _a("env", 'CrashSeatEnv(randomize={"occupant_mass_kg": (20, 60)})',
           "randomize range half outside 40-130 kg", "occupant_mass_kg",
           followup='env = _\nfor s in range(50): env.reset(seed=s)'),
        _a("env", 'CrashSeatEnv(randomize={"peak_g": (-10, 0)})', "randomize range of negative peaks", "peak_g",
           followup='_.reset(seed=0)'),
        _a("env", 'CrashSeatEnv(terminate_on_end_stop_mps=-1)', "negative end-stop speed",
           "terminate_on_end_stop_mps", "-1"),
        _a("env", 'env = CrashSeatEnv()\nenv.step(np.zeros(1))', "step before reset", "reset"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(options={"bogus": 1})', "unknown reset option key", "bogus",
           "valid"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(options={"reset_mask": np.ones(1, bool)})',
           "vector-only reset option", "reset_mask"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(options={"occupant": "7F"})', "bad scenario in reset options",
           "occupant", "7F"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(options={"randomize": "yes"})', "reset randomize not a bool",
           "randomize", "yes"),
        _a("env", 'CrashSeatEnv().reset(seed=-1)', "negative seed", "seed", "-1"),
        _a("env", 'CrashSeatEnv().reset(seed=1.5)', "non-integer seed", "seed", "1.5"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(seed=0)\nenv.step(np.array([nan]))', "NaN action", "action",
           "nan"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(seed=0)\nenv.step(np.array([-inf]))', "-inf action", "action",
           "inf"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(seed=0)\nenv.step(np.zeros(2))', "action of shape (2,)",
           "action", "(2,)"),
        _a("env", 'env = CrashSeatEnv()\nenv.reset(seed=0)\nenv.step("full")', "non-numeric action", "action",
           "full"),
        _a("env", 'env = CrashSeatEnv(max_episode_s=0.005)\nenv.reset(seed=0)\n'
           'for _ in range(6): env.step(np.zeros(1))', "step after the episode ended", "reset"),
        # -------------------------------------------------------- vector env
        _a("vector env", 'CrashSeatVectorEnv(0)', "zero systems", "num_envs", "0"),
        _a("vector env", 'CrashSeatVectorEnv(2.5)', "fractional num_envs", "num_envs", "2.5"),
        _a("vector env", 'CrashSeatVectorEnv("4")', "num_envs as a string", "num_envs", "4"),
        _a("vector env", 'CrashSeatVectorEnv(True)', "num_envs a bool", "num_envs", "True"),
        _a("vector env", 'CrashSeatVectorEnv(2, foo=1)', "unknown keyword", "foo", "valid"),
        _a("vector env", 'gym.make_vec("CrashSeat-v1", num_envs=2, foo=1)', "unknown keyword through make_vec",
           "foo", "valid"),
        _a("vector env", 'CrashSeatVectorEnv(2, autoreset_mode="sometimes")', "unknown autoreset_mode",
           "autoreset_mode", "sometimes"),
        _a("vector env", 'CrashSeatVectorEnv(2, autoreset_mode=5)', "autoreset_mode of the wrong type",
           "autoreset_mode", "5"),
        _a("vector env", 'CrashSeatVectorEnv(3, occupant=["5F", "50M"])', "2 occupants for 3 systems", "occupant",
           "3"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(options={"reset_mask": np.ones(3, bool)})',
           "reset_mask of shape (3,) for 2", "reset_mask", "(3,)"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(options={"reset_mask": np.ones((2, 1), bool)})',
           "reset_mask of shape (2, 1)", "reset_mask", "(2, 1)"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\n'
           'env.reset(options={"reset_mask": np.array([1, 0])})', "reset_mask of int dtype", "reset_mask", "int"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\n'
           'env.reset(options={"reset_mask": np.array([1.0, 0.0])})', "reset_mask of float dtype", "reset_mask",
           "float"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(options={"occupant": ["5F", "50M", "95M"]})',
           "3 per-system reset values for 2 systems", "occupant", "3"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(options={"pulse": "bumpy"})',
           "unknown pulse in reset options", "pulse", "bumpy"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.step(np.zeros((2, 1)))', "step before reset", "reset"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\nenv.step(np.array([[0.0], [nan]]))',
           "NaN action", "actions", "nan"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\nenv.step(np.full((2, 1), inf))',
           "inf actions", "actions", "inf"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\nenv.step(np.zeros((3, 1)))',
           "actions of shape (3, 1) for 2", "actions", "(3, 1)"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\nenv.step(np.zeros((2, 2)))',
           "actions of shape (2, 2)", "actions", "(2, 2)"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\nenv.step(np.array([["a"], ["b"]]))',
           "actions of string dtype", "actions"),
        _a("vector env", 'env = CrashSeatVectorEnv(2)\nenv.reset(seed=0)\nenv.step(None)', "actions None",
           "actions"),
        _a("vector env", 'env = CrashSeatVectorEnv(1, autoreset_mode="Disabled", max_episode_s=0.005)\n'
           'env.reset(seed=0)\nfor _ in range(6): env.step(np.zeros((1, 1)))',
           "step after the episode ended (DISABLED autoreset)", "DISABLED", "reset"),
        # ------------------------------------------------------- SB3 adapter
        _a("SB3 adapter", 'make_sb3_vec_env(2, autoreset_mode="next_step")', "autoreset_mode given to the adapter",
           "autoreset_mode"),
        _a("SB3 adapter", 'make_sb3_vec_env(2, foo=1)', "unknown keyword", "foo", "valid"),
        _a("SB3 adapter", 'make_sb3_vec_env(0)', "zero systems", "num_envs", "0"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.reset()\nv.step(np.array([[0.0], [nan]]))', "NaN action",
           "actions", "nan"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.reset()\nv.step(np.zeros(3))', "3 actions for 2 systems",
           "actions"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.step(np.zeros((2, 1)))', "step before reset", "reset"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.set_options({"bogus": 1})', "unknown reset option key",
           "bogus", followup="v.reset()"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.seed(-1)', "negative seed", "seed", "-1",
           followup="v.reset()"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.seed("abc")', "non-integer seed", "seed", "abc"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.env_method("reset", seed=1)', "arguments to env_method reset",
           "reset"),
        _a("SB3 adapter", 'v = make_sb3_vec_env(2)\nv.set_attr("sensor_noise_std", 0.1, indices=[0])',
           "set_attr on part of the batch", "indices"),
        # ---------------------------------------------------------- evaluate
        _a("evaluate", 'get_policy("skyhook-foo")', "unknown policy name", "skyhook-foo", "valid"),
        _a("evaluate", 'get_policy(42)', "policy of the wrong type", "policy", "42"),
        _a("evaluate", 'FeedbackLaw("soft-landing", margin_m=0.5)', "soft-landing margin beyond the stroke",
           "margin_m"),
        _a("evaluate", 'FeedbackLaw("vlea", gain=1.0)', "parameter the VLEA does not have", "unknown parameter",
           "gain"),
        _a("evaluate", 'ev.make_grid([], ["paper"], [0])', "empty occupant list", "occupants"),
        _a("evaluate", 'ev.make_grid(["50M"], [], [0])', "empty pulse list", "pulses"),
        _a("evaluate", 'ev.make_grid(["50M"], ["paper"], ["heavy"])', "non-numeric equipment", "equipment",
           "heavy"),
        _a("evaluate", 'ev.run_policy(get_policy("passive"), [])', "empty scenario list", "scenarios"),
        _a("evaluate", 'ev.run_policy(get_policy("passive"), ["50M"])', "scenarios as strings, not dicts",
           "scenario"),
        _a("evaluate", 'ev.run_policy(get_policy("passive"), [{"pulse": "paper"}])', "scenario without occupant",
           "occupant"),
        _a("evaluate", 'ev.run_policy(get_policy("passive"), [{"occupant": "7F", "pulse": "paper"}])',
           "unknown occupant in a scenario", "occupant", "7F"),
        _a("evaluate", 'ev.run_policy(get_policy(lambda obs: np.full(len(obs), nan)), ev.make_grid(["50M"], '
           '["paper"], [0]))', "a policy that returns NaN", "policy", "non-finite"),
        _a("evaluate", 'ev.run_policy(get_policy(lambda obs: np.zeros(3)), ev.make_grid(["50M"], ["paper"], [0]))',
           "a policy that returns 3 forces for 1 system", "policy", "shape"),
        _a("evaluate", 'load_sb3_policy(TMP / "missing.zip")', "model file that does not exist", "missing.zip",
           "does not exist"),
        _a("evaluate", 'load_sb3_policy(TMP / "random.zip")', "model zip of random bytes", "random.zip"),
        _a("evaluate", 'load_sb3_policy(TMP / "notsb3.zip")', "a valid zip that is not an SB3 model", "notsb3.zip"),
        _a("evaluate", 'load_sb3_policy(TMP / "pendulum.zip")', "PPO model trained on Pendulum-v1 (obs (3,))",
           "pendulum.zip", "(3,)"),
        _a("evaluate", 'load_sb3_policy(TMP / "fullobs.zip")', "PPO model for observe='full' (obs (27,))",
           "fullobs.zip", "(27,)"),
        _a("evaluate", 'load_sb3_policy(TMP / "badstats" / "model.zip")',
           "model with a corrupt model.vecnormalize.pkl beside it", "vecnormalize"),
        _a("evaluate", 'load_sb3_policy(TMP / "otherstats" / "model.zip")',
           "model with normalisation statistics for 27 observations", "vecnormalize", "27"),
        # --------------------------------------------------------------- CLI
        _c("CLI", "simulate --occupant 7F", "unknown occupant", "7F"),
        _c("CLI", "simulate --occupant 150", "occupant mass out of range", "150"),
        _c("CLI", "simulate --occupant nan", "NaN occupant mass", "nan"),
        _c("CLI", "simulate --occupant ''", "empty occupant list", "--occupant"),
        _c("CLI", "simulate --pulse bumpy", "unknown pulse", "bumpy"),
        _c("CLI", "simulate --pulse $TMP/missing.csv", "missing pulse CSV", "missing.csv"),
        _c("CLI", "simulate --pulse $TMP/unsorted.csv", "unsorted pulse CSV", "unsorted", "increasing"),
        _c("CLI", "simulate --equipment heavy", "non-numeric equipment", "--equipment", "heavy"),
        _c("CLI", "simulate --equipment -5", "negative equipment", "equipment", "-5"),
        _c("CLI", "simulate --dt 0", "dt zero", "dt"),
        _c("CLI", "simulate --dt nan", "dt NaN", "dt", "nan"),
        _c("CLI", "simulate --dt 1", "dt too large", "dt"),
        _c("CLI", "simulate --horizon 0", "horizon zero", "horizon"),
        _c("CLI", "simulate --horizon nan", "horizon NaN", "horizon", "nan"),
        _c("CLI", "simulate --horizon 1000", "horizon above 10 s", "horizon"),
        _c("CLI", "simulate --absorber mrea --force nan", "--force NaN", "--force", "nan"),
        _c("CLI", "simulate --absorber mrea --force inf", "--force inf", "--force", "inf"),
        _c("CLI", "simulate --absorber mrea --force abc", "--force non-numeric (argparse)", "--force", "abc"),
        _c("CLI", "simulate --absorber mrea", "--absorber mrea without --force", "--force"),
        _c("CLI", "simulate --absorber magnetic", "unknown absorber (argparse)", "--absorber", "magnetic"),
        _c("CLI", "simulate --leg wobbly", "unknown leg (argparse)", "--leg", "wobbly"),
        _c("CLI", "simulate --absorber mrea --force -5000", "negative MR command", "--force", "-5000"),
        _c("CLI", "evaluate --policy $TMP/nosuch.py:ctrl --no-oracle", "user controller file missing",
           "nosuch.py", "does not exist"),
        _c("CLI", "simulate --absorber mrea --force 1e9", "MR command far above 15 kN", "--force"),
        _c("CLI", "simulate --horizon 1e-9", "horizon shorter than one step", "horizon_s"),
        _c("CLI", "simulate --equipment 20 --equipment-on lap", "unknown equipment place (argparse)", "--equipment-on",
           "lap"),
        _c("CLI", "simulate --json $TMP/missing/x.json", "--json into a missing folder", "does not exist",
           no_output=["$TMP/missing/x.json"]),
        _c("CLI", "simulate --plot $TMP/missing/x.png", "--plot into a missing folder", "does not exist",
           no_output=["$TMP/missing/x.png"]),
        _c("CLI", "simulate --json $TMP/readonly/sim.json", "--json into a folder with mode 0o500", "not writable",
           readonly="$TMP/readonly/sim.json"),
        _c("CLI", "simulate --plot $TMP/readonly/sim.png", "--plot into a folder with mode 0o500", "not writable",
           readonly="$TMP/readonly/sim.png"),
        _c("CLI", "simulate --json $TMP/adir", "--json path that is a folder", "folder", "adir"),
        _c("CLI", "simulate --plot $TMP/adir", "--plot path that is a folder", "folder", "adir"),
        _c("CLI", "simulate --json $TMP/afile.txt/x.json", "--json under a regular file", "afile.txt",
           no_output=["$TMP/afile.txt/x.json"]),
        _c("CLI", "simulate --json $TMP/$LONGNAME.json", "--json file name of 300 characters ($LONGNAME)", "json",
           no_output=["$TMP/$LONGNAME.json"]),
        _c("CLI", "simulate --json $TMP/both.json --plot $TMP/both.xyz",
           "--plot with an unsupported extension (with --json)", "--plot", "xyz",
           no_output=["$TMP/both.json", "$TMP/both.xyz"]),
        _c("CLI", f"evaluate {_SMALL_EVAL.replace('passive', 'bogus')}", "unknown policy", "bogus"),
        _c("CLI", "evaluate --policy $TMP/missing.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
           "missing model file", "missing.zip"),
        _c("CLI", "evaluate --policy $TMP/random.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
           "corrupt model zip (random bytes)", "random.zip"),
        _c("CLI", "evaluate --policy $TMP/pendulum.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
           "model for another observation space (Pendulum-v1)", "pendulum.zip", "(3,)"),
        _c("CLI", "evaluate --policy $TMP/fullobs.zip --occupants 50M --pulses paper --equipment 0 --no-oracle",
           "model for observe='full'", "fullobs.zip", "(27,)"),
        _c("CLI", "evaluate --policy passive --occupants '' --pulses paper --no-oracle", "empty occupant list",
           "--occupants"),
        _c("CLI", "evaluate --policy passive --occupants 5F,7F --pulses paper --no-oracle",
           "unknown occupant in the list", "7F"),
        _c("CLI", "evaluate --policy passive --occupants 50M --pulses paper,bumpy --no-oracle",
           "unknown pulse in the list", "bumpy"),
        _c("CLI", "evaluate --policy passive --occupants 50M --pulses , --no-oracle", "pulse list of only commas",
           "--pulses"),
        _c("CLI", "evaluate --policy passive --occupants 50M --pulses paper --equipment 0,x --no-oracle",
           "non-numeric equipment in the list", "--equipment", "0,x"),
        _c("CLI", f"evaluate {_SMALL_EVAL} --json $TMP/missing/r.json", "--json into a missing folder",
           "does not exist", no_output=["$TMP/missing/r.json"]),
        _c("CLI", f"evaluate {_SMALL_EVAL} --csv $TMP/missing/r.csv", "--csv into a missing folder",
           "does not exist", no_output=["$TMP/missing/r.csv"]),
        _c("CLI", f"evaluate {_SMALL_EVAL} --plots $TMP/missing", "--plots folder missing", "--plots", "missing"),
        _c("CLI", f"evaluate {_SMALL_EVAL} --plots $TMP/afile.txt", "--plots pointing at a regular file", "--plots",
           "afile.txt"),
        _c("CLI", f"evaluate {_SMALL_EVAL} --csv $TMP/adir", "--csv path that is a folder", "folder", "adir"),
        _c("CLI", f"evaluate {_SMALL_EVAL} --json $TMP/readonly/eval.json", "--json into a folder with mode 0o500",
           "not writable", readonly="$TMP/readonly/eval.json"),
        _c("CLI", f"evaluate {_SMALL_EVAL} --csv $TMP/readonly/eval.csv", "--csv into a folder with mode 0o500",
           "not writable", readonly="$TMP/readonly/eval.csv"),
        _c("CLI", f"evaluate {_SMALL_EVAL} --plots $TMP/readonly_plots", "--plots into a folder with mode 0o500",
           "not writable", readonly="$TMP/readonly_plots"),
        _c("CLI", "validate --quick --docs $TMP/missing", "--docs folder missing", "does not exist"),
        _c("CLI", "validate --quick --json $TMP/missing/v.json", "--json into a missing folder", "does not exist",
           no_output=["$TMP/missing/v.json"]),
        _c("CLI", "reproduce --docs $TMP/missing", "--docs folder missing", "does not exist"),
        _c("CLI", "bench --quick --json $TMP/missing/b.json", "--json into a missing folder", "does not exist",
           no_output=["$TMP/missing/b.json"]),
        _c("CLI", "fly", "unknown subcommand (argparse)", "invalid choice", "fly"),
        _c("CLI", "", "no subcommand (argparse)", "required"),
        _c("CLI", "simulate --bogus 1", "unknown flag (argparse)", "unrecognized", "--bogus"),
        _c("CLI", "evaluate --polcy passive", "misspelt flag (argparse)", "unrecognized", "--polcy"),
        # ------------------------------------------------------------ train.py (run as `python train.py ...`)
        _c("train.py", "train.py --algo a2c", "unknown algorithm (argparse)", "invalid choice", "a2c"),
        _c("train.py", "train.py --total-timesteps 0 --out $TMP/runs", "zero budget", "total_timesteps", "0"),
        _c("train.py", "train.py --num-envs -3 --out $TMP/runs", "negative number of envs", "num_envs", "-3"),
        _c("train.py", "train.py --bogus 1", "unknown option (argparse)", "unrecognized", "--bogus"),
        _c("train.py", "train.py --name ../../escape --out $TMP/runs", "run name escaping --out",
           "plain folder name", "../../escape"),
        _c("train.py", "train.py --config $TMP/missing.toml", "missing config file", "config file", "missing.toml"),
        _c("train.py", "train.py --config $TMP/unknown_key.toml --out $TMP/runs", "config file with an unknown key",
           "unknown config key", "lerning_rate"),
        _c("train.py", "train.py --config $TMP/wrong_type.toml --out $TMP/runs", "config value of the wrong type",
           "net", "big"),
        _c("train.py", "train.py --config $TMP/bad.toml", "config file that is not TOML", "not valid TOML"),
        _c("train.py", "train.py --config $TMP/bad_range.toml --out $TMP/runs", "randomisation range out of bounds",
           "occupant_mass_kg"),
        _c("train.py", "train.py --config $TMP/bad_algo_kwargs.toml --out $TMP/runs",
           "misspelt algorithm argument in algo_kwargs", "unknown algo_kwargs", "gama"),
        _c("train.py", "train.py --config $TMP/bad_policy_kwargs.toml --out $TMP/runs",
           "unknown policy argument in policy_kwargs", "unknown policy_kwargs", "log_std"),
        _c("train.py", "train.py --config $TMP/bad_gamma.toml --out $TMP/runs", "non-numeric gamma in algo_kwargs",
           "gamma", "high"),
        _c("train.py", "train.py --config $TMP/bad_repeat.toml --out $TMP/runs", "action_repeat of 0",
           "action_repeat", "0"),
        _c("train.py", "train.py --config $TMP/bad_schedule.toml --out $TMP/runs", "unknown learning-rate schedule",
           "lr_schedule", "cosine"),
        _c("train.py", "train.py --config $TMP/bad_history.toml --out $TMP/runs", "history lag of 0",
           "history_lags", "[0, 5]"),
        _c("train.py", "train.py --config $TMP/bad_imitation.toml --out $TMP/runs", "oracle warm start with SAC",
           "imitation_scenarios needs algo ppo", "sac"),
        _c("train.py", "train.py --config $TMP/bad_eval_condition.toml --out $TMP/runs", "unknown evaluation condition",
           "eval_condition", "noisy"),
        _c("train.py", "train.py --config $TMP/bad_select_by.toml --out $TMP/runs", "unknown model selection",
           "select_by", "best"),
        _c("train.py", "train.py --config $TMP/bad_validation.toml --out $TMP/runs", "empty validation set",
           "validation_scenarios", "0"),
        _c("train.py", "train.py --export-pretrained robust", "unknown pretrained name (argparse)", "invalid choice",
           "robust"),
        _c("train.py", "train.py --resume $TMP/adir", "--resume folder without a checkpoint", "holds no run"),
        _c("train.py", "train.py --resume $TMP/nowhere", "--resume folder that does not exist", "holds no run"),
        _c("train.py", "train.py --out $TMP/existing_run_parent", "run folder exists (no --force)", "already exists"),
    ]
    return out


# -------------------------------------------------------------- workspace ---
class Workspace:
    """A temporary folder with every fixture the cases use (CSV pulses, folders, model files)."""

    def __init__(self, models: bool = True):
        self.root = Path(tempfile.mkdtemp(prefix="crashseat-reliability-"))
        self.readonly = self.root / "readonly"
        self.readonly_plots = self.root / "readonly_plots"
        self._write_fixtures()
        self.models_error = None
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

        from . import make_sb3_vec_env

        def ppo(env):
            return PPO("MlpPolicy", env, n_steps=64, batch_size=64, device="cpu", seed=0)

        r = self.root
        ppo(gym.make("Pendulum-v1")).save(r / "pendulum.zip")
        full = make_sb3_vec_env(2, observe="full")
        ppo(full).save(r / "fullobs.zip")
        basic = ppo(make_sb3_vec_env(2))
        for name in ("badstats", "otherstats"):
            (r / name).mkdir()
            basic.save(r / name / "model.zip")
        (r / "badstats" / "model.vecnormalize.pkl").write_bytes(b"\x80\x04garbage, not a pickle")
        VecNormalize(full).save(r / "otherstats" / "vecnormalize.pkl")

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


def namespace(ws: Workspace) -> dict:
    """The names an API case's ``call`` may use."""
    import gymnasium as gym

    from crashseat_env.agents import load_sb3_policy
    from crashseat_env.baselines import get_policy
    from crashseat_env.baselines.feedback import FeedbackLaw

    from . import dynamics as dyn
    from . import evaluate as ev
    from . import make_sb3_vec_env
    from .env import CrashSeatEnv, CrashSeatVectorEnv
    from .params import make_params
    from .pulses import from_csv, from_samples, get_pulse, half_sine, trapezoid, triangle

    return {"np": np, "math": math, "gym": gym, "nan": float("nan"), "inf": float("inf"), "TMP": ws.root,
            "make_params": make_params, "dyn": dyn, "triangle": triangle, "half_sine": half_sine,
            "trapezoid": trapezoid, "from_samples": from_samples, "from_csv": from_csv, "get_pulse": get_pulse,
            "CrashSeatEnv": CrashSeatEnv, "CrashSeatVectorEnv": CrashSeatVectorEnv,
            "make_sb3_vec_env": make_sb3_vec_env, "ev": ev, "get_policy": get_policy,
            "load_sb3_policy": load_sb3_policy, "FeedbackLaw": FeedbackLaw}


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


def _exec(source: str, ns: dict):
    """Run ``source`` in ``ns``; the value of a final expression statement is returned."""
    tree = ast.parse(source, mode="exec")
    last = None
    if tree.body and isinstance(tree.body[-1], ast.Expr):
        last = ast.Expression(tree.body.pop().value)
    exec(compile(tree, "<case>", "exec"), ns)  # noqa: S102 - the catalogue is this module's own source
    return eval(compile(last, "<case>", "eval"), ns) if last is not None else None  # noqa: S307


def _project_dirs() -> list[Path]:
    dirs = [Path(__file__).resolve().parent]
    for name in ("crashseat_env.baselines", "crashseat_env.agents"):
        mod = sys.modules.get(name)
        if mod is not None and getattr(mod, "__file__", None):
            dirs.append(Path(mod.__file__).resolve().parent)
    return dirs


def _origin(filename: str) -> str | None:
    """None for the package's own code (or the case's call); else where the frame lives."""
    if filename == "<case>":
        return None
    p = Path(filename)
    try:
        p = p.resolve()
    except OSError:
        pass
    if any(d == p.parent or d in p.parents for d in _project_dirs()):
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


def _clear_types():
    from .dynamics import NonFiniteStateError

    return (ValueError, TypeError, RuntimeError, NonFiniteStateError)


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


def _type_name(exc: BaseException) -> str:
    t = type(exc)
    if t.__module__ in ("builtins",) or t.__module__.startswith("crashseat_env"):
        return t.__name__
    return f"{t.__module__}.{t.__qualname__}"


def _judge_exception(case: Case, exc: BaseException, ws: Workspace) -> Result:
    problems = []
    clear = _clear_types()
    if type(exc) not in clear:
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
    internal = [ph for ph in _INTERNAL_PHRASES if ph in str(exc)]
    if internal:
        problems.append(f"a NumPy/Python-internal message ({internal[0]!r})")
    return Result(case, _type_name(exc), _first_line(ws.unsub(str(exc))), problems)


def run_api_case(case: Case, ws: Workspace, ns: dict | None = None) -> Result:
    ns = dict(ns if ns is not None else namespace(ws))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with _time_limit(API_TIMEOUT_S):
                value = _exec(case.call, ns)
        except _CaseTimeout:
            return Result(case, "timeout", "", [f"hang: no result after {API_TIMEOUT_S:g} s"])
        except Exception as exc:  # noqa: BLE001 - judging every exception is the point
            result = _judge_exception(case, exc, ws)
        else:
            what = "silent NaN/inf in the result" if _nonfinite(value) else \
                f"accepted (returned {type(value).__name__})"
            result = Result(case, "no error", "", [("not raised early: " if case.followup else "no error: ") + what])
            if case.followup:
                shown = case.followup.replace("\n", "; ")
                ns["_"] = value
                try:
                    with _time_limit(API_TIMEOUT_S):
                        later = _exec(case.followup, ns)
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
    if ROOT is not None:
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
        return subprocess.run([*prefix, sys.executable, *entry], cwd=ROOT or ws.root, env=_cli_env(),
                              capture_output=True, text=True, timeout=CLI_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return None


def _judge_cli(case: Case, ws: Workspace, proc) -> Result:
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
        internal = [ph for ph in _INTERNAL_PHRASES if err_lines and ph in err_lines[-1]]
        if internal:
            problems.append(f"a NumPy/Python-internal message ({internal[0]!r})")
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
    if not (case.readonly and not ws.readonly_enforced):
        return _judge_cli(case, ws, _invoke(case, ws))
    if ws.drop_dac:
        # root: judge what a user who cannot write the folder sees (root without CAP_DAC_OVERRIDE), then
        # record what root itself gets
        result = _judge_cli(case, ws, _invoke(case, ws, ws.drop_dac))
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
    return _judge_cli(case, ws, proc)


def run_case(case: Case, ws: Workspace, ns: dict | None = None) -> Result:
    """Run and judge one case; a failure of the harness itself is reported as a PROBLEM, not raised."""
    try:
        return run_cli_case(case, ws) if case.kind == "cli" else run_api_case(case, ws, ns)
    except Exception as exc:  # noqa: BLE001
        return Result(case, "harness error", _first_line(ws.unsub(str(exc))),
                      [f"the reliability harness failed: {type(exc).__name__}"])


def runnable_cases() -> list[Case]:
    """Every case of the catalogue that can run here: the ``train.py`` cases need a source checkout."""
    return [c for c in cases() if ROOT is not None or c.area != "train.py"]


def run_cases(selected=None, jobs: int = 1, ws: Workspace | None = None) -> list[Result]:
    """Run ``selected`` cases (default: all): CLI subprocesses on ``jobs`` threads while the API
    cases run in this (main) thread.  Results come back in catalogue order."""
    selected = list(runnable_cases() if selected is None else selected)
    own = ws is None
    ws = ws or Workspace(models=True)
    try:
        cli_cases = [c for c in selected if c.kind == "cli"]
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            futures = {id(c): pool.submit(run_case, c, ws) for c in cli_cases}
            ns = namespace(ws) if any(c.kind == "api" for c in selected) else {}
            api = {id(c): run_case(c, ws, ns) for c in selected if c.kind == "api"}
            results = [api[id(c)] if c.kind == "api" else futures[id(c)].result() for c in selected]
        if ws.models_error:
            for r in results:
                if "model" in r.case.bad or ".zip" in r.case.shown:
                    r.note = (r.note + "; " if r.note else "") + f"fixture models not built: {ws.models_error}"
        return results
    finally:
        if own:
            ws.close()


# --------------------------------------------------------------- document ---
def _cell(text: str) -> str:
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ").replace("*", "\\*") \
        .replace("<", "&lt;").replace(">", "&gt;")


def _code(text: str) -> str:
    text = str(text).replace("\n", "; ").replace("|", "\\|")
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                             timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def render_markdown(results: list[Result], command: str = COMMAND, readonly: str = "") -> str:
    n_ok = sum(r.verdict == OK for r in results)
    n_bad = len(results) - n_ok
    now = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat()
    lines = [
        "# Reliability: every bad input tried, and the error it gets",
        "",
        "Written by `crashseat_env/reliability.py`; do not edit by hand. Rerun:",
        "",
        "```",
        command,
        "```",
        "",
        f"* Date: {now}",
        f"* Code: commit {_git_commit()}; Python {platform.python_version()}, NumPy {np.__version__}",
        f"* **Cases: {len(results)}; OK: {n_ok}; PROBLEM: {n_bad}**",
    ]
    by_area = {}
    for r in results:
        d = by_area.setdefault(r.case.area, [0, 0])
        d[0 if r.verdict == OK else 1] += 1
    lines.append("* By area: " + "; ".join(f"{a} {ok + bad} ({bad} PROBLEM)" for a, (ok, bad) in by_area.items()))
    if readonly:
        lines.append(f"* Read-only folders: {readonly}.")
    lines += [
        "",
        "The standard: bad input gets a clear error naming the parameter and the value, raised early -- never a "
        "NumPy traceback, silent NaN, a hang, or a half-written file. A case is **OK** when it raises "
        "`ValueError`, `TypeError`, `RuntimeError` or `NonFiniteStateError` from the package's own code, with "
        "a message containing the case's expected fragments (the parameter, and the value where it is printed "
        "verbatim), with no NumPy `RuntimeWarning` on the way; a command must exit 2 with a one-line message, "
        "no traceback, nothing printed before the error and no output or temporary file left behind. Anything "
        "else is a **PROBLEM**: another exception type, an error raised inside NumPy/SciPy/the standard "
        "library, a message that does not say which parameter, an input that is accepted (silently, with NaN, or "
        "only to fail later), a hang (API cases: 30 s, commands: 120 s), a partial file.",
        "",
        "Python calls run in-process with `np`, `nan`, `inf`, `make_params`, `dyn` (`crashseat_env.dynamics`), "
        "the pulse makers, the env classes, `make_sb3_vec_env`, `ev` (`crashseat_env.evaluate`), "
        "`crashseat_env.baselines.get_policy` and `crashseat_env.agents.load_sb3_policy`; `TMP` / `$TMP` is a fresh temporary folder of "
        "fixtures (CSV pulses, a folder with mode 0o500, corrupt and mismatched PPO models saved by SB3); "
        "commands are `python -m crashseat_env ...` (shown as `crashseat ...`) on the working tree.",
        "",
    ]
    problems = [r for r in results if r.verdict == PROBLEM]
    if problems:
        lines += ["## Problems", ""]
        for r in problems:
            idx = results.index(r) + 1
            detail = "; ".join(r.problems) + (f" ({r.note})" if r.note else "")
            got = "" if r.error == "no error" else \
                f"{_cell(r.error)}{(' ' + _code(r.message)) if r.message else ''}; "
            lines.append(f"* #{idx} {r.case.area}: {_code(r.case.shown)} -- {_cell(r.case.bad)}: {got}{_cell(detail)}")
        lines.append("")
    lines += ["## All cases", "", "| # | Area | Call or command | Bad input | Error | Message | Verdict |",
              "|---|---|---|---|---|---|---|"]
    for i, r in enumerate(results, 1):
        verdict = OK if r.verdict == OK else "**PROBLEM**: " + _cell("; ".join(r.problems))
        if r.note:
            verdict += " (" + _cell(r.note) + ")"
        lines.append(f"| {i} | {r.case.area} | {_code(r.case.shown)} | {_cell(r.case.bad)} | {_cell(r.error)} | "
                     f"{_cell(r.message)} | {verdict} |")
    return "\n".join(lines) + "\n"


def write_report(out=None, jobs: int = 1, command: str = COMMAND) -> tuple[list[Result], str]:
    """Run every case that can run here and write the table into ``out`` (its own section, atomically) when
    ``out`` is given; returns the results and the table's Markdown."""
    from .io import check_output_path, write_section

    if out is not None:
        check_output_path(out)
    with Workspace(models=True) as ws:
        results = run_cases(jobs=jobs, ws=ws)
        text = render_markdown(results, command=command, readonly=ws.readonly_description())
    if out is not None:
        # its own section of the file: the soak test (`crashseat soak`) writes another
        write_section(out, "bad-inputs", text, title="# Reliability")
    return results, text


def command(args) -> int:
    """The ``crashseat reliability`` subcommand (``args.out``, ``args.jobs``).  Without ``--out`` it writes the
    checkout's docs/RELIABILITY.md from a source checkout, and from an installed package prints the table."""
    from .io import docs_folder

    jobs = getattr(args, "jobs", 2)
    if not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"--jobs must be a positive integer, got {jobs!r}")
    out = args.out
    if out is None:
        docs = docs_folder()
        out = None if docs is None else str(docs / "RELIABILITY.md")
    shown = COMMAND if args.out is None else f"{COMMAND} --out {args.out}"
    results, text = write_report(out, jobs=jobs, command=shown)
    bad = [r for r in results if r.verdict == PROBLEM]
    if out is None:
        print(text)
    skipped = len(cases()) - len(results)
    print(f"{'wrote ' + out if out else 'no document written (pass --out FILE)'}: {len(results)} cases, "
          f"{len(results) - len(bad)} OK, {len(bad)} PROBLEM"
          + (f"; {skipped} train.py cases not run (they need a source checkout)" if skipped else ""))
    for r in bad:
        print(f"  PROBLEM [{r.case.area}] {r.case.shown.replace(chr(10), '; ')}: {'; '.join(r.problems)}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m crashseat_env.reliability", description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="file to write (default: the checkout's docs/RELIABILITY.md; from an installed "
                                  "package the table is printed)")
    ap.add_argument("--jobs", type=int, default=2, help="command-line cases run in parallel (default 2)")
    args = ap.parse_args(argv)
    try:
        return command(args)
    except ValueError as exc:
        print(f"crashseat reliability: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
