"""The figures a reader sees: ball colours, spread, the paper's values, titles, events; `plot DIR`."""

import io
import json

import numpy as np
import pytest
from matplotlib import colors as mcolors
from matplotlib.collections import PolyCollection

from dexter_drake.app import cli
from dexter_drake.app.figures import FIGURE_NAMES, Event, behaviour_colour, draw, figures, scenario_events
from dexter_drake.app.run_config import PAPER
from dexter_drake.colours import COLOURS
from dexter_drake.scenario import resolve_scenario

NAMES = ["REACHTOUCH(red)", "REACHTOUCH(yellow)", "REACHTOUCH(blue)", "NOOP"]
STEPS = 40


def _run(experiment="three-objects", trials=5, seed=0):
    """A summary and arrays of the shape `reproduce` writes, with chosen values: red's
    change high (0.8), blue's low (0.2), yellow's in between; quiescence counts 3, 9, 15."""
    rng = np.random.default_rng(seed)
    n = len(NAMES) - 1
    level = np.array([0.8, 0.5, 0.2])
    change = level[None, None, :] + 0.05 * rng.standard_normal((trials, STEPS, n))
    reward = 0.3 * np.exp(-np.arange(STEPS) / 8.0)[None, :] + 0.02 * rng.standard_normal((trials, STEPS))
    first = np.array([3, 9, 15])[None, :] + rng.integers(-2, 3, (trials, n))
    summary = {"experiment": experiment, "mode": "sampled", "trials": trials, "actions": STEPS, "seed": 0,
               "action_names": NAMES, "mean_reward": list(reward.mean(axis=0)),
               "mean_variance_change": {NAMES[i]: list(change[:, :, i].mean(axis=0)) for i in range(n)},
               "actions_before_quiescence": {NAMES[i]: float(first[:, i].mean()) for i in range(n)},
               "quiesced_trials": {NAMES[i]: trials for i in range(n)},
               "habituation_step": 20, "paper": PAPER.get(experiment, {})}
    arrays = {"reward": reward, "change": change, "first_quiescence_execution": first}
    return summary, arrays


def _rgb(c):
    return np.array(mcolors.to_rgb(c))


@pytest.fixture
def drawn():
    import matplotlib.pyplot as plt

    summary, arrays = _run()
    figs = draw(summary, arrays, [Event(25, "blue ball appears", "blue"), Event(50, "red ball moved", "red")])
    yield figs
    for fig in figs.values():
        plt.close(fig)


def test_each_variance_line_is_drawn_in_its_balls_colour(drawn):
    ax = drawn["fig_variance_change.png"].axes[0]
    lines = {line.get_label(): line for line in ax.get_lines() if line.get_label() in NAMES}
    assert set(lines) == set(NAMES[:-1])
    for name, line in lines.items():
        colour = name.split("(")[1].rstrip(")")
        assert np.allclose(_rgb(line.get_color()), COLOURS[colour].rgba[:3], atol=1 / 255), name


def test_every_figure_shows_the_spread_over_trials(drawn):
    reward, change, quiescence = (drawn[n].axes[0] for n in FIGURE_NAMES)
    assert any(isinstance(c, PolyCollection) for c in reward.collections)
    bands = [c for c in change.collections if isinstance(c, PolyCollection)]
    assert len(bands) >= 3  # one band per behaviour, in its colour
    band_colours = [tuple(np.round(c.get_facecolor()[0][:3], 3)) for c in bands]
    assert tuple(np.round(_rgb(behaviour_colour("REACHTOUCH(blue)")), 3)) in band_colours
    assert quiescence.containers and any(getattr(c, "errorbar", None) for c in quiescence.containers)


def test_the_papers_values_stand_beside_the_measured(drawn):
    ax = drawn["fig_quiescence.png"].axes[0]
    paper = [c for c in ax.collections if c.get_label() == "Hart (2009)"]
    assert len(paper) == 1
    ys = sorted(paper[0].get_offsets()[:, 1])
    assert ys == sorted(PAPER["three-objects"]["actions_before_quiescence"].values())
    reward = drawn["fig_reward.png"].axes[0]
    assert any("Hart (2009)" in p.get_label() for p in reward.patches)  # habituation range


