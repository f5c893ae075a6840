"""The Human3.6M reader on small files written here: values, 25 Hz subsampling, error
messages (file and 1-based line), missing and duplicated recordings, the data check and
the parse cache."""

from __future__ import annotations

import gzip
import math
import os
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

from data_tools import h36m
from data_tools.errors import DataError
from data_tools.h36m import (
    ACTIONS,
    DuplicateRecordingWarning,
    H36MDataset,
    RecordingId,
    cache_dir,
    check_dataset,
    parse_recording,
    read_recording,
    subsample,
)
from data_tools.skeleton import ALWAYS_ZERO_DIMS

SUFFIXES = [".txt", ".txt.gz"]


def format_frames(frames: np.ndarray) -> bytes:
    """Frames [N, C] as the release writes them: 7 decimals, commas, one line each."""
    return b"".join((",".join(f"{v:.7f}" for v in row) + "\n").encode() for row in frames)


def write_recording(path: Path, frames: np.ndarray | bytes) -> Path:
    """Write frames (or raw text) to ``path``; gzip-compressed when it ends in ``.gz``."""
    text = frames if isinstance(frames, bytes) else format_frames(frames)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gzip.compress(text, mtime=0) if path.suffix == ".gz" else text)
    return path


def make_frames(rng: np.random.Generator, n: int) -> np.ndarray:
    """n frames [n, 99]; column 0 holds the line index so that subsampling is visible."""
    frames = rng.normal(scale=0.5, size=(n, 99))
    frames[:, 0] = np.arange(n)
    return frames


def as_written(frames: np.ndarray) -> np.ndarray:
    """What a reader must return for ``frames`` written with 7 decimals."""
    return np.array([[float(f"{v:.7f}") for v in row] for row in frames])


def good_lines(rng, n: int) -> list[bytes]:
    return format_frames(make_frames(rng, n)).splitlines(keepends=True)


def names_file_and_line(msg: str, path: Path, line: int) -> bool:
    """The message starts with ``PATH, line N:`` (or ``PATH, line N, value C:``)."""
    return re.match(rf"{re.escape(str(path))}, line {line}[:,] ", msg) is not None


def cached_files(folder: Path, pattern: str = "*.npy") -> list[Path]:
    return sorted(folder.glob(pattern)) if folder.exists() else []


# --- one file --------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_round_trip_of_values(tmp_path, rng, suffix):
    frames = make_frames(rng, 9)
    path = write_recording(tmp_path / f"walking_1{suffix}", frames)
    parsed = parse_recording(path)
    assert parsed.dtype == np.float64 and parsed.shape == (9, 99)
    np.testing.assert_array_equal(parsed, as_written(frames))
    rec = read_recording(path)
    np.testing.assert_array_equal(rec.frames, as_written(frames))
    assert rec.path == path


def test_digest_is_of_the_decompressed_text(tmp_path, rng):
    frames = make_frames(rng, 4)
    a = read_recording(write_recording(tmp_path / "a.txt", frames))
    b = read_recording(write_recording(tmp_path / "b.txt.gz", frames))
    assert a.digest == b.digest
    c = read_recording(write_recording(tmp_path / "c.txt", frames + 1.0))
    assert c.digest != a.digest


def test_windows_line_endings_and_a_final_line_without_newline(tmp_path, rng):
    frames = make_frames(rng, 3)
    text = format_frames(frames).replace(b"\n", b"\r\n").rstrip(b"\r\n")
    path = write_recording(tmp_path / "walking_1.txt", text)
    np.testing.assert_array_equal(parse_recording(path), as_written(frames))


@pytest.mark.parametrize("n", [1, 6, 7, 10])
def test_25hz_takes_even_lines_and_ceil_half_of_them(tmp_path, rng, n):
    write_recording(tmp_path / "S1" / "walking_1.txt.gz", make_frames(rng, n))
    ds = H36MDataset(tmp_path)
    frames25 = ds.load(1, "walking", 1)
    assert len(frames25) == math.ceil(n / 2)
    assert frames25[:, 0].tolist() == list(range(0, n, 2))
    frames50 = ds.load(1, "walking", 1, rate=50)
    assert frames50[:, 0].tolist() == list(range(n))
    np.testing.assert_array_equal(frames25, frames50[::2])


