"""The evaluation protocol: seeded windows, horizons, the Euler error (hand-made examples),
scoring and the result formats; on the real data, the reference zero-velocity scores."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from data_tools.errors import DataError
from data_tools.h36m import ACTIONS, H36MDataset
from data_tools.kinematics import forward_kinematics
from data_tools.protocol import (
    HORIZONS_MS,
    N_FUTURE,
    N_OBSERVED,
    SEED,
    ProtocolResult,
    at_horizons,
    euler_errors,
    frames_for,
    horizon_index,
    load_windows,
    mpjpe_errors,
    results_table,
    score,
    to_euler,
    window_starts,
    zero_velocity,
)

HINGE = 2  # 32-skeleton joint whose triple is (a_t, 0, 0) in the files written here
HINGE_COL = 3 + 3 * HINGE


# --- windows and horizons ---------------------------------------------------------------


def test_horizon_index_table():
    table = {80: 1, 160: 3, 320: 7, 400: 9, 560: 13, 640: 15, 720: 17, 1000: 24}
    assert {ms: horizon_index(ms) for ms in table} == table
    assert HORIZONS_MS == tuple(table)
    assert frames_for(HORIZONS_MS) == 25
    assert frames_for((80, 160, 320, 400)) == 10
    assert horizon_index(40) == 0


def test_at_horizons_takes_one_frame_per_horizon_not_a_running_mean():
    curve = np.arange(25, dtype=np.float64) ** 2  # frame i has error i^2
    assert at_horizons(curve, (40, 80, 400, 1000)) == {40: 0.0, 80: 1.0, 400: 81.0, 1000: 576.0}
    assert all(type(v) is float for v in at_horizons(curve, HORIZONS_MS).values())
    with pytest.raises(DataError, match="horizon 100 ms"):
        at_horizons(curve, (100,))


@pytest.mark.parametrize("ms", [0, 20, 100, 1001, -40])
def test_bad_horizons_are_named(ms):
    with pytest.raises(DataError, match=f"horizon {ms} ms"):
        horizon_index(ms)


def hand_run(lengths: tuple[int, int], n: int) -> list[tuple[int, int]]:
    """The protocol's recipe, run by hand: one fresh legacy RandomState, alternating bounds."""
    rs = np.random.RandomState(1234567890)
    out = []
    for k in range(n):
        sub = k % 2 + 1
        out.append((sub, rs.randint(16, lengths[sub - 1] - 150)))
    return out


@pytest.mark.parametrize("lengths", [(190, 210), (819, 1000), (1500, 400), (167, 167)])
def test_window_starts_reproduce_the_seeded_legacy_draws(lengths):
    assert SEED == 1234567890
    starts = window_starts(lengths)
    assert starts == hand_run(lengths, 8)
    assert [sub for sub, _ in starts] == [1, 2] * 4
    for sub, s in starts:
        assert 16 <= s < lengths[sub - 1] - 150
        assert type(s) is int
    # a fresh generator per call: the same numbers again
    assert window_starts(lengths) == starts


def test_the_legacy_generator_matters():
    # the Generator API with the same seed draws other numbers: the test above can fail
    g = np.random.default_rng(1234567890)
    other = [(k % 2 + 1, int(g.integers(16, 1000 - 150))) for k in range(8)]
    assert window_starts((1000, 1000)) != other


def test_srnn256_extends_srnn8():
    lengths = (819, 1000)
    s256 = window_starts(lengths, 256)
    assert len(s256) == 256
    assert s256[:8] == window_starts(lengths, 8)
    assert s256 == hand_run(lengths, 256)
    assert sum(sub == 1 for sub, _ in s256) == 128 == sum(sub == 2 for sub, _ in s256)


@pytest.mark.parametrize("lengths, short", [((166, 400), 1), ((400, 100), 2)])
def test_too_short_sub_sequences_are_refused(lengths, short):
    with pytest.raises(DataError, match=f"sub-sequence {short} has {lengths[short - 1]} frames"):
        window_starts(lengths)


# --- a small dataset for the windows ----------------------------------------------------


def recording(rng, lines: int, sub: int) -> np.ndarray:
    """50 Hz frames: value 0 = the 25 Hz index of the line (half the line), value 1 = the
    sub-sequence, joint HINGE = (a_t, 0, 0) with a_t moving; the other joints wander."""
    t = np.arange(lines)
    f = np.cumsum(rng.normal(scale=0.02, size=(lines, 99)), axis=0)
    f[:, 0] = t / 2
    f[:, 1] = sub
    f[:, HINGE_COL] = 0.5 * np.sin(0.05 * t) + 0.1 * sub
    f[:, HINGE_COL + 1 : HINGE_COL + 3] = 0.0
    return np.round(f, 7)


