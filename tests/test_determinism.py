"""Determinism across processes and batch compositions; atomic outputs survive a killed writer."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from crashseat_env.envs.env import CrashSeatVectorEnv

SCRIPT = textwrap.dedent("""
    import json, sys
    import numpy as np
    from crashseat_env.envs.env import CrashSeatVectorEnv
    env = CrashSeatVectorEnv(3, randomize=True, sensor_noise_std=0.05, max_episode_s=0.05)
    obs, _ = env.reset(seed=99)
    gen = np.random.default_rng(1)
    out = [obs.tolist()]
    for _ in range(80):
        obs, r, te, tr, info = env.step(gen.uniform(-1, 1, (3, 1)))
        out.append([obs.tolist(), r.tolist(), te.tolist(), tr.tolist()])
    print(json.dumps(out))
""")


def _run_in_process():
    return subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True,
                          timeout=120).stdout


@pytest.mark.slow          # inner-loop budget: CI runs it; a lighter sibling stays in the inner loop
def test_same_seed_same_trajectory_across_processes():
    a, b = _run_in_process(), _run_in_process()
    assert a == b and len(json.loads(a)) == 81


def test_system_trajectory_independent_of_batch_size_and_neighbours():
    """System 0 of a batch (seed s) equals system 0 in batches of 1, 7 and 256 with mixed neighbours."""
    def first_system(n):
        occ = ["50M"] + [["5F", "95M", 63.0, 110.0][i % 4] for i in range(n - 1)]
        pul = ["sled"] + [["paper", "severe", "far27"][i % 3] for i in range(n - 1)]
        env = CrashSeatVectorEnv(n, occupant=occ, pulse=pul, max_episode_s=0.12)
        obs, _ = env.reset(seed=5)
        rows, rewards = [obs[0].copy()], []
        for k in range(110):
            a = np.full((n, 1), -0.2 + 0.01 * (k % 40))
            obs, r, *_ = env.step(a)
            rows.append(obs[0].copy())
            rewards.append(r[0])
        return np.array(rows), np.array(rewards)

    ref = first_system(1)
    for n in (7, 256):
        got = first_system(n)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])


WRITER = textwrap.dedent("""
    import sys, time
    from crashseat_env.common.io import atomic_write_text
    path = sys.argv[1]
    chunk = "x" * 1_000_000
    # write a large payload many times; the test kills us in the middle
    for i in range(1000):
        atomic_write_text(path, (str(i) + "\\n") + chunk * 20)
""")


@pytest.mark.slow
def test_killed_writer_leaves_a_whole_file_or_none(tmp_path):
    target = tmp_path / "out.txt"
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(target)])
    time.sleep(1.5)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    if target.exists():
        text = target.read_text()
        first, _, rest = text.partition("\n")
        assert first.isdigit()
        assert len(rest) == 20_000_000          # never a truncated file
    leftovers = [p for p in os.listdir(tmp_path) if p != "out.txt"]
    # a temporary file may be left by the kill, but never under the target's name
    assert all(p.startswith(".out.txt.") for p in leftovers)