def test_subsample_rejects_other_rates():
    frames = np.zeros((4, 99))
    assert subsample(frames, 50) is frames
    with pytest.raises(DataError, match="30"):
        subsample(frames, 30)


# --- error messages: the file and the 1-based line ---------------------------------------


def bad_text(rng, case: str) -> tuple[bytes, int, str]:
    """(file text, the 1-based line that must be named, a word the message must hold)."""
    lines = good_lines(rng, 6)
    if case == "too few values":
        lines[2] = lines[2].rsplit(b",", 1)[0] + b"\n"
        return b"".join(lines), 3, "98 values, expected 99"
    if case == "too many values":
        lines[4] = lines[4].rstrip(b"\n") + b",0.5\n"
        return b"".join(lines), 5, "100 values, expected 99"
    if case == "98 values on every line":
        return b"".join(ln.rsplit(b",", 1)[0] + b"\n" for ln in lines), 1, "98 values"
    if case == "not a number":
        fields = lines[1].split(b",")
        fields[4] = b"abc"
        lines[1] = b",".join(fields)
        return b"".join(lines), 2, "value 5: not a number: 'abc'"
    if case == "empty value":
        fields = lines[3].split(b",")
        fields[10] = b""
        lines[3] = b",".join(fields)
        return b"".join(lines), 4, "value 11: not a number"
    if case in ("nan", "inf", "-inf"):
        fields = lines[3].split(b",")
        fields[7] = case.encode()
        lines[3] = b",".join(fields)
        return b"".join(lines), 4, f"value 8: {case} is not finite"
    if case == "empty file":
        return b"", 1, "empty file"
    if case == "only blank lines":
        return b"\n\n  \n", 1, "empty file"
    if case == "truncated last line":
        lines[-1] = lines[-1][: len(lines[-1]) // 2].rsplit(b",", 1)[0]
        return b"".join(lines), 6, "truncated line"
    if case == "blank line before the bad one":
        lines[1] = b"\n"
        fields = lines[4].split(b",")
        fields[0] = b"x"
        lines[4] = b",".join(fields)
        return b"".join(lines), 5, "not a number: 'x'"
    raise AssertionError(case)


ERROR_CASES = [
    "too few values",
    "too many values",
    "98 values on every line",
    "not a number",
    "empty value",
    "nan",
    "inf",
    "-inf",
    "empty file",
    "only blank lines",
    "truncated last line",
    "blank line before the bad one",
]


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("case", ERROR_CASES)
def test_bad_files_name_the_file_and_the_line(tmp_path, rng, suffix, case):
    text, line, what = bad_text(rng, case)
    path = write_recording(tmp_path / "S1" / f"walking_1{suffix}", text)
    with pytest.raises(DataError) as info:
        read_recording(path)
    msg = str(info.value)
    assert names_file_and_line(msg, path, line), msg
    assert what in msg
    # the same through the dataset
    with pytest.raises(DataError) as info:
        H36MDataset(tmp_path).load(1, "walking", 1)
    assert str(info.value) == msg


def test_truncated_gzip_names_the_file_and_the_first_line_lost(tmp_path, rng):
    text = format_frames(make_frames(rng, 200))
    raw = gzip.compress(text, mtime=0)
    # only the 8-byte trailer missing: every line is readable, the damage is after line 200
    path = tmp_path / "walking_1.txt.gz"
    path.write_bytes(raw[:-8])
    with pytest.raises(DataError) as info:
        read_recording(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}, line 201:"), msg
    assert "truncated" in msg and "200 complete lines" in msg
    # cut in the middle: the named line lies inside the file and the count agrees with it
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DataError) as info:
        read_recording(path)
    m = re.match(
        rf"{re.escape(str(path))}, line (\d+): .*truncated.*; (\d+) complete lines", str(info.value)
    )
    assert m, str(info.value)
    line, complete = int(m[1]), int(m[2])
    assert 1 < line < 200 and complete == line - 1
    # a header alone: nothing is readable, line 1
    path.write_bytes(raw[:5])
    with pytest.raises(DataError, match=re.escape(f"{path}, line 1:")):
        read_recording(path)


