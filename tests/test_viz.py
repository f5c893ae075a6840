"""Tests of scrnn_lite.viz: what each picture draws, checked on the artists' data."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_rgb  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3D  # noqa: E402
from PIL import Image  # noqa: E402

from data_tools.errors import DataError  # noqa: E402
from data_tools.kinematics import forward_kinematics  # noqa: E402
from data_tools.protocol import ProtocolResult  # noqa: E402
from data_tools.skeleton import PARENTS_32  # noqa: E402
from scrnn_lite import viz  # noqa: E402
from scrnn_lite.viz import skeletons  # noqa: E402

# Hand-summed bone offsets of the zero pose (mm, H3.6M y): Hips -> Spine -> Spine1 ->
# Neck -> Head, and Hips -> RightUpLeg -> RightLeg -> RightFoot.
HEAD_Y = 0.1 + 233.383263 + 257.077681 + 121.134938
RIGHT_FOOT_Y = -(442.894612 + 454.206447)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _frames(n, seed, scale=0.3):
    """n random expmap frames [n, 99]; every frame differs from the others."""
    return np.random.default_rng(seed).normal(0.0, scale, (n, 99))


def _ax3d():
    return plt.figure().add_subplot(projection="3d")


def _line3d(ax):
    return [line for line in ax.lines if isinstance(line, Line3D)]


# --- skeletons -----------------------------------------------------------------------


def test_bone_sides_follow_joint_names():
    # 32 joints, root excluded: 31 bones; the two legs have 5 bones each (hip to end
    # site), the two arms 8 each (clavicle to both end sites), the trunk 5.
    assert len(viz.BONES_32) == 31
    sides = dict(zip((j for _, j in viz.BONES_32), viz.BONE_SIDES_32))
    assert [j for j, s in sides.items() if s == "right"] == [1, 2, 3, 4, 5, *range(24, 32)]
    assert [j for j, s in sides.items() if s == "left"] == [6, 7, 8, 9, 10, *range(16, 24)]
    assert [j for j, s in sides.items() if s == "centre"] == [11, 12, 13, 14, 15]


def test_plot_pose_draws_31_bones_at_the_forward_kinematics_positions():
    frame = _frames(1, seed=0)[0]
    ax = viz.plot_pose(_ax3d(), frame)
    lines = _line3d(ax)
    assert len(lines) == 31
    pos = forward_kinematics(frame)  # [32, 3], H3.6M axes
    for line, (p, j) in zip(lines, viz.BONES_32):
        assert PARENTS_32[j] == p
        xs, ys, zs = (np.asarray(v) for v in line.get_data_3d())
        # plotted (x, -z, y): parent then child
        np.testing.assert_allclose(xs, pos[[p, j], 0])
        np.testing.assert_allclose(ys, -pos[[p, j], 2])
        np.testing.assert_allclose(zs, pos[[p, j], 1])


def test_plot_pose_zero_pose_stands_upright_in_a_fixed_box():
    ax = viz.plot_pose(_ax3d(), np.zeros(99), label="rest")
    ends = {j: line.get_data_3d() for line, (_, j) in zip(_line3d(ax), viz.BONES_32)}
    head_z = ends[14][2][1]  # child end of Neck -> Head, plotted vertical
    hips_z = ends[1][2][0]  # parent end of Hips -> RightUpLeg
    foot_z = ends[3][2][1]
    assert hips_z == 0.0
    assert head_z == pytest.approx(HEAD_Y)
    assert foot_z == pytest.approx(RIGHT_FOOT_Y)
    assert head_z > hips_z > foot_z
    assert ax.get_xlim() == ax.get_ylim() == ax.get_zlim() == (-1000.0, 1000.0)
    labels = [line.get_label() for line in ax.lines if not line.get_label().startswith("_")]
    assert labels == ["rest"]  # one legend entry per skeleton


def test_plot_pose_colours_left_and_right_limbs_in_two_shades():
    ax = viz.plot_pose(_ax3d(), np.zeros(99), color=(0.2, 0.4, 0.6))
    colour = {j: to_rgb(line.get_color()) for line, (_, j) in zip(_line3d(ax), viz.BONES_32)}
    np.testing.assert_allclose(colour[13], (0.2, 0.4, 0.6))  # trunk: the colour itself
    np.testing.assert_allclose(colour[7], (0.6, 0.7, 0.8))  # LeftLeg: halfway to white
    np.testing.assert_allclose(colour[25], (0.12, 0.24, 0.36))  # RightArm: 0.6 x colour
    assert {colour[j] for j in (6, 7, 8, 17, 18, 19)} == {colour[7]}
    assert {colour[j] for j in (1, 2, 3, 25, 26, 27)} == {colour[25]}


def test_plot_pose_rejects_a_frame_that_is_not_99_d():
    with pytest.raises(DataError, match="frame99.*\\(96,\\)"):
        viz.plot_pose(_ax3d(), np.zeros(96))


def test_sequence_strip_has_one_panel_of_31_bones_per_drawn_frame():
    frames = _frames(12, seed=1)
    fig = viz.plot_sequence_strip(frames, every=5, title="walking")
    assert len(fig.axes) == 3  # frames 0, 5, 10
    assert [ax.get_title().split("\n")[0] for ax in fig.axes] == ["0", "5", "10"]
    assert fig.axes[1].get_title().split("\n")[1] == "0.20 s"  # 5 frames at 25 Hz
    assert fig.get_suptitle() == "walking"
    for ax, t in zip(fig.axes, (0, 5, 10)):
        lines = _line3d(ax)
        assert len(lines) == 31
        # bone Hips -> Spine ends at joint 11 of frame t
        spine = lines[[j for _, j in viz.BONES_32].index(11)]
        np.testing.assert_allclose(spine.get_data_3d()[2][1], forward_kinematics(frames[t])[11, 1])


def test_sequence_strip_rejects_a_step_below_one():
    with pytest.raises(DataError, match="every"):
        viz.plot_sequence_strip(_frames(4, seed=1), every=0)


# --- animation -----------------------------------------------------------------------

TINY = {"panel_size": 1.5, "dpi": 40}


def _gif_frames(path):
    with Image.open(path) as im:
        frames = []
        for i in range(im.n_frames):
            im.seek(i)
            frames.append((np.asarray(im.convert("RGB")), im.info["duration"]))
        return frames


def _reddish(rgb):
    """Pixels in the prediction's red shades (red well above green and blue)."""
    r, g, b = (rgb[..., c].astype(int) for c in range(3))
    return int(((r > g + 60) & (r > b + 60)).sum())