def test_titles_name_experiment_and_mode(drawn):
    for fig in drawn.values():
        title = fig.axes[0].get_title()
        assert "three-objects" in title and "sampled" in title


def test_events_are_marked_where_they_happen(drawn):
    for name in ("fig_reward.png", "fig_variance_change.png"):
        ax = drawn[name].axes[0]
        xs = {round(line.get_xdata()[0], 1) for line in ax.get_lines() if len(set(line.get_xdata())) == 1}
        assert {25.5, 50.5} <= xs, xs
        texts = [t.get_text() for t in ax.texts]
        assert "blue ball appears" in texts and "red ball moved" in texts


def test_the_novel_surprise_scenario_has_its_two_events():
    events = scenario_events(resolve_scenario("novel-surprise"))
    assert [(e.after, e.colour) for e in events] == [(25, "blue"), (50, "red")]


def test_the_png_shows_red_above_blue_in_their_colours():
    """Pixels, not artists: the drawn image holds the red ball's colour above the blue's."""
    from matplotlib import image as mpimg

    summary, arrays = _run()
    png = figures(summary, arrays)["fig_variance_change.png"]
    rgb = mpimg.imread(io.BytesIO(png))[..., :3]

    def rows(colour):
        near = np.abs(rgb - np.array(COLOURS[colour].rgba[:3])).max(axis=-1) < 0.06
        assert near.sum() > 50, colour
        return np.nonzero(near)[0].mean()

    assert rows("red") < rows("yellow") < rows("blue")  # image rows grow downward
    default_blue = np.abs(rgb - _rgb("C0")).max(axis=-1) < 0.03
    assert default_blue.sum() == 0  # no line in matplotlib's default colour


def test_plot_redraws_every_figure_of_an_output_folder(tmp_path, capsys):
    from dexter_drake.app.reproduce import reproduce

    reproduce(["novel-surprise"], trials=2, actions=55, show_progress=False, out=tmp_path)
    folder = tmp_path / "novel-surprise"
    for name in FIGURE_NAMES:
        (folder / name).write_bytes(b"stale")
    assert cli.main(["plot", str(tmp_path)]) == 0
    for name in FIGURE_NAMES:
        assert (folder / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert capsys.readouterr().out.count("wrote ") == len(FIGURE_NAMES)


def test_plot_of_a_folder_without_runs_is_one_line(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "summary.json").write_text(json.dumps({"experiment": "x"}))
    assert cli.main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(tmp_path) in err


@pytest.mark.parametrize("measure, label", [
    ({"magnitude": "log_trace", "normalisation": "none"}, "|Δ log tr C|"),
    ({"magnitude": "trace", "normalisation": "running_max"}, "|Δ tr C| / running max, all models"),
    ({"magnitude": "trace", "normalisation": "per_model"}, "|Δ tr C| / the model's own running max"),
    (None, "|ΔΣ|")])
def test_the_variance_axis_says_what_the_run_measured(measure, label):
    import matplotlib.pyplot as plt

    summary, arrays = _run()
    if measure is not None:
        summary["variance_change"] = measure
    fig = draw(summary, arrays)["fig_variance_change.png"]
    ylabel = fig.axes[0].get_ylabel()
    plt.close("all")
    assert ylabel.startswith(label + " (band") and "normalised" not in ylabel


def test_the_variance_band_never_dips_below_zero():
    """A quantile band of |change| >= 0: with changes mostly 0 and a few large (a std band's worst
    case), the band stays at or above 0 and inside the data's range."""
    import matplotlib.pyplot as plt

    summary, arrays = _run()
    rng = np.random.default_rng(3)
    change = np.where(rng.random(arrays["change"].shape) < 0.2, 1.0, 0.0)
    arrays["change"] = change
    summary["mean_variance_change"] = {NAMES[i]: list(change[:, :, i].mean(axis=0)) for i in range(3)}
    ax = draw(summary, arrays)["fig_variance_change.png"].axes[0]
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    plt.close("all")
    assert len(bands) == 3
    for band in bands:
        y = np.concatenate([p.vertices[:, 1] for p in band.get_paths()])
        assert y.min() >= 0.0 and y.max() <= 1.0