def test_a_gz_name_on_plain_text_is_reported(tmp_path, rng):
    path = write_recording(tmp_path / "plain.txt", make_frames(rng, 3))
    fake = path.rename(tmp_path / "walking_1.txt.gz")
    with pytest.raises(DataError, match=re.escape(f"{fake}, line 1:")):
        read_recording(fake)


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "walking_1.txt"
    with pytest.raises(DataError, match=re.escape(str(path))):
        read_recording(path)


# --- the dataset folder -----------------------------------------------------------------


def test_missing_folder_names_the_path(tmp_path):
    root = tmp_path / "no" / "such" / "dataset"
    with pytest.raises(DataError, match=re.escape(str(root))):
        H36MDataset(root)
    afile = write_recording(tmp_path / "file.txt", b"1\n")
    with pytest.raises(DataError, match=re.escape(str(afile))):
        H36MDataset(afile)


def test_missing_recordings_are_reported_and_not_fatal(tmp_path, rng):
    write_recording(tmp_path / "S1" / "walking_1.txt", make_frames(rng, 4))
    write_recording(tmp_path / "S6" / "walking_2.txt.gz", make_frames(rng, 6))
    ds = H36MDataset(tmp_path)
    assert ds.subjects == [1, 6]
    assert ds.missing([1, 6], ["walking", "eating"]) == [
        RecordingId(1, "walking", 2),
        RecordingId(1, "eating", 1),
        RecordingId(1, "eating", 2),
        RecordingId(6, "walking", 1),
        RecordingId(6, "eating", 1),
        RecordingId(6, "eating", 2),
    ]
    assert ds.has(1, "walking", 1) and not ds.has(1, "walking", 2)
    with pytest.raises(DataError) as info:
        ds.load(1, "walking", 2)
    assert str(tmp_path / "S1" / "walking_2.txt") in str(info.value)
    assert "S1/walking_2" in str(info.value)
    # the others still load
    assert ds.load(1, "walking", 1).shape == (2, 99)
    assert ds.load(6, "walking", 2).shape == (3, 99)
    got = [(rid, f.shape) for rid, f in ds.iter_recordings([1, 6], ["walking", "eating"])]
    assert got == [(RecordingId(1, "walking", 1), (2, 99)), (RecordingId(6, "walking", 2), (3, 99))]


def test_actions_in_protocol_order_then_unknown_alphabetically(tmp_path, rng):
    for name in ("zumba_1", "walkingdog_1", "eating_2", "aerobics_1", "walking_1"):
        write_recording(tmp_path / "S1" / f"{name}.txt", make_frames(rng, 2))
    (tmp_path / "S1" / "notes.md").write_text("not a recording")
    (tmp_path / "extra").mkdir()
    ds = H36MDataset(tmp_path)
    assert ds.subjects == [1]
    assert ds.actions() == ["walking", "eating", "walkingdog", "aerobics", "zumba"]
    assert ds.actions(1) == ds.actions()
    assert ds.actions(5) == []


def test_txt_is_preferred_over_txt_gz(tmp_path, rng):
    plain, packed = make_frames(rng, 4), make_frames(rng, 4) + 10.0
    write_recording(tmp_path / "S1" / "walking_1.txt", plain)
    write_recording(tmp_path / "S1" / "walking_1.txt.gz", packed)
    ds = H36MDataset(tmp_path)
    assert ds.path(1, "walking", 1) == tmp_path / "S1" / "walking_1.txt"
    np.testing.assert_array_equal(ds.load(1, "walking", 1, rate=50), as_written(plain))