def test_animate_prediction_gif_plays_observed_then_future_frames(tmp_path):
    obs, truth, pred = _frames(3, seed=2), _frames(2, seed=3), _frames(2, seed=4)
    out = viz.animate_prediction(obs, truth, pred, path=tmp_path / "clip.gif", **TINY)
    assert out == str(tmp_path / "clip.gif")
    assert (tmp_path / "clip.gif").stat().st_size > 0
    frames = _gif_frames(out)
    assert frames[0][0].shape[:2] == (76, 120)  # two panels
    assert len(frames) == 5  # 3 observed + 2 future, every frame
    assert all(d == 40 for _, d in frames)  # real time at 25 Hz
    # the prediction panel (right half) turns red at the first future frame, not before
    right = [rgb[:, rgb.shape[1] // 2 :] for rgb, _ in frames]
    assert [_reddish(r) > 0 for r in right] == [False, False, False, True, True]
    assert _reddish(frames[-1][0][:, : frames[-1][0].shape[1] // 2]) == 0  # truth: blue


def test_animate_prediction_subsamples_with_every_and_max_frames(tmp_path):
    obs, truth = _frames(3, seed=2), _frames(2, seed=3)
    models = {"zero-velocity": np.repeat(obs[-1:], 2, 0), "model": _frames(2, seed=4)}
    out = viz.animate_prediction(obs, truth, models, tmp_path / "a.gif", every=2, **TINY)
    frames = _gif_frames(out)
    assert len(frames) == 3  # timeline frames 0, 2, 4
    assert frames[0][1] == 80  # each drawn frame lasts 2 / 25 s
    # three panels of 1.5 in, 1.5 + 0.4 in high, at 40 dpi: 180 x 76 pixels
    assert frames[0][0].shape[:2] == (76, 180)
    out = viz.animate_prediction(obs, truth, models, tmp_path / "b.gif", max_frames=2, **TINY)
    frames = _gif_frames(out)
    assert len(frames) == 2  # step widened to ceil(5 / 2) = 3: frames 0, 3
    assert frames[0][1] == 120


def test_animate_prediction_html_file_and_string(tmp_path):
    obs, truth, pred = _frames(2, seed=5), _frames(1, seed=6), _frames(1, seed=7)
    out = viz.animate_prediction(obs, truth, pred, tmp_path / "clip.html", **TINY)
    text = (tmp_path / "clip.html").read_text()
    assert out == str(tmp_path / "clip.html")
    assert "<script" in text
    assert text.count("data:image/png;base64") == 3  # one embedded image per frame
    html = viz.animate_prediction(obs, truth, pred, fmt="html", **TINY)
    assert isinstance(html, str) and "<script" in html
    gif = viz.animate_prediction(obs, truth, pred, fmt="gif", **TINY)
    assert gif[:6] == b"GIF89a"
    assert plt.get_fignums() == []  # the clip's figure is closed, no stray still


def test_animate_prediction_html_is_the_same_bytes_for_the_same_clip():
    import re

    obs, truth, pred = _frames(2, seed=5), _frames(1, seed=6), _frames(1, seed=7)
    first = viz.animate_prediction(obs, truth, pred, fmt="html", **TINY)
    assert first == viz.animate_prediction(obs, truth, pred, fmt="html", **TINY)
    other = viz.animate_prediction(obs, truth, _frames(1, seed=8), fmt="html", **TINY)
    ids = {html: set(re.findall(r'id="_anim_img(\w+)"', html)) for html in (first, other)}
    assert all(len(found) == 1 for found in ids.values()) and ids[first] != ids[other]
    named = viz.animate_prediction(obs, truth, pred, fmt="html", html_id="walk_1", **TINY)
    assert 'id="_anim_imgwalk_1"' in named and "animwalk_1 = new Animation(" in named
    assert named.replace("walk_1", "X") == first.replace(ids[first].pop(), "X")
    with pytest.raises(DataError, match="html_id: expected letters, digits and _"):
        viz.animate_prediction(obs, truth, pred, fmt="html", html_id="a-b")


def test_animate_prediction_checks_its_inputs():
    obs, truth = _frames(3, seed=2), _frames(2, seed=3)
    with pytest.raises(DataError, match="'bad'.*3 frames.*has 2"):
        viz.animate_prediction(obs, truth, {"bad": _frames(3, seed=4)}, fmt="html")
    with pytest.raises(DataError, match="observed"):
        viz.animate_prediction(obs[:, :98], truth, truth, fmt="html")
    with pytest.raises(DataError, match="fmt"):
        viz.animate_prediction(obs, truth, truth, fmt="mp4")


def _colors(ax):
    return [to_rgb(line.get_color()) for line in _line3d(ax)]


def test_prediction_strip_draws_truth_then_each_model_and_prints_their_mpjpe(capsys):
    from data_tools.kinematics import mpjpe

    truth = _frames(10, seed=20)
    models = {"zero-velocity": np.repeat(truth[:1], 10, 0), "model": _frames(10, seed=21)}
    fig = viz.show_prediction_strip(truth, models, horizons_ms=(80, 400))
    assert len(fig.axes) == 3 * 2  # rows: truth and the two models; a column per horizon
    truth_panel, zv_panel = fig.axes[1], fig.axes[2]  # truth at 400 ms, zero-velocity at 80
    assert len(_line3d(truth_panel)) == 31 and len(_line3d(zv_panel)) == 62  # ghost + model
    blue = skeletons._bone_colors(viz.OBSERVED_COLOR)
    red = skeletons._bone_colors(viz.PREDICTED_COLOR)
    assert _colors(truth_panel) == blue
    assert _colors(zv_panel) == blue + red  # the ghost of the truth, then the model
    ghost = _line3d(zv_panel)[0]
    assert ghost.get_alpha() < 1.0 and _line3d(zv_panel)[31].get_alpha() in (None, 1.0)
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == "MPJPE (mm) of this window at 80, 400 ms:"
    for line, pred in zip(lines[1:], models.values()):
        errors = mpjpe(forward_kinematics(pred[[1, 9]]), forward_kinematics(truth[[1, 9]]))
        assert line.split()[-2:] == [f"{e:.0f}" for e in errors]
    assert lines[1].startswith("  zero-velocity ") and lines[2].startswith("  model ")
    assert [t.get_text() for t in fig.texts] == ["ground truth", "zero-velocity", "model"]


def test_prediction_strip_checks_its_inputs():
    truth = _frames(10, seed=20)
    with pytest.raises(DataError, match="horizons from 40 to 400 ms.*got \\[80, 440\\]"):
        viz.show_prediction_strip(truth, truth, horizons_ms=(80, 440))
    with pytest.raises(DataError, match="'m': 9 frames, ground_truth has 10"):
        viz.show_prediction_strip(truth, {"m": truth[:9]})
    with pytest.raises(DataError, match="empty"):
        viz.show_prediction_strip(truth, {})


# --- heatmaps ------------------------------------------------------------------------


def test_skeleton_attention_image_is_the_input_with_1_based_axes():
    alpha = np.random.default_rng(8).dirichlet(np.ones(50), size=25)  # [T', T]
    ax = viz.plot_skeleton_attention(alpha)
    image = ax.images[0]
    np.testing.assert_array_equal(image.get_array(), alpha)
    assert image.get_extent() == [0.5, 50.5, 25.5, 0.5]
    assert "observed frame" in ax.get_xlabel()
    assert "decoding step" in ax.get_ylabel()
    assert len(ax.figure.axes) == 2  # heatmap and colour bar
    one_step = viz.plot_skeleton_attention(alpha[0], colorbar=False)
    np.testing.assert_array_equal(one_step.images[0].get_array(), alpha[:1])


def test_joint_attention_masks_the_diagonal():
    rng = np.random.default_rng(9)
    alpha = rng.random((17, 17))
    ax = viz.plot_joint_attention(alpha)
    shown = ax.images[0].get_array()
    np.testing.assert_array_equal(np.ma.getmaskarray(shown), np.eye(17, dtype=bool))
    off = ~np.eye(17, dtype=bool)
    np.testing.assert_array_equal(shown.data[off], alpha[off])
    assert ax.get_yticklabels()[0].get_text() == "1 Hips"
    assert ax.get_yticklabels()[10].get_text() == "11 Head"
    assert "query joint" in ax.get_ylabel() and "key joint" in ax.get_xlabel()
    names = ["a", "b", "c"]
    small = viz.plot_joint_attention(rng.random((3, 3)), joint_names=names, colorbar=False)
    assert [t.get_text() for t in small.get_xticklabels()] == names


def test_joint_attention_rejects_non_square_and_wrong_names():
    with pytest.raises(DataError, match="square"):
        viz.plot_joint_attention(np.zeros((3, 4)))
    with pytest.raises(DataError, match="joint_names"):
        viz.plot_joint_attention(np.zeros((3, 3)), joint_names=["a", "b"])


def test_gamma_heatmap_groups_columns_by_joint():
    gamma = np.random.default_rng(10).uniform(0.2, 1.0, (25, 51))  # [T', d]
    ax = viz.plot_gamma(gamma)
    np.testing.assert_array_equal(ax.images[0].get_array(), gamma)
    assert list(ax.get_xticks()) == [3 * k + 1 for k in range(17)]  # joint middles
    assert len(ax.lines) == 16  # separators between 17 joints
    assert ax.images[0].get_clim() == (0.0, 1.0)
    plain = viz.plot_gamma(gamma[:, :50], colorbar=False)  # not 3K: no joint grouping
    assert len(plain.lines) == 0


# --- curves --------------------------------------------------------------------------


def test_loss_curves_hold_the_logged_points():
    rows = [
        {"step": 0, "loss": 1.0},
        {"step": 10, "loss": 0.5, "lr": 1e-3},
        {"step": 10, "val_error": 2.0},
        {"step": 20, "loss": 0.25},
        {"step": 20, "val_error": 1.5},
    ]
    ax = viz.plot_loss_curves(rows)
    np.testing.assert_array_equal(ax.lines[0].get_xydata(), [[0, 1.0], [10, 0.5], [20, 0.25]])
    assert ax.get_yscale() == "log"
    val_ax = ax.figure.axes[-1]
    assert val_ax is not ax
    np.testing.assert_array_equal(val_ax.lines[0].get_xydata(), [[10, 2.0], [20, 1.5]])
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["training loss", "validation error"]
    only_train = viz.plot_loss_curves(rows[:2])
    assert len(only_train.figure.axes) == 1


def test_loss_curves_need_some_data():
    with pytest.raises(DataError, match="log_rows"):
        viz.plot_loss_curves([{"step": 1}])
    with pytest.raises(DataError, match="row 0.*step"):
        viz.plot_loss_curves([{"loss": 1.0}])


RUNS = {
    "0.001": [{"step": 1, "loss": 4.0}, {"step": 2, "loss": 3.0}, {"step": 3, "loss": 2.5}],
    "0.01": [{"step": 1, "loss": 4.0}, {"step": 2, "val_error": 9.0}, {"step": 2, "loss": 1.0},
             {"step": 3, "loss": 1.5}],
}  # fmt: skip


def test_training_runs_draw_the_selected_run_bold_and_the_others_grey():
    ax = viz.plot_training_runs(RUNS, selected="0.01")
    grey, bold = ax.lines  # in the order of the runs
    np.testing.assert_array_equal(grey.get_xydata(), [[1, 4.0], [2, 3.0], [3, 2.5]])
    np.testing.assert_array_equal(bold.get_xydata(), [[1, 4.0], [2, 1.0], [3, 1.5]])
    assert to_rgb(grey.get_color()) == to_rgb("0.7") and bold.get_linewidth() > grey.get_linewidth()
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["0.01"]
    [name] = ax.texts  # the grey run is named at its last point
    assert name.get_text() == "0.001" and tuple(name.xy) == (3.0, 2.5)
    assert ax.get_yscale() == "log"
    first = viz.plot_training_runs(RUNS)  # the first run by default
    assert first.lines[0].get_linewidth() > first.lines[1].get_linewidth()


def test_training_runs_refuse_an_unknown_selection_and_runs_without_losses():
    with pytest.raises(DataError, match="selected: '1' is not one of the runs"):
        viz.plot_training_runs(RUNS, selected="1")
    with pytest.raises(DataError, match=r"runs\['v'\]: no row has a 'loss'"):
        viz.plot_training_runs({"v": [{"step": 1, "val_error": 1.0}]})
    with pytest.raises(DataError, match="no run"):
        viz.plot_training_runs({})


def test_show_training_runs_prints_first_last_and_lowest_loss(capsys):
    fig = viz.show_training_runs(RUNS, "0.01")
    assert capsys.readouterr().out == (
        "0.01: training loss 4.000 at step 1, 1.500 at step 3 (lowest 1.000, step 2)\n"
    )
    assert len(fig.axes[0].lines) == 2


def test_training_runs_explorer_redraws_for_each_run(capsys):
    player = viz.training_runs_explorer(RUNS, description="lr")
    [slider] = player.children[0].children
    assert slider.options == ("0.001", "0.01") and slider.description == "lr"
    capsys.readouterr()
    slider.value = "0.01"
    assert _redrawn(capsys.readouterr().out).startswith("0.01: training loss 4.000 at step 1")


def _result(curves, metric="euler", horizons=(80, 160)):
    actions = {a: {ms: float(c[ms // 40 - 1]) for ms in horizons} for a, c in curves.items()}
    return ProtocolResult(5, "srnn8", metric, horizons, actions, {}, {}, curves)


def test_error_curves_average_over_actions_one_line_per_model():
    a = _result(
        {"walking": np.array([1.0, 2.0, 3.0, 4.0]), "eating": np.array([3.0, 4.0, 5.0, 6.0])}
    )
    b = _result(
        {"walking": np.array([0.5, 0.5, 0.5, 0.5]), "eating": np.array([1.5, 1.5, 1.5, 1.5])}
    )
    ax = viz.plot_error_curves({"zero-velocity": a, "scrnn": b})
    assert len(ax.lines) == 2
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), [40, 80, 120, 160])
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), [1.0, 1.0, 1.0, 1.0])
    assert ax.lines[0].get_markevery() == [1, 3]  # 80 ms and 160 ms
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["zero-velocity", "scrnn"]
    assert list(ax.get_xticks()) == [80, 160]
    assert ax.get_ylabel() == "Euler-angle error (rad)"
    marked = viz.plot_error_curves({"m": a}, horizons_ms=(120,))
    assert marked.lines[0].get_markevery() == [2]


def test_error_curves_without_curves_use_the_table_values():
    r = _result({"walking": np.array([1.0, 2.0, 3.0, 4.0])}, metric="mpjpe_mm")
    r.curves = {}  # as read back from JSON
    ax = viz.plot_error_curves({"m": r})
    np.testing.assert_array_equal(ax.lines[0].get_xydata(), [[80, 2.0], [160, 4.0]])
    assert ax.get_ylabel() == "MPJPE (mm)"


def test_error_curves_refuse_mixed_metrics():
    a = _result({"walking": np.ones(4)})
    b = _result({"walking": np.ones(4)}, metric="mpjpe_mm")
    with pytest.raises(DataError, match="mixed metrics"):
        viz.plot_error_curves({"a": a, "b": b})


def _evaluated(scale: float):
    """What evaluate returns for a model whose errors are ``scale`` times a fixed curve."""
    walking, eating = np.arange(1.0, 5.0), np.arange(3.0, 7.0)
    return {
        "euler": _result({"walking": scale * walking, "eating": scale * eating}),
        "mpjpe_mm": _result({"walking": 100 * scale * walking, "eating": 100 * scale * eating},
                            metric="mpjpe_mm"),
    }  # fmt: skip


def test_show_error_curves_draws_and_prints_the_mean_or_one_action(capsys):
    results = {"zero-velocity": _evaluated(1.0), "model": _evaluated(0.5)}
    fig = viz.show_error_curves(results, trained_ms=120)
    ax = fig.axes[0]
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), [2.0, 3.0, 4.0, 5.0])
    assert ax.get_title() == "mean over 2 actions: error vs time"
    assert ax.lines[-1].get_xdata()[0] == 120  # the dashed line of the trained horizon
    assert capsys.readouterr().out.splitlines() == [
        "mean over 2 actions, Euler-angle error (rad) at 80, 160 ms:",
        "  zero-velocity 3.000 5.000",
        "  model         1.500 2.500",
    ]
    fig = viz.show_error_curves(results, "eating", "mpjpe_mm")
    np.testing.assert_array_equal(fig.axes[0].lines[1].get_ydata(), [150.0, 200.0, 250.0, 300.0])
    assert len(fig.axes[0].lines) == 2 and fig.axes[0].get_title() == "eating: error vs time"
    assert capsys.readouterr().out.splitlines() == [
        "eating, MPJPE (mm) at 80, 160 ms:",
        "  zero-velocity 400.0 600.0",
        "  model         200.0 300.0",
    ]


def test_show_error_curves_names_what_is_missing():
    results = {"m": _evaluated(1.0)}
    with pytest.raises(DataError, match=r"action 'sitting': not scored; scored: \['walking', "):
        viz.show_error_curves(results, "sitting")
    with pytest.raises(DataError, match=r"results\['m'\]: no metric 'mpjpe'"):
        viz.show_error_curves(results, metric="mpjpe")
    with pytest.raises(DataError, match="no model"):
        viz.show_error_curves({})


def test_error_curve_explorer_redraws_for_each_action_and_metric(capsys):
    explorer = viz.error_curve_explorer({"m": _evaluated(1.0)})
    action, metric = explorer.children[0].children
    assert action.options == ("mean over actions", "walking", "eating")
    assert metric.options == (("Euler angles", "euler"), ("MPJPE", "mpjpe_mm"))
    capsys.readouterr()
    action.value = "walking"
    assert _redrawn(capsys.readouterr().out).startswith("walking, Euler-angle error (rad) at")
    metric.value = "mpjpe_mm"
    assert _redrawn(capsys.readouterr().out).startswith("walking, MPJPE (mm) at 80, 160 ms:")


# --- lesson pictures -----------------------------------------------------------------


def test_diagram_positions_put_the_17_joints_in_a_readable_front_view():
    from data_tools.skeleton import joint_layout

    xy = viz.diagram_positions()
    assert xy.shape == (17, 2)
    assert np.unique(xy.round(1), axis=0).shape[0] == 17  # no two joints on one spot
    np.testing.assert_allclose(xy[0], (0.0, 0.0))  # the hips at the origin
    assert xy[10, 1] == xy[:, 1].max()  # the head on top
    assert xy[13, 0] > 0 > xy[16, 0]  # left hand (14) on the +x side, right hand (17) on -x
    assert xy[3, 1] < xy[2, 1] < xy[1, 1]  # right leg hangs down: hip, knee, ankle
    assert xy[8, 1] > xy[7, 1] > xy[0, 1]  # the spine drawn between the hips and the thorax
    assert joint_layout("paper17").parents[7] == 0


def test_plot_joint_order_draws_one_arrow_per_step_red_where_no_bone():
    from matplotlib.colors import to_rgba
    from matplotlib.patches import FancyArrowPatch

    from data_tools.skeleton import joint_order

    printed = joint_order("traveling-as-printed")
    ax = viz.plot_joint_order(printed, title="as printed")
    arrows = [p for p in ax.patches if isinstance(p, FancyArrowPatch)]
    assert len(arrows) == len(printed) - 2  # 33 joints, 32 steps, one of them stays (a ring)
    red = [i for i, a in enumerate(arrows) if a.get_edgecolor() == to_rgba(viz.NON_BONE_COLOR)]
    assert red == [21]  # step 22 of 32 (15 -> 17); step 21 (15 -> 15) is the ring
    assert arrows[21].get_linestyle() == "--"
    rings = [line for line in ax.lines if line.get_marker() == "o"]
    assert len(rings) == 1
    np.testing.assert_allclose(rings[0].get_xydata()[0], viz.diagram_positions()[14])
    assert sorted(t.get_text() for t in ax.texts) == sorted(str(k) for k in range(1, 18))
    assert ax.get_title() == "as printed"
    corrected = viz.plot_joint_order(joint_order("traveling"))
    colors = {p.get_edgecolor() for p in corrected.patches if isinstance(p, FancyArrowPatch)}
    assert to_rgba(viz.NON_BONE_COLOR) not in colors and len(colors) > 10


def test_plot_joint_order_rejects_joints_outside_the_17():
    with pytest.raises(DataError, match="0..16"):
        viz.plot_joint_order([0, 17])


def test_plot_matrix_is_the_matrix_with_1_based_integer_ticks():
    m = np.arange(12.0).reshape(3, 4)
    ax = viz.plot_matrix(m, title="G", vmin=0.0, vmax=20.0)
    np.testing.assert_array_equal(ax.images[0].get_array(), m)
    assert ax.images[0].get_extent() == [0.5, 4.5, 3.5, 0.5]
    assert ax.images[0].get_clim() == (0.0, 20.0)
    assert all(float(t).is_integer() for t in ax.get_xticks())
    assert ax.get_title() == "G" and len(ax.figure.axes) == 2
    with pytest.raises(DataError, match="2-d"):
        viz.plot_matrix(np.zeros(3))


def test_plot_protocol_windows_draws_observed_then_future_bars():
    starts = [(1, 18), (2, 63), (1, 28)]
    ax = viz.plot_protocol_windows(starts, (250, 260))
    bars = ax.patches
    assert len(bars) == 2 + 2 * len(starts)
    assert [b.get_width() for b in bars[:2]] == [250, 260]  # the recordings
    for k, (sub, s) in enumerate(starts):
        observed, future = bars[2 + 2 * k], bars[3 + 2 * k]
        assert (observed.get_x(), observed.get_width()) == (s, 50)
        assert (future.get_x(), future.get_width()) == (s + 50, 100)
        assert abs(observed.get_y() + observed.get_height() / 2 - sub) < 0.5
    assert [t.get_text() for t in ax.texts] == ["0", "1", "2"]


def test_show_frame_prints_the_hands_and_feet_and_draws_the_frame(capsys):
    frames = _frames(3, seed=11)
    fig = viz.show_frame(frames, 2)
    line = capsys.readouterr().out.strip()
    pos = forward_kinematics(frames[2])
    x, y, z = np.round(pos[19]).astype(int)  # LeftHand
    assert line.startswith("frame 2 of 0..2 (0.08 s), mm: ")
    assert f"LeftHand ({x}, {y}, {z})" in line
    assert [p.split(" (")[0] for p in line.split(": ")[1].split("), ")] == [
        "LeftHand", "RightHand", "LeftFoot", "RightFoot"]  # fmt: skip
    assert len(_line3d(fig.axes[0])) == 31
    with pytest.raises(DataError, match="frame: expected 0..2"):
        viz.show_frame(frames, 3)


def _redrawn(out: str) -> str:
    """What a widget printed after clearing its output (outside a kernel, clear_output
    writes terminal codes ending in a carriage return)."""
    return out.split("\r")[-1]


def test_skeleton_player_redraws_when_the_slider_moves(capsys):
    frames = _frames(4, seed=12)
    player = viz.skeleton_player(frames)
    play, slider = player.children[0].children
    assert (slider.min, slider.max, play.max) == (0, 3, 3)
    assert play.interval == 40  # 25 frames per second
    capsys.readouterr()
    slider.value = 3
    assert _redrawn(capsys.readouterr().out).startswith("frame 3 of 0..3 (0.12 s)")


def test_show_rbf_prints_the_weights_of_step_t_and_draws_I_and_G(capsys):
    import torch

    from scrnn_lite import losses

    frames = np.random.default_rng(13).normal(size=(5, 3))
    fig = viz.show_rbf(frames, tau=1.5, step=3)
    x = torch.as_tensor(frames)[None]
    I = losses.rbf_weights(x, 1.5)[0]
    G = losses.weighted_gram_matrices(x, I[None])[0, 2, :3, :3]
    weights = " ".join(f"{w:.2f}" for w in I[:3, 2].tolist())
    assert capsys.readouterr().out == f"tau = 1.5, t' = 3: I[i, 3] for i = 1..3: {weights}\n"
    left, right = fig.axes[:2]  # then the two colour bars
    np.testing.assert_allclose(left.images[0].get_array(), I.numpy())
    np.testing.assert_allclose(right.images[0].get_array(), G.numpy())
    with pytest.raises(DataError, match="step: expected t' in 1..5"):
        viz.show_rbf(frames, step=6)


def test_rbf_explorer_redraws_for_each_tau(capsys):
    player = viz.rbf_explorer(np.random.default_rng(14).normal(size=(4, 2)))
    tau, step = player.children[0].children
    assert (tau.value, step.value, step.max) == (2.0, 4, 4)
    capsys.readouterr()
    tau.value = 0.5
    assert _redrawn(capsys.readouterr().out).startswith("tau = 0.5, t' = 4:")


# --- attention on the frames and on the skeleton (notebook 02) --------------------------


def _joint_weights(seed, k=17, steps=1):
    """Rows of softmax weights over l != k: [steps, k, k], zero diagonal."""
    rng = np.random.default_rng(seed)
    w = np.exp(rng.normal(size=(steps, k, k)))
    w[:, np.arange(k), np.arange(k)] = 0.0
    return w / w.sum(-1, keepdims=True)


def test_plot_joint_weights_colours_every_joint_but_the_query():
    w = _joint_weights(21)[0, 13]
    ax = viz.plot_joint_weights(w, query=13)
    dots = ax.collections[0]
    shown = dots.get_array()
    assert shown.mask.tolist() == [k == 13 for k in range(17)]
    np.testing.assert_allclose(shown.compressed(), np.delete(w, 13))
    np.testing.assert_allclose(dots.get_offsets(), viz.diagram_positions())
    assert dots.get_clim() == (0.0, np.delete(w, 13).max())
    big, small = int(np.argmax(np.where(np.arange(17) == 13, -1, w))), int(np.argmin(w))
    assert dots.get_sizes()[big] > dots.get_sizes()[small]
    assert [t.get_text() for t in ax.texts] == [str(k + 1) for k in range(17)]
    assert viz.plot_joint_weights(w, 13, vmax=1.0).collections[0].get_clim() == (0.0, 1.0)


def test_plot_joint_weights_rejects_other_skeletons_and_joints():
    with pytest.raises(DataError, match="the paper's 17 joints, got K = 5"):
        viz.plot_joint_weights(np.ones(5) / 5)
    with pytest.raises(DataError, match="query: expected a 0-based joint 0..16, got 17"):
        viz.plot_joint_weights(np.ones(17) / 17, query=17)


def test_plot_frame_attention_draws_the_weights_and_the_extreme_frames():
    frames = _frames(40, seed=22)
    alpha = np.exp(np.sin(np.arange(40) / 3.0))
    alpha /= alpha.sum()
    fig = viz.plot_frame_attention(frames, alpha, n_poses=4)
    bars = fig.axes[0].patches
    np.testing.assert_allclose([b.get_height() for b in bars], alpha)
    assert [b.get_x() + b.get_width() / 2 for b in bars] == list(range(1, 41))
    titles = [ax.get_title() for ax in fig.axes[1:]]
    frames_shown = [int(t.split(":")[0].split()[1]) for t in titles]
    assert frames_shown == sorted(frames_shown) and len(frames_shown) == 4
    assert int(np.argmax(alpha)) + 1 in frames_shown and int(np.argmin(alpha)) + 1 in frames_shown
    assert min(np.diff(frames_shown)) >= 40 // 8  # spread over the window
    assert all(len(_line3d(ax)) == 31 for ax in fig.axes[1:])
    with pytest.raises(DataError, match=r"alpha_skel: expected one weight per frame \[40\]"):
        viz.plot_frame_attention(frames, alpha[:-1])


def test_show_attention_step_prints_both_attentions_of_the_step(capsys):
    alpha_skel = np.full((3, 10), 0.1)
    alpha_skel[1, 6], alpha_skel[1, 2] = 0.19, 0.01
    alpha_joint = _joint_weights(23, steps=3)
    row = alpha_joint[1, 4]
    most, least = int(np.argmax(row)), int(np.argmin(np.where(row > 0, row, 1.0)))
    fig = viz.show_attention_step(alpha_skel, alpha_joint, step=2, query=4)
    line = capsys.readouterr().out.strip()
    assert line.startswith("step 2 of 3: alpha^e from 0.01 (frame 3) to 0.19 (frame 7), "
                           "uniform 0.1; joint 5 LeftUpLeg weighs ")  # fmt: skip
    assert f" {most + 1} " in line.split("weighs")[1].split("most")[0]
    assert f"and {least + 1} " in line and line.endswith("uniform 0.0625")
    np.testing.assert_allclose([b.get_height() for b in fig.axes[0].patches], alpha_skel[1])
    with pytest.raises(DataError, match="step: expected n in 1..3, got 4"):
        viz.show_attention_step(alpha_skel, alpha_joint, step=4)
    with pytest.raises(DataError, match="the same T' steps"):
        viz.show_attention_step(alpha_skel[:2], alpha_joint)


def test_attention_player_redraws_for_each_step_and_query(capsys):
    alpha_skel = np.full((4, 6), 1 / 6)
    player = viz.attention_player(alpha_skel, _joint_weights(24, steps=4))
    step, query = player.children[0].children
    assert (step.min, step.max, query.value) == (1, 4, 0)
    assert query.options[13] == ("14 LeftHand", 13)
    capsys.readouterr()
    step.value = 3
    assert _redrawn(capsys.readouterr().out).startswith("step 3 of 4:")
    query.value = 13
    assert "joint 14 LeftHand weighs" in _redrawn(capsys.readouterr().out)


# --- the readings of the spatial GRU (notebook 03) ----------------------------------------


def _reading_results():
    grad = np.arange(1.0, 6.0)  # columns 1..4 observed, 5 the current pose
    return {
        "flatten": {"column_grad": grad, "output_change": np.full((2, 3), 1e-5)},
        "left3x3": {"column_grad": np.array([0, 0, 0, 0, 5.0]),
                    "output_change": np.zeros((2, 3))},
    }  # fmt: skip


def test_show_reading_sensitivity_prints_the_share_of_the_history(capsys):
    results = _reading_results()
    fig = viz.show_reading_sensitivity(results, "flatten")
    assert capsys.readouterr().out == (
        "flatten: the observed columns carry 66.7% of the gradient; the prediction moves by 1e-05\n"
    )
    left, right = fig.axes[:2]
    np.testing.assert_allclose(
        [b.get_height() for b in left.patches], results["flatten"]["column_grad"]
    )
    assert right.images[0].get_clim() == (0.0, 1e-5)  # one scale for every reading
    viz.show_reading_sensitivity(results, "left3x3")
    assert capsys.readouterr().out == (
        "left3x3: the observed columns carry 0.0% of the gradient; the prediction moves by "
        "exactly 0 (bit for bit the same)\n"
    )
    with pytest.raises(DataError, match="reading: expected one of"):
        viz.show_reading_sensitivity(results, "per_column")


def test_reading_explorer_redraws_for_each_reading(capsys):
    menu = viz.reading_explorer(_reading_results()).children[0].children[0]
    assert menu.options == ("flatten", "left3x3")
    capsys.readouterr()
    menu.value = "left3x3"
    assert _redrawn(capsys.readouterr().out).startswith("left3x3: the observed columns carry 0.0%")


@pytest.mark.slow
def test_a_players_pictures_are_drawn_inside_it_in_a_notebook_kernel(tmp_path):
    """Under the inline backend each picture of a player is shown in the player's own
    output, the first one and the one after a move; none lands in a cell's outputs."""
    import nbformat

    from scrnn_lite import notebooks

    nb = nbformat.v4.new_notebook()
    nb.metadata.kernelspec = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbformat.v4.new_code_cell(source) for source in (
        "import numpy as np\nfrom scrnn_lite import teaching, viz\nteaching.setup()\n"
        "player = viz.skeleton_player(np.zeros((3, 99)))\nplayer",
        "player.children[0].children[1].value = 2",
    )]  # fmt: skip
    notebooks.execute(nb, tmp_path)
    for cell in nb.cells:
        assert not [out for out in cell.outputs if "image/png" in out.get("data", {})]
    state = nb.metadata.widgets[notebooks.WIDGET_STATE]["state"]
    (shown,) = [m["state"]["outputs"] for m in state.values() if m["model_name"] == "OutputModel"]
    assert [out["output_type"] for out in shown] == ["stream", "display_data"]
    assert shown[0]["text"].startswith("frame 2 of 0..2 (0.08 s)")
    assert "image/png" in shown[1]["data"]