# (action, sub) -> 50 Hz lines
LAYOUT = {
    ("walking", 1): 380,
    ("walking", 2): 421,
    ("eating", 1): 400,  # eating_2 missing
    ("smoking", 1): 332,  # 166 frames at 25 Hz: too short
    ("smoking", 2): 400,
    ("posing", 1): 500,
    ("posing", 2): 360,
}


@pytest.fixture(scope="module")
def small_root(tmp_path_factory, write_file):
    root = tmp_path_factory.mktemp("protocol-data")
    rng = np.random.default_rng(7)
    for (action, sub), lines in LAYOUT.items():
        write_file(root / "S5" / f"{action}_{sub}.txt.gz", recording(rng, lines, sub))
    write_file(root / "S1" / "walking_1.txt", recording(rng, 400, 1))
    return root


@pytest.fixture(scope="module")
def small_windows(small_root):
    return load_windows(H36MDataset(small_root), 5)


def test_load_windows_cuts_the_seeded_frames(small_root, small_windows):
    ds = H36MDataset(small_root)
    w = small_windows
    assert w.subject == 5 and w.windows == "srnn8"
    assert list(w.actions) == ["walking", "posing"]
    for action, aw in w.actions.items():
        lengths = (len(ds.load(5, action, 1)), len(ds.load(5, action, 2)))
        assert aw.starts == window_starts(lengths)
        assert aw.observed.shape == (8, N_OBSERVED, 99)
        assert aw.future.shape == (8, N_FUTURE, 99)
        for k, (sub, s) in enumerate(aw.starts):
            # value 0 is the 25 Hz frame index: observed s .. s+49, future s+50 .. s+149
            assert aw.observed[k, :, 0].tolist() == list(range(s, s + 50))
            assert aw.future[k, :, 0].tolist() == list(range(s + 50, s + 150))
            assert np.all(aw.observed[k, :, 1] == sub) and np.all(aw.future[k, :, 1] == sub)


def test_missing_and_short_sub_sequences_leave_an_action_unscored(small_root, small_windows):
    # by default: the actions the dataset holds for any subject
    unscored = small_windows.unscored
    assert set(unscored) == {"eating", "smoking"}
    assert "S5/eating_2" in unscored["eating"] and "missing" in unscored["eating"]
    assert "S5/eating_1" not in unscored["eating"]
    assert "sub-sequence 1 has 166 frames" in unscored["smoking"]
    # asked for all 15: an action with no recording at all is listed too
    every = load_windows(H36MDataset(small_root), 5, ACTIONS).unscored
    assert set(every) == set(ACTIONS) - {"walking", "posing"}
    assert "S5/walkingdog_1, S5/walkingdog_2" in every["walkingdog"]


def test_load_windows_errors(small_root):
    ds = H36MDataset(small_root)
    with pytest.raises(DataError, match="S11"):
        load_windows(ds, 11)
    with pytest.raises(DataError, match="srnn16"):
        load_windows(ds, 5, windows="srnn16")
    w = load_windows(ds, 5, actions=["posing", "walking"], windows="srnn256")
    assert list(w.actions) == ["posing", "walking"] and w.unscored == {}
    assert len(w.actions["posing"].starts) == 256
    assert (
        w.actions["posing"].starts[:8] == load_windows(ds, 5, ["posing"]).actions["posing"].starts
    )


# --- the Euler error --------------------------------------------------------------------


def moving_truth(rng, windows: int = 2) -> np.ndarray:
    """Ground truth [W, 100, 99] with every joint moving and HINGE = (a_t, 0, 0)."""
    f = np.cumsum(rng.normal(scale=0.05, size=(windows, N_FUTURE, 99)), axis=1)
    f[..., HINGE_COL] = 0.3 + 0.4 * np.sin(np.linspace(0, 3, N_FUTURE))
    f[..., HINGE_COL + 1 : HINGE_COL + 3] = 0.0
    return f


def test_to_euler_converts_triples_and_zeroes_the_root(rng):
    frames = rng.normal(size=(3, 99))
    frames[:, HINGE_COL : HINGE_COL + 3] = [[0.4, 0, 0], [-1.0, 0, 0], [2.0, 0, 0]]
    e = to_euler(frames)
    assert e.shape == (3, 99)
    assert np.all(e[:, :6] == 0.0)
    np.testing.assert_allclose(e[:, HINGE_COL], [-0.4, 1.0, -2.0], atol=1e-15)
    np.testing.assert_allclose(e[:, HINGE_COL + 1 : HINGE_COL + 3], 0.0, atol=1e-15)


