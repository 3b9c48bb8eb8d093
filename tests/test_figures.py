"""The figures of ``crashseat evaluate --plots`` / ``simulate --plot`` and the env's rendering.

The figure tests look inside the saved Matplotlib figures (``save_figure`` is wrapped to inspect each figure
before it is written): units, reference lines, legends outside the axes, the chosen case, formats and sizes.
"""
import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv

from crashseat_env.evaluation import evaluate as ev
from crashseat_env.cli import DEFAULT_DPI as CLI_DEFAULT_DPI, main
from crashseat_env.envs.env import CrashSeatEnv, CrashSeatVectorEnv
from crashseat_env.physics.injury import LBF
from crashseat_env.physics.params import MR_MAX_FORCE_N, STROKE_LIMIT_M
from crashseat_env.evaluation.policy import CallablePolicy


@pytest.fixture(scope="module")
def results():
    """Two policies on 2 occupants x 2 pulses x 2 equipment masses, with histories."""
    grid = ev.make_grid(("5F", "50M"), ("paper", "sled"), (0.0, 20.0))
    out = {}
    for name, force in (("soft", 6000.0), ("hard", 15000.0)):
        pol = CallablePolicy(lambda obs, f=force: np.full(len(obs), f), name=name)
        out[name] = ev.run_policy(pol, grid, record=True)
    return out


@pytest.fixture(scope="module")
def one():
    """One policy on one scenario (for the format tests)."""
    pol = CallablePolicy(lambda obs: np.full(len(obs), 8000.0), name="one")
    return {"one": ev.run_policy(pol, ev.make_grid(("50M",), ("paper",), (0.0,)), record=True)}


@pytest.fixture
def figures(monkeypatch):
    """Every figure saved through ``evaluate.save_figure``, drawn, as ``{file name: figure}``."""
    seen = {}
    real = ev.save_figure

    def spy(fig, path, dpi=ev.DEFAULT_DPI):
        fig.canvas.draw()
        seen[str(path).rsplit("/", 1)[-1]] = fig
        real(fig, path, dpi)

    monkeypatch.setattr(ev, "save_figure", spy)
    return seen


def _line(ax, label_start):
    lines = [ln for ln in ax.get_lines() if ln.get_label().startswith(label_start)]
    assert lines, f"no line labelled {label_start!r} in {[ln.get_label() for ln in ax.get_lines()]}"
    return lines[0]


def _legend_clear_of_axes(fig):
    legends = fig.legends or [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert legends
    for leg in legends:
        box = leg.get_window_extent()
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent()), "the legend overlaps an axes"


@pytest.mark.slow
def test_time_plots_are_in_kN_with_their_limits_and_the_legend_below(results, figures, tmp_path):
    paths = ev.plot(results, tmp_path)
    assert [p.name for p in paths] == ["time_5F.png", "time_50M.png", "peak_over_iarv.png"]
    fig = figures["time_50M.png"]
    lumbar, stroke, force = fig.axes[:3]
    assert lumbar.get_ylabel() == "lumbar load (kN)" and force.get_ylabel() == "absorber force (kN)"
    assert "paper pulse, 0 kg" in lumbar.get_title()   # the first case of the grid
    iarv = _line(lumbar, "IARV")
    assert iarv.get_linestyle() == "--" and iarv.get_ydata()[0] == pytest.approx(6.205)
    # the y-range reaches above both the IARV line and every trace
    data_max = max(np.nanmax(ln.get_ydata()) for ln in lumbar.get_lines())
    assert lumbar.get_ylim()[1] > max(6.205, data_max)
    limit = _line(force, "MR force limit")
    assert limit.get_linestyle() == "--" and limit.get_ydata()[0] == pytest.approx(MR_MAX_FORCE_N / 1000)
    assert force.get_ylim()[1] > MR_MAX_FORCE_N / 1000
    assert _line(stroke, "stroke limit").get_ydata()[0] == pytest.approx(1000 * STROKE_LIMIT_M)
    _legend_clear_of_axes(fig)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:2] == ["soft", "hard"] and any(t.startswith("MR force limit") for t in labels)