def test_identical_recordings_of_two_subjects_warn_once(tmp_path, rng):
    frames = make_frames(rng, 5)
    write_recording(tmp_path / "S1" / "posing_1.txt", frames)
    write_recording(tmp_path / "S6" / "posing_1.txt.gz", frames)  # same text, compressed
    write_recording(tmp_path / "S1" / "posing_2.txt", make_frames(rng, 5))
    ds = H36MDataset(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds.load(1, "posing", 1)
        ds.load(1, "posing", 2)
    with pytest.warns(DuplicateRecordingWarning) as record:
        ds.load(6, "posing", 1)
    assert len(record) == 1
    msg = str(record[0].message)
    assert "S1/posing_1" in msg and "S6/posing_1" in msg
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the same pair is not reported twice
        ds.load(6, "posing", 1)
        ds.load(1, "posing", 1)


def test_identical_recordings_of_one_subject_are_not_duplicates(tmp_path, rng):
    frames = make_frames(rng, 5)
    write_recording(tmp_path / "S1" / "posing_1.txt", frames)
    write_recording(tmp_path / "S1" / "posing_2.txt", frames)
    ds = H36MDataset(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds.load(1, "posing", 1)
        ds.load(1, "posing", 2)
    assert check_dataset(tmp_path).duplicates == []


def test_check_dataset_lists_duplicates_bad_and_missing(tmp_path, rng):
    twin = make_frames(rng, 5)
    write_recording(tmp_path / "S1" / "posing_1.txt", twin)
    write_recording(tmp_path / "S6" / "posing_1.txt.gz", twin)
    write_recording(tmp_path / "S1" / "posing_2.txt", make_frames(rng, 7))
    write_recording(tmp_path / "S6" / "posing_2.txt", make_frames(rng, 8))
    text, line, _ = bad_text(rng, "nan")
    bad = write_recording(tmp_path / "S6" / "walking_1.txt.gz", text)
    write_recording(tmp_path / "S6" / "walking_2.txt", make_frames(rng, 3))

    report = check_dataset(tmp_path)
    assert report.subjects == [1, 6]
    assert report.actions == list(ACTIONS)
    assert report.duplicates == [[RecordingId(1, "posing", 1), RecordingId(6, "posing", 1)]]
    assert list(report.bad) == [RecordingId(6, "walking", 1)]
    assert names_file_and_line(report.bad[RecordingId(6, "walking", 1)], bad, line)
    assert report.frames == {
        RecordingId(1, "posing", 1): 5,
        RecordingId(1, "posing", 2): 7,
        RecordingId(6, "posing", 1): 5,
        RecordingId(6, "posing", 2): 8,
        RecordingId(6, "walking", 2): 3,
    }
    assert len(report.missing) == 2 * 15 * 2 - 6
    assert RecordingId(1, "walking", 1) in report.missing
    assert not report.ok
    md = report.to_markdown()
    assert "| posing | 1= 2 | 1= 2 |" in md
    assert "| walking | - - | 1! 2 |" in md
    assert f"unreadable S6/walking_1: {report.bad[RecordingId(6, 'walking', 1)]}" in md
    assert "byte-identical: S1/posing_1, S6/posing_1" in md
    assert "5 of 60 recordings present (28 frames at 50 Hz), 54 missing, 1 unreadable" in md
    assert ("protocol subjects: training S1 S6 S7 S8 S9: missing S7 S8 S9; validation S11: "
            "missing S11; test S5: missing S5.") in md  # fmt: skip
    assert "S5, the paper's test subject, is not here: the paper's tables are scored on it" in md
    # restricted to one subject there is nothing to pair with
    only1 = check_dataset(tmp_path, subjects=[1], actions=["posing"])
    assert only1.ok and only1.duplicates == [] and only1.missing == []


def test_check_dataset_of_a_clean_folder_is_ok(tmp_path, rng):
    write_recording(tmp_path / "S1" / "walking_1.txt", make_frames(rng, 3))
    report = check_dataset(tmp_path, actions=["walking"])
    assert report.ok
    assert report.missing == [RecordingId(1, "walking", 2)]
    for s in (5, 6, 7, 8, 9, 11):
        write_recording(tmp_path / f"S{s}" / "walking_1.txt", make_frames(rng, 3))
    md = check_dataset(tmp_path, actions=["walking"]).to_markdown()
    assert ("protocol subjects: training S1 S6 S7 S8 S9: present; validation S11: present; "
            "test S5: present.") in md  # fmt: skip
    assert "S5, the paper's test subject, is not here" not in md


# --- unreadable folders and the folder's layout ------------------------------------------


@pytest.mark.parametrize("which", ["root", "subject"])
def test_a_folder_that_may_not_be_read_is_an_error_naming_it(tmp_path, rng, deny_access,
                                                             which):  # fmt: skip
    write_recording(tmp_path / "S1" / "walking_1.txt", make_frames(rng, 3))
    write_recording(tmp_path / "S6" / "walking_1.txt", make_frames(rng, 3))
    folder = tmp_path if which == "root" else tmp_path / "S6"
    deny_access(folder)
    for action in (lambda: H36MDataset(tmp_path), lambda: check_dataset(tmp_path)):
        with pytest.raises(DataError) as err:
            action()
        assert str(err.value).startswith(f"{folder}: permission denied: this user may not")


def test_a_folder_without_recordings_is_an_error_saying_what_it_holds(tmp_path):
    with pytest.raises(DataError) as err:
        H36MDataset(tmp_path)
    assert str(err.value).startswith(f"{tmp_path}: no recordings (expected ROOT/S1/")
    assert str(err.value).endswith("it is empty)")
    (tmp_path / "S1").mkdir()
    (tmp_path / "S1" / "Walking 1.txt").write_text("1,2,3\n")
    (tmp_path / "readme.md").write_text("x")
    for action in (lambda: H36MDataset(tmp_path), lambda: check_dataset(tmp_path)):
        with pytest.raises(DataError, match=re.escape("it holds S1/, readme.md)")):
            action()


def test_data_check_reports_what_the_reader_skips_or_chooses_silently(tmp_path, rng):
    frames = make_frames(rng, 4)
    write_recording(tmp_path / "S1" / "walking_1.txt", frames)
    write_recording(tmp_path / "S1" / "walking_1.txt.gz", frames + 1.0)  # another recording
    write_recording(tmp_path / "S1" / "walking_2.txt", frames)
    write_recording(tmp_path / "S1" / "walking_2.txt.gz", frames)  # the same text: fine
    write_recording(tmp_path / "S1" / "walking_3.txt", frames)  # sub 3 is no recording
    write_recording(tmp_path / "S1" / "Eating_1.txt", frames)  # upper case is not read
    (tmp_path / "S1" / "notes.md").write_text("mine")  # not named like a recording: quiet
    (tmp_path / "S5").write_text("a file where a folder should be")
    write_recording(tmp_path / "s6" / "walking_1.txt", frames)  # lower-case s
    (tmp_path / "S7.zip").write_bytes(b"PK")
    report = check_dataset(tmp_path, actions=["walking"])
    assert report.layout == [
        "S5: named like a subject but not a folder S{n}; the reader skips it",
        "S7.zip: named like a subject but not a folder S{n}; the reader skips it",
        "s6: named like a subject but not a folder S{n}; the reader skips it",
        "S1/Eating_1.txt: not read (recordings are named {action}_1.txt or {action}_2.txt, "
        "lower case, optionally .gz)",
        "S1/walking_1.txt and walking_1.txt.gz differ; the reader reads the .txt and ignores "
        "the .txt.gz",
        "S1/walking_3.txt: not read (recordings are named {action}_1.txt or "
        "{action}_2.txt, lower case, optionally .gz)",
    ]
    assert not report.ok and not report.bad and not report.duplicates
    md = report.to_markdown()
    assert all(f"layout: {line}" in md for line in report.layout)
    assert report.frames == {RecordingId(1, "walking", 1): 4, RecordingId(1, "walking", 2): 4}


# --- the parse cache --------------------------------------------------------------------


def test_cache_folder_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("SCRNN_CACHE", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    for off in ("off", "OFF", "0", "none", ""):
        monkeypatch.setenv("SCRNN_CACHE", off)
        assert cache_dir() is None
    monkeypatch.delenv("SCRNN_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "scrnn-kit"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == Path.home() / ".cache" / "scrnn-kit"


def test_the_session_cache_is_not_the_users(isolated_cache):
    assert cache_dir() == isolated_cache
    assert Path.home() / ".cache" not in isolated_cache.parents


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_second_read_comes_from_the_cache(monkeypatch, tmp_path, rng, suffix):
    folder = tmp_path / "cache"
    monkeypatch.setenv("SCRNN_CACHE", str(folder))
    frames = make_frames(rng, 6)
    path = write_recording(tmp_path / "data" / f"walking_1{suffix}", frames)
    first = read_recording(path)
    assert len(cached_files(folder)) == 1 and len(cached_files(folder, "*.sha1")) == 1
    np.testing.assert_array_equal(np.load(cached_files(folder)[0]), first.frames)

    def no_parsing(*args, **kwargs):
        raise AssertionError("parsed again although cached")

    monkeypatch.setattr(h36m, "parse_recording", no_parsing)
    second = read_recording(path)
    np.testing.assert_array_equal(second.frames, first.frames)
    assert second.digest == first.digest


def test_a_changed_file_is_parsed_again(monkeypatch, tmp_path, rng):
    folder = tmp_path / "cache"
    monkeypatch.setenv("SCRNN_CACHE", str(folder))
    path = write_recording(tmp_path / "walking_1.txt", make_frames(rng, 6))
    read_recording(path)
    # new size
    longer = make_frames(rng, 8)
    write_recording(path, longer)
    np.testing.assert_array_equal(read_recording(path).frames, as_written(longer))
    # same size, new mtime
    text = format_frames(longer).replace(b"1", b"2")  # other digits, the same length
    before = path.stat()
    write_recording(path, text)
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns + 10**9))
    assert path.stat().st_size == before.st_size
    np.testing.assert_array_equal(read_recording(path).frames, parse_recording(path))
    assert not np.array_equal(read_recording(path).frames, as_written(longer))
    assert len(cached_files(folder)) == 3


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_a_file_rewritten_with_its_size_and_time_put_back_is_parsed_again(
    monkeypatch, tmp_path, rng, suffix
):
    """The cache is keyed on a file's bytes: a rewrite that keeps the size and puts the
    modification time back (a copy with ``cp -p``, a restore) still gives the new frames."""
    monkeypatch.setenv("SCRNN_CACHE", str(tmp_path / "cache"))
    frames = make_frames(rng, 6)
    path = write_recording(tmp_path / "S5" / f"walking_1{suffix}", frames)
    before = path.stat()
    np.testing.assert_array_equal(H36MDataset(tmp_path).load(5, "walking", 1, rate=50),
                                  as_written(frames))  # fmt: skip
    write_recording(path, format_frames(frames).replace(b"1", b"2"))  # the same length
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    assert path.stat().st_mtime_ns == before.st_mtime_ns
    if suffix == ".txt":  # (compressed, the other digits may take other room)
        assert path.stat().st_size == before.st_size
    rewritten = H36MDataset(tmp_path).load(5, "walking", 1, rate=50)
    np.testing.assert_array_equal(rewritten, parse_recording(path))
    assert not np.array_equal(rewritten, as_written(frames))


def test_a_damaged_cache_entry_is_rebuilt(monkeypatch, tmp_path, rng):
    folder = tmp_path / "cache"
    monkeypatch.setenv("SCRNN_CACHE", str(folder))
    frames = make_frames(rng, 4)
    path = write_recording(tmp_path / "walking_1.txt", frames)
    read_recording(path)
    (npy,) = cached_files(folder)
    npy.write_bytes(b"not an npy file")
    np.testing.assert_array_equal(read_recording(path).frames, as_written(frames))
    np.testing.assert_array_equal(np.load(npy), as_written(frames))


@pytest.mark.parametrize("how", ["env", "dataset"])
def test_cache_can_be_turned_off(monkeypatch, tmp_path, rng, how, isolated_cache):
    before = set(isolated_cache.iterdir())
    if how == "env":
        monkeypatch.setenv("SCRNN_CACHE", "off")
    frames = make_frames(rng, 4)
    write_recording(tmp_path / "S1" / "walking_1.txt", frames)
    ds = H36MDataset(tmp_path, use_cache=how == "env")
    np.testing.assert_array_equal(ds.load(1, "walking", 1, rate=50), as_written(frames))
    assert set(isolated_cache.iterdir()) == before
    assert not any(p.suffix == ".npy" for p in tmp_path.rglob("*"))


# --- the real data ----------------------------------------------------------------------


@pytest.mark.real_data
def test_real_subject_11_files_parse_and_hold_zeros_where_the_readme_says(h36m_dataset):
    ds = h36m_dataset
    assert 11 in ds.subjects
    n = 0
    for _, frames in ds.iter_recordings([11], rate=50):
        assert frames.shape[1] == 99 and np.isfinite(frames).all()
        assert np.all(frames[:, list(ALWAYS_ZERO_DIMS)] == 0.0)
        # the first increments are zero: exactly for the translation, to the last printed
        # digit (1e-7) or two for the root rotation
        assert np.all(frames[0, :3] == 0.0)
        assert np.all(np.abs(frames[0, 3:6]) <= 2.5e-7)
        n += 1
    assert n > 0