@pytest.mark.parametrize("delta", [0.05, -0.2, 0.7])
def test_one_joint_off_about_x_gives_exactly_that_difference(rng, delta):
    truth = moving_truth(rng)
    pred = truth[:, :10].copy()
    pred[..., HINGE_COL] += delta
    err = euler_errors(pred, truth)
    assert err.shape == (2, 10)
    np.testing.assert_allclose(err, abs(delta), atol=1e-12)


def test_the_error_is_a_norm_over_values_not_a_mean(rng):
    truth = moving_truth(rng)
    truth[..., 3 + 3 * 7] = 0.2 + 0.3 * np.cos(np.linspace(0, 2, N_FUTURE))  # j7 (a_t, 0, 0)
    truth[..., 3 + 3 * 7 + 1 : 3 + 3 * 7 + 3] = 0.0
    pred = truth[:, :5].copy()
    pred[..., HINGE_COL] += 0.3
    pred[..., 3 + 3 * 7] -= 0.4
    np.testing.assert_allclose(euler_errors(pred, truth), 0.5, atol=1e-12)


def test_values_0_to_5_never_count(rng):
    truth = moving_truth(rng)
    pred = truth[:, :10].copy()
    pred[..., :6] += rng.normal(scale=3.0, size=pred[..., :6].shape)
    assert np.array_equal(euler_errors(pred, truth), np.zeros((2, 10)))


def test_a_constant_prediction_on_a_moving_truth_has_a_positive_error(rng):
    truth = moving_truth(rng)
    pred = np.repeat(truth[:, :1], 25, axis=1)  # constant: its own std is 0 everywhere
    err = euler_errors(pred, truth)
    assert err[:, 0].tolist() == [0.0, 0.0]  # the first frame is right
    assert np.all(err[:, 1:] > 0)
    # and it is the norm of the Euler difference over every moving value
    e_true, e_pred = to_euler(truth), to_euler(pred)
    expected = np.linalg.norm(e_pred - e_true[:, :25], axis=-1)
    np.testing.assert_allclose(err, expected, atol=1e-12)


def test_kept_values_come_from_all_100_truth_frames(rng):
    truth = moving_truth(rng, windows=1)
    # HINGE still for the first 10 frames, moving after them
    truth[0, :10, HINGE_COL] = 0.3
    pred = truth[:, :10].copy()
    pred[..., HINGE_COL] += 0.25
    np.testing.assert_allclose(euler_errors(pred, truth), 0.25, atol=1e-12)
    # still over all 100 frames: the value does not count, however wrong the prediction
    truth[0, :, HINGE_COL] = 0.3
    pred = truth[:, :10].copy()
    pred[..., HINGE_COL] += rng.normal(size=10)  # moving in the prediction only
    assert np.array_equal(euler_errors(pred, truth), np.zeros((1, 10)))


def test_the_keep_threshold_is_1e_4_on_the_truth(rng):
    truth = moving_truth(rng, windows=2)
    wiggle = np.where(np.arange(N_FUTURE) % 2, 1.0, -1.0)
    truth[0, :, HINGE_COL] = 0.3 + 0.5e-4 * wiggle  # std 5e-5 in Euler: not kept
    truth[1, :, HINGE_COL] = 0.3 + 2e-4 * wiggle  # std 2e-4: kept
    pred = truth[:, :3].copy()
    pred[..., HINGE_COL] += 0.1
    err = euler_errors(pred, truth)
    assert np.array_equal(err[0], np.zeros(3))
    np.testing.assert_allclose(err[1], 0.1, atol=1e-12)


def test_mpjpe_errors_are_fk_distances(rng):
    truth = moving_truth(rng)
    pred = truth[:, :4].copy()
    assert np.array_equal(mpjpe_errors(pred, truth), np.zeros((2, 4)))
    pred[..., :6] += 1.0  # root values are ignored
    assert np.array_equal(mpjpe_errors(pred, truth), np.zeros((2, 4)))
    pred[..., 3 + 3 * 26 : 6 + 3 * 26] += 0.3  # the right elbow: moves the hand and its ends
    p, t = forward_kinematics(pred), forward_kinematics(truth[:, :4])
    expected = np.linalg.norm(p - t, axis=-1).mean(-1)
    np.testing.assert_allclose(mpjpe_errors(pred, truth), expected, atol=1e-12)
    assert np.all(expected > 0)


# --- scoring ----------------------------------------------------------------------------


