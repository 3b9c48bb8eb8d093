"""crashseat play: one episode drawn as an animation."""
from __future__ import annotations

import numpy as np
import pytest

from crashseat_env.reports import watch
from crashseat_env.baselines import get_policy
from crashseat_env.cli import main


def test_play_writes_a_gif_whose_frames_follow_the_episode(tmp_path):
    from PIL import Image

    out = tmp_path / "new" / "episode.gif"
    r = watch.animate(get_policy("passive"), {"occupant": "50M", "pulse": "paper"}, out, frame_every_s=0.02,
                   max_episode_s=0.1)
    with Image.open(out) as im:
        assert im.n_frames == r["frames"] == 5            # every 20 ms of a 100 ms episode
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        last = np.asarray(im.convert("RGB"))
    assert first.shape == last.shape and first.shape[2] == 3
    assert np.mean(first != last) > 0.01                  # the seat moved and the traces grew
    assert r["fps"] == pytest.approx(1 / (0.02 * watch.DEFAULT_SLOWDOWN))
    assert 0.0 < r["stroke_max_m"] < 0.381


@pytest.mark.parametrize("args,message", [
    (["--out", "episode.avi"], "--out 'episode.avi' must end in one of .gif, .mp4"),
    (["--out", "e.gif", "--every-ms", "0"], "--every-ms must be a number from 1 to 50"),
    (["--out", "e.gif", "--occupant", "50m"], "did you mean '50M'?"),
])
def test_play_refuses_bad_arguments_in_one_line_before_any_work(args, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(watch, "episode_frames", lambda *a, **k: pytest.fail("played an episode"))
    assert main(["play", "--policy", "passive", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_play_refuses_an_mp4_without_ffmpeg(tmp_path, monkeypatch):
    monkeypatch.setattr(watch.shutil, "which", lambda name: None)
    with pytest.raises(ValueError, match="needs ffmpeg on the PATH"):
        watch.check_out(tmp_path / "e.mp4")


@pytest.mark.slow
def test_gymnasiums_record_video_writes_the_envs_frames(tmp_path):
    """Gymnasium's RecordVideo takes the env's rgb_array frames (it needs moviepy, not a project dependency)."""
    pytest.importorskip("moviepy")
    import gymnasium as gym

    import crashseat_env  # noqa: F401  (registers CrashSeat-v1)

    env = gym.wrappers.RecordVideo(gym.make("CrashSeat-v1", render_mode="rgb_array", max_episode_s=0.02),
                                   str(tmp_path), disable_logger=True)
    env.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        done = term or trunc
    env.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000