@pytest.mark.slow
def test_lbf_option_and_plot_case(results, figures, tmp_path):
    ev.plot(results, tmp_path, units="lbf", case=("sled", 20.0))
    lumbar = figures["time_5F.png"].axes[0]
    assert lumbar.get_ylabel() == "lumbar load (lbf)"
    assert "sled pulse, 20 kg" in lumbar.get_title()
    assert _line(lumbar, "IARV").get_ydata()[0] == pytest.approx(4150.0 / LBF)
    # the trace is that scenario's history, in lbf
    recs, h = results["soft"]["records"], results["soft"]["history"]
    i = next(k for k, r in enumerate(recs) if (r["occupant"], r["pulse"], r["equipment_kg"]) == ("5F", "sled", 20.0))
    np.testing.assert_allclose(_line(lumbar, "soft").get_ydata(), h["lumbar_N"][:, i] / LBF)
    force = figures["time_5F.png"].axes[2]
    assert _line(force, "MR force limit").get_ydata()[0] == pytest.approx(MR_MAX_FORCE_N / LBF)
    # a pulse alone picks its first equipment mass
    ev.plot(results, tmp_path, case=("sled", None))
    assert "sled pulse, 0 kg" in figures["time_50M.png"].axes[0].get_title()


@pytest.mark.slow
def test_bar_chart_has_title_labels_readable_ticks_and_iarv_in_the_legend(results, figures, tmp_path):
    ev.plot(results, tmp_path)
    fig = figures["peak_over_iarv.png"]
    assert fig.get_suptitle()
    axes = fig.axes
    assert [ax.get_title(loc="left") for ax in axes] == ["5F", "50M"]
    assert axes[-1].get_xlabel() and fig.get_supylabel()
    ticks = [t for t in axes[-1].get_xticklabels() if t.get_text()]
    assert len(ticks) == 4 and ticks[0].get_text() == "paper\n0 kg"
    assert all(t.get_rotation() == 0 and t.get_fontsize() >= 7 for t in ticks)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "IARV (ratio 1)" in labels and "end-stop hit" in labels and labels[:2] == ["soft", "hard"]
    assert axes[0].get_ylim()[1] > 1.0
    _legend_clear_of_axes(fig)


def test_bar_chart_many_long_cases_get_one_line_lightly_rotated_ticks(figures, tmp_path):
    """Records alone (no history): only the bar chart; 12 long case names do not fit level, so they tilt 30 deg."""
    pulses = [f"triangle{k}g40fps" for k in range(6)]
    recs = [{"occupant": "50M", "pulse": p, "equipment_kg": e, "lumbar_iarv_ratio": 0.5 + 0.1 * k,
             "end_stop_hit": k % 3 == 0} for k, (p, e) in enumerate((p, e) for p in pulses for e in (0.0, 20.0))]
    paths = ev.plot({"mine": {"records": recs, "history": {}}}, tmp_path)
    assert [p.name for p in paths] == ["peak_over_iarv.png"]
    ticks = [t for t in figures["peak_over_iarv.png"].axes[-1].get_xticklabels() if t.get_text()]
    assert ticks[1].get_text() == "triangle0g40fps, 20 kg"
    assert all(t.get_rotation() == 30 and t.get_fontsize() >= 7 for t in ticks)


@pytest.mark.slow
def test_formats_dpi_and_size(one, tmp_path):
    import matplotlib.image as mpimg

    png = ev.plot(one, tmp_path, dpi=100)[0]
    h, w = mpimg.imread(png).shape[:2]
    assert 0.8 * ev.COLUMN_WIDTH_IN * 100 < w < 1.2 * ev.COLUMN_WIDTH_IN * 100
    (tmp_path / "hi").mkdir()
    hi = ev.plot(one, tmp_path / "hi", dpi=200)[0]
    assert mpimg.imread(hi).shape[1] > 1.8 * w
    (tmp_path / "pdf").mkdir()
    pdfs = ev.plot(one, tmp_path / "pdf", fmt="pdf")
    assert all(p.suffix == ".pdf" and p.read_bytes()[:5] == b"%PDF-" for p in pdfs)
    first = pdfs[0].read_bytes()
    ev.plot(one, tmp_path / "pdf", fmt="pdf")
    assert pdfs[0].read_bytes() == first          # no date inside: a rerun writes the same file
    (tmp_path / "svg").mkdir()
    svgs = ev.plot(one, tmp_path / "svg", fmt="svg")
    assert all(p.suffix == ".svg" and b"<svg" in p.read_bytes()[:2000] for p in svgs)
    assert not list(tmp_path.glob(".*.tmp")) and not list(tmp_path.glob(".time_*"))