def oracle_for(windows, delta: float = 0.0):
    """A predictor that knows each window's future (looked up by its observed frames),
    optionally off by ``delta`` on HINGE's first value."""
    table = {}
    for aw in windows.actions.values():
        for obs, fut in zip(aw.observed, aw.future):
            table[obs.tobytes()] = fut
    calls = []

    def predict(observed, horizon):
        calls.append((observed.shape, horizon))
        out = np.stack([table[o.tobytes()][:horizon] for o in observed]).copy()
        out[..., HINGE_COL] += delta
        return out

    predict.calls = calls
    return predict


def test_a_perfect_predictor_scores_zero(small_windows):
    results = score(oracle_for(small_windows), small_windows)
    assert set(results) == {"euler", "mpjpe_mm"}
    for r in results.values():
        assert set(r.actions) == {"walking", "posing"}
        for v in r.actions.values():
            assert v == {ms: 0.0 for ms in HORIZONS_MS}
        assert r.average == {ms: 0.0 for ms in HORIZONS_MS}


def test_score_of_an_offset_predictor_is_the_offset(small_windows):
    predict = oracle_for(small_windows, delta=0.125)
    r = score(predict, small_windows, metrics=["euler"], name="offset")["euler"]
    assert predict.calls == [((8, 50, 99), 25), ((8, 50, 99), 25)]
    for v in r.actions.values():
        assert v == pytest.approx({ms: 0.125 for ms in HORIZONS_MS}, abs=1e-12)
    assert r.average == pytest.approx({ms: 0.125 for ms in HORIZONS_MS}, abs=1e-12)
    assert r.curves["walking"].shape == (25,)
    assert r.starts == {a: aw.starts for a, aw in small_windows.actions.items()}
    assert r.unscored == small_windows.unscored
    assert r.name == "offset" and r.metric == "euler" and r.subject == 5


def test_score_picks_single_frames_at_the_horizons(small_windows):
    # error growing with the frame index: e_i = 0.01 (i + 1) on HINGE
    table = oracle_for(small_windows)

    def ramp(observed, horizon):
        out = table(observed, horizon)
        out[..., HINGE_COL] += 0.01 * np.arange(1, horizon + 1)
        return out

    r = score(ramp, small_windows, horizons_ms=(80, 400), metrics=["euler"])["euler"]
    assert table.calls[-1][1] == 10  # only as many frames as the furthest horizon
    for v in r.actions.values():
        assert v == pytest.approx({80: 0.02, 400: 0.10}, abs=1e-12)  # frames 1 and 9
    assert r.horizons_ms == (80, 400)


def test_average_is_the_plain_mean_over_actions(small_windows):
    results = score(zero_velocity, small_windows, metrics=["euler"])
    r = results["euler"]
    for ms in HORIZONS_MS:
        assert r.average[ms] == pytest.approx(np.mean([v[ms] for v in r.actions.values()]))
    # and each action's value is the mean over its 8 windows at that frame
    aw = small_windows.actions["walking"]
    per_window = euler_errors(zero_velocity(aw.observed, 25), aw.future)
    assert r.actions["walking"][400] == pytest.approx(per_window[:, 9].mean(), abs=1e-15)


def test_zero_velocity_repeats_the_last_observed_frame(rng):
    observed = rng.normal(size=(3, 50, 99))
    pred = zero_velocity(observed, 7)
    assert pred.shape == (3, 7, 99)
    assert np.array_equal(pred, np.broadcast_to(observed[:, -1:], (3, 7, 99)))


def test_score_errors(small_windows):
    with pytest.raises(DataError, match=r"shape \(8, 24, 99\) for walking"):
        score(lambda obs, n: obs[:, : n - 1], small_windows)
    with pytest.raises(DataError, match="mpjpe_cm"):
        score(zero_velocity, small_windows, metrics=["mpjpe_cm"])


# --- result formats ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def zv_results(small_windows):
    return score(zero_velocity, small_windows, name="zero-velocity")


def test_json_shape(zv_results, tmp_path):
    r = zv_results["euler"]
    d = r.to_json()
    assert {"subject", "windows", "horizons_ms", "actions", "average", "starts", "unscored"} <= set(
        d
    )
    assert d["subject"] == 5 and d["windows"] == "srnn8"
    assert d["horizons_ms"] == list(HORIZONS_MS)
    assert list(d["actions"]) == ["walking", "posing"]
    for v in d["actions"].values():
        assert list(v) == [str(ms) for ms in HORIZONS_MS]
        assert all(isinstance(x, float) for x in v.values())
    assert list(d["average"]) == [str(ms) for ms in HORIZONS_MS]
    assert d["starts"]["walking"] == [list(p) for p in r.starts["walking"]]
    assert all(len(p) == 2 for p in d["starts"]["posing"])
    assert d["unscored"] == r.unscored
    # it survives a JSON file unchanged
    path = tmp_path / "zv.json"
    r.save_json(path)
    assert json.loads(path.read_text()) == json.loads(json.dumps(d))
    assert json.loads(path.read_text())["actions"]["walking"]["400"] == r.actions["walking"][400]


