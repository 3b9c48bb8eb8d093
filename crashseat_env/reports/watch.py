"""Watch an episode: ``crashseat play`` draws one crash under a policy and writes it as an animation.

This module owns the animation only: the episode is :func:`crashseat_env.evaluation.evaluate.run_policy`'s, on an env
with ``render_mode="rgb_array"``, whose frames (:mod:`crashseat_env.envs.render`: the seat and occupant, with the
delivered
force, the lumbar load and the stroke traced beneath their limits) are taken every ``frame_every_s`` and at the
end.  A ``.gif`` is written with Pillow (a Matplotlib dependency); an ``.mp4`` needs ``ffmpeg`` on the PATH.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from crashseat_env.common.checks import finite_number
from crashseat_env.common.io import atomic_write, check_output_file

#: The animation formats, by file suffix.
FORMATS = (".gif", ".mp4")
#: Playback speed against real time (a 0.25 s crash plays in about 5 s at 1/20).
DEFAULT_SLOWDOWN = 20.0


def check_out(path) -> Path:
    """The ``--out`` path's checks, before any work: a known suffix, a writable place, ffmpeg for an mp4."""
    suffix = Path(str(path)).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"--out {str(path)!r} must end in one of {', '.join(FORMATS)}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise ValueError(f"--out {str(path)!r}: an .mp4 needs ffmpeg on the PATH, and none was found; "
                         "write a .gif instead")
    return check_output_file(path, "--out", create_folder=True)


def episode_frames(policy, scenario: dict, frame_every_s: float = 0.005, max_episode_s: float = 0.25,
                   env_kwargs: dict | None = None) -> tuple[list[np.ndarray], dict]:
    """Play ``policy`` on one ``scenario`` (``occupant``, ``pulse``, ``equipment_kg``); returns the frames and
    the episode's record (as :func:`~crashseat_env.evaluation.evaluate.run_policy`'s)."""
    from crashseat_env.evaluation.evaluate import run_policy

    frame_every_s = finite_number("frame_every_s", frame_every_s, strictly_positive=True)
    frames, step = [], [0]
    every = None

    def grab(env, ended):
        nonlocal every
        if every is None:
            every = max(1, int(round(frame_every_s / env.dt)))
        step[0] += 1
        if ended[0] or step[0] % every == 0:
            frames.append(env.render()[0])

    out = run_policy(policy, [scenario], max_episode_s=max_episode_s, observer=grab,
                     env_kwargs={**(env_kwargs or {}), "render_mode": "rgb_array"})
    return frames, out["records"][0]


def write_animation(frames: list[np.ndarray], path, fps: float) -> None:
    """Write ``frames`` to ``path`` (.gif or .mp4, by its suffix) at ``fps`` frames per second, atomically."""
    if not frames:
        raise ValueError("no frames to write")
    suffix = Path(str(path)).suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]

        def write(tmp):
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=max(20, int(round(1000 / fps))), loop=0)
    else:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.animation import FFMpegWriter
        from matplotlib.figure import Figure

        height, width = frames[0].shape[:2]

        def write(tmp):
            fig = Figure(figsize=(width / 100, height / 100), dpi=100)
            ax = fig.add_axes((0, 0, 1, 1))
            ax.axis("off")
            image = ax.imshow(frames[0])
            writer = FFMpegWriter(fps=fps)
            with writer.saving(fig, str(tmp), dpi=100):
                for f in frames:
                    image.set_data(f)
                    writer.grab_frame()
    atomic_write(path, write, suffix=suffix)


def animate(policy, scenario: dict, out, frame_every_s: float = 0.005, slowdown: float = DEFAULT_SLOWDOWN,
         max_episode_s: float = 0.25, env_kwargs: dict | None = None) -> dict:
    """Play one episode and write its animation to ``out``; returns the record plus ``frames`` and ``fps``."""
    check_out(out)
    slowdown = finite_number("slowdown", slowdown, strictly_positive=True)
    frames, record = episode_frames(policy, scenario, frame_every_s, max_episode_s, env_kwargs)
    fps = 1.0 / (frame_every_s * slowdown)
    Path(str(out)).parent.mkdir(parents=True, exist_ok=True)
    write_animation(frames, out, fps)
    return {**record, "frames": len(frames), "fps": fps}