@pytest.mark.parametrize("kw, fragment", [
    (dict(fmt="gif"), "--format must be one of png, pdf, svg, got 'gif'"),
    (dict(dpi=0), "--dpi must be a number between 50 and 1200, got 0"),
    (dict(units="N"), "--units must be one of kN, lbf, got 'N'"),
    (dict(case=("severe", 0.0)), "plot case severe,0 is not in the evaluation grid; its cases: paper,0"),
    (dict(case=("paper", 5.0)), "plot case paper,5 is not in the evaluation grid"),
])
def test_bad_figure_options_are_one_line_errors(one, tmp_path, kw, fragment):
    with pytest.raises(ValueError) as err:
        ev.plot(one, tmp_path, **kw)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_cli_default_dpi_is_the_modules():
    assert CLI_DEFAULT_DPI == ev.DEFAULT_DPI and 150 <= ev.DEFAULT_DPI <= 200


@pytest.mark.slow
def test_simulate_plot_in_kN_or_lbf_with_the_mr_limit_and_pdf(figures, tmp_path, capsys):
    out = tmp_path / "sim.pdf"
    assert main(["simulate", "--occupant", "5F,95M", "--absorber", "mrea", "--force", "9000",
                 "--plot", str(out), "--units", "lbf"]) == 0
    assert out.read_bytes()[:5] == b"%PDF-"
    fig = figures["sim.pdf"]
    lumbar, stroke, force, acc = fig.axes[:4]
    assert lumbar.get_ylabel() == "lumbar load (lbf)" and force.get_ylabel() == "absorber force (lbf)"
    limit = _line(force, "MR force limit")
    assert limit.get_linestyle() == "--" and limit.get_ydata()[0] == pytest.approx(MR_MAX_FORCE_N / LBF)
    assert lumbar.get_ylim()[1] > 7815.0 / LBF                  # above the 95M IARV
    _legend_clear_of_axes(fig)
    assert main(["simulate", "--plot", str(tmp_path / "p.png")]) == 0
    fig = figures["p.png"]
    assert fig.axes[0].get_ylabel() == "lumbar load (kN)"
    assert not [ln for ln in fig.axes[2].get_lines() if ln.get_label().startswith("MR force limit")]  # passive


@pytest.mark.slow          # inner-loop budget: CI runs it; a lighter sibling stays in the inner loop
# ------------------------------------------------------------------ render --
def test_native_vector_render_is_one_frame_per_system_like_sync_mode():
    occupants = ["5F", "95M"]
    kw = dict(render_mode="rgb_array", max_episode_s=0.05)
    native = CrashSeatVectorEnv(2, occupant=occupants, **kw)
    sync = SyncVectorEnv([lambda o=o: CrashSeatEnv(occupant=o, **kw) for o in occupants])
    native.reset(seed=4)
    sync.reset(seed=4)
    for _ in range(25):
        action = np.full((2, 1), 0.3, np.float32)
        native.step(action)
        sync.step(action)
    frames, expected = native.render(), sync.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    for got, want in zip(frames, expected):
        assert got.dtype == np.uint8 and got.ndim == 3 and got.shape[2] == 3
        np.testing.assert_array_equal(got, want)
    assert np.count_nonzero(np.any(frames[0] != frames[1], axis=2)) > 100   # two systems, two pictures
    single = CrashSeatEnv(**kw)
    single.reset(seed=0)
    assert isinstance(single.render(), np.ndarray)
    native.close()
    sync.close()


def test_render_fps_is_real_time_by_default_and_render_speed_sets_it():
    import gymnasium as gym

    env = CrashSeatVectorEnv(1)
    assert env.metadata["render_fps"] == pytest.approx(1000.0) and env.metadata["render_speed"] == 1.0
    slow = CrashSeatEnv(render_speed=0.05)
    assert slow.metadata["render_fps"] == pytest.approx(50.0)
    coarse = CrashSeatEnv(dt=2e-3)
    assert coarse.metadata["render_fps"] == pytest.approx(500.0)   # the frame rate follows dt
    wrapped = gym.make("CrashSeat-v1", render_mode="rgb_array", render_speed=0.1)
    assert wrapped.metadata["render_fps"] == pytest.approx(100.0)   # what RecordVideo reads
    vec = gym.make_vec("CrashSeat-v1", num_envs=2, vectorization_mode="sync", render_speed=0.1)
    assert vec.metadata["render_fps"] == pytest.approx(100.0)
    # one frame per step at render_fps plays an episode in (steps / fps) s = the crash's duration / speed
    assert 250 / env.metadata["render_fps"] == pytest.approx(0.25)
    for bad in (0, -1, float("nan"), "fast", True, 1000):
        with pytest.raises(ValueError, match="render_speed"):
            CrashSeatVectorEnv(1, render_speed=bad)