def test_markdown_lists_every_action_and_the_average(zv_results):
    md = zv_results["euler"].to_markdown()
    lines = md.splitlines()
    for action in ("walking", "posing"):
        (row,) = [ln for ln in lines if ln.startswith(f"| {action} |")]
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[1] == "zero-velocity"
        values = zv_results["euler"].actions[action]
        assert cells[2:] == [f"{values[ms]:.2f}" for ms in HORIZONS_MS]
    (avg,) = [ln for ln in lines if "average" in ln]
    assert avg.startswith("| **average (2)** | zero-velocity |")
    assert [c.strip() for c in avg.strip("|").split("|")][2:] == [
        f"{zv_results['euler'].average[ms]:.2f}" for ms in HORIZONS_MS
    ]
    assert "| action | method | 80ms |" in md
    assert "unscored: eating: missing S5/eating_2" in md
    mm = zv_results["mpjpe_mm"].to_markdown()
    assert "(mm)" in mm
    walking_mm = zv_results["mpjpe_mm"].actions["walking"][80]
    assert f"{walking_mm:.1f}" in mm


def test_results_table_puts_predictors_side_by_side(zv_results, small_windows):
    other = score(oracle_for(small_windows), small_windows, metrics=["euler"], name="oracle")
    md = results_table({"zero-velocity": zv_results["euler"], "oracle": other["euler"]})
    rows = [ln for ln in md.splitlines() if ln.startswith("| walking |")]
    assert [r.split("|")[2].strip() for r in rows] == ["zero-velocity", "oracle"]
    assert rows[1].endswith("| 0.00 |")
    assert sum("average" in ln for ln in md.splitlines()) == 2


def test_csv_parses_back(zv_results):
    r = zv_results["euler"]
    rows = list(csv.reader(io.StringIO(r.to_csv())))
    assert rows[0] == ["model", "subject", "windows", "metric", "action"] + [
        str(ms) for ms in HORIZONS_MS
    ]
    body = {row[4]: row for row in rows[1:]}
    assert list(body) == ["walking", "posing", "average"]
    for action, row in body.items():
        assert row[:4] == ["zero-velocity", "5", "srnn8", "euler"]
        values = r.average if action == "average" else r.actions[action]
        got = [float(x) for x in row[5:]]
        assert got == pytest.approx([values[ms] for ms in HORIZONS_MS], abs=1e-6)


def test_an_empty_result_has_an_empty_average():
    r = ProtocolResult(5, "srnn8", "euler", HORIZONS_MS, {}, {}, {"walking": "missing"})
    assert r.average == {}
    assert r.to_json()["average"] == {}


# --- the real data: the reference scores of ../data/expected ----------------------------


@pytest.fixture(scope="module")
def s11_zero_velocity(h36m_dataset):
    return score(zero_velocity, load_windows(h36m_dataset, 11))


@pytest.mark.real_data
@pytest.mark.parametrize(
    "metric, filename",
    [("euler", "zero_velocity_S11.json"), ("mpjpe_mm", "zero_velocity_S11_mpjpe.json")],
)
def test_zero_velocity_on_subject_11_matches_the_reference(
    s11_zero_velocity, expected_dir, metric, filename
):
    path = expected_dir / filename
    if not path.exists():
        pytest.skip(f"{path} not found")
    expected = json.loads(path.read_text())
    got = s11_zero_velocity[metric].to_json()
    assert got["subject"] == expected["subject"] == 11
    assert got["windows"] == expected["windows"]
    assert got["horizons_ms"] == expected["horizons_ms"]
    assert got["starts"] == expected["starts"]
    assert set(got["unscored"]) == set(expected["unscored"])
    assert set(got["actions"]) == set(expected["actions"])
    for action, values in expected["actions"].items():
        assert set(got["actions"][action]) == set(values)
        for ms, v in values.items():
            assert math.isclose(got["actions"][action][ms], v, abs_tol=1e-3), (action, ms)
    for ms, v in expected["average"].items():
        assert math.isclose(got["average"][ms], v, abs_tol=1e-3), ms
