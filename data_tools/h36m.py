"""Reader for the Human3.6M exponential-map release: ``S{n}/{action}_{sub}.txt[.gz]``.

One file is one recording: one frame per line at 50 Hz, 99 comma-separated decimals
(see :mod:`data_tools.skeleton` for the columns). Prediction runs at 25 Hz: frame ``k``
is file line ``2k`` (0-based), so a file of N lines gives ``ceil(N / 2)`` frames.

Bad input raises :class:`~data_tools.errors.DataError` naming the file and the line.
Parsed files are cached as ``.npy`` in a cache folder of the user's (never beside the
data, which may be read-only): ``$SCRNN_CACHE``, else ``$XDG_CACHE_HOME/scrnn-kit``,
else ``~/.cache/scrnn-kit``. Set ``SCRNN_CACHE=off`` to disable it. An entry is keyed on
the file's bytes (a BLAKE2b hash): a file rewritten is parsed again, whatever its size
and modification time say.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import os
import re
import warnings
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .cache import cache_dir
from .errors import DataError
from .skeleton import FRAME_DIM

# Martinez et al.'s order; tables are matched by name, never by position.
ACTIONS = (
    "walking", "eating", "smoking", "discussion", "directions", "greeting", "phoning",
    "posing", "purchases", "sitting", "sittingdown", "takingphoto", "waiting",
    "walkingdog", "walkingtogether",
)  # fmt: skip
SUBJECTS = (1, 5, 6, 7, 8, 9, 11)
# the subjects' roles in the paper's protocol (and in Martinez et al.'s before it)
PROTOCOL_ROLES = (("training", (1, 6, 7, 8, 9)), ("validation", (11,)), ("test", (5,)))
SUBS = (1, 2)
CACHE_VERSION = 2  # 2: keyed on the file's bytes


class DuplicateRecordingWarning(UserWarning):
    """Two recordings of different subjects are byte-identical."""


# --- parsing one file ----------------------------------------------------------------


def _gzip_prefix(raw: bytes) -> bytes:
    """As much text as a damaged or truncated gzip stream still yields (every member)."""
    out = []
    while raw:
        d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        try:
            out.append(d.decompress(raw))
        except zlib.error:
            break
        if not d.eof:
            break
        raw = d.unused_data
    return b"".join(out)


def _file_bytes(path: Path) -> bytes:
    """The bytes of the file as stored (compressed, for ``.gz``)."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise DataError(f"{path}: file not found") from None
    except OSError as e:
        raise DataError(f"{path}: cannot read ({e})") from None


def _text_of(path: Path, stored: bytes) -> bytes:
    """The text of a recording from its stored bytes."""
    if path.suffix != ".gz":
        return stored
    try:
        return gzip.decompress(stored)
    except (EOFError, gzip.BadGzipFile, zlib.error) as e:
        # name the first line that could not be recovered, so the user sees how far it got
        n_complete = _gzip_prefix(stored).count(b"\n")
        raise DataError(
            f"{path}, line {n_complete + 1}: damaged or truncated gzip file ({e}); "
            f"{n_complete} complete lines could be read"
        ) from None


def _read_bytes(path: Path) -> bytes:
    return _text_of(path, _file_bytes(path))


def _locate_error(path: Path, text: bytes) -> str:
    """Scan line by line for the first bad line: the slow path, only after a failure."""
    lines = text.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue  # numpy.loadtxt skips blank lines; so must the search for the bad one
        fields = line.rstrip(b"\r").split(b",")
        if len(fields) != FRAME_DIM:
            what = "truncated line" if n == len(lines) and not text.endswith(b"\n") else "line"
            return f"{path}, line {n}: {what} has {len(fields)} values, expected {FRAME_DIM}"
        for c, v in enumerate(fields):
            try:
                x = float(v)
            except ValueError:
                shown = v.decode(errors="replace")[:20]
                return f"{path}, line {n}, value {c + 1}: not a number: {shown!r}"
            if not np.isfinite(x):
                return f"{path}, line {n}, value {c + 1}: {v.decode()} is not finite"
    return f"{path}: could not be parsed"


def parse_recording(path: str | os.PathLike, text: bytes | None = None) -> np.ndarray:
    """Parse one recording file into a float64 array [N, 99] of 50 Hz frames."""
    path = Path(path)
    if text is None:
        text = _read_bytes(path)
    if not text.strip():
        raise DataError(
            f"{path}, line 1: empty file (no frames; expected {FRAME_DIM} comma-separated "
            "values per line)"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            frames = np.loadtxt(io.BytesIO(text), delimiter=",", dtype=np.float64, ndmin=2)
    except ValueError:
        raise DataError(_locate_error(path, text)) from None
    if frames.shape[1] != FRAME_DIM or not np.isfinite(frames).all():
        raise DataError(_locate_error(path, text))
    return frames


# --- the user's cache ----------------------------------------------------------------


def _cache_key(path: Path, stored: bytes) -> str:
    """The key of a file's parsed frames: its bytes. A size and a modification time can
    both be put back after a rewrite; the content cannot."""
    h = hashlib.blake2b(f"{CACHE_VERSION}|{path.suffix}|".encode(), digest_size=20)
    h.update(stored)
    return h.hexdigest()


@dataclass
class Recording:
    """One parsed file: 50 Hz frames [N, 99] and the SHA-1 of its (decompressed) text."""

    path: Path
    frames: np.ndarray
    digest: str


def read_recording(path: str | os.PathLike, use_cache: bool = True) -> Recording:
    """Read one file (``.txt`` or ``.txt.gz``), through the user's cache when possible."""
    path = Path(path)
    folder = cache_dir() if use_cache else None
    stored = _file_bytes(path)
    if folder is not None:
        key = _cache_key(path, stored)
        npy, sha = folder / f"{key}.npy", folder / f"{key}.sha1"
        if npy.exists() and sha.exists():
            try:
                return Recording(path, np.load(npy), sha.read_text().strip())
            except (OSError, ValueError):
                pass  # a damaged cache entry is rebuilt below
    text = _text_of(path, stored)
    frames = parse_recording(path, text)
    rec = Recording(path, frames, hashlib.sha1(text).hexdigest())
    if folder is not None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / f"{key}.{os.getpid()}.tmp.npy"
            np.save(tmp, frames)
            os.replace(tmp, npy)
            sha.write_text(rec.digest)
        except OSError:
            pass  # a read-only or full cache only costs speed
    return rec


def subsample(frames_50hz: np.ndarray, rate: int = 25) -> np.ndarray:
    """50 Hz -> ``rate`` Hz by keeping lines 0, 2, 4, ... (rate 25) or all (rate 50)."""
    if rate == 50:
        return frames_50hz
    if rate == 25:
        return frames_50hz[::2]
    raise DataError(f"rate must be 25 or 50 (Hz), not {rate}")


# --- the dataset ---------------------------------------------------------------------

_FILE_RE = re.compile(r"^(?P<action>[a-z]+)_(?P<sub>\d+)\.txt(\.gz)?$")
_SUBJECT_RE = re.compile(r"S\d+")
_LIKE_SUBJECT_RE = re.compile(r"^[sS]\d+")  # "S5.zip", "s5": meant as a subject, not read


def _entries(folder: Path) -> list[Path]:
    """The entries of a data folder; one that may not be read is an error naming it."""
    try:
        return sorted(folder.iterdir())
    except PermissionError:
        raise DataError(
            f"{folder}: permission denied: this user may not read the folder (see its "
            "owner and mode, e.g. ls -ld)"
        ) from None
    except OSError as e:
        raise DataError(f"{folder}: cannot read the folder ({e.strerror or e})") from None


def _is_file(path: Path) -> bool:
    """``Path.is_file``, where a folder that may not be searched is an error naming it."""
    try:
        return path.is_file()
    except PermissionError:
        raise DataError(
            f"{path.parent}: permission denied: this user may not open the files in it"
        ) from None


@dataclass(frozen=True, order=True)
class RecordingId:
    subject: int
    action: str
    sub: int

    def __str__(self) -> str:
        return f"S{self.subject}/{self.action}_{self.sub}"


class RecordingSet:
    """What every dataset answers from ``subjects``, ``actions()``, ``has`` and ``load``:
    the missing recordings and an iteration over the present ones."""

    def missing(self, subjects: Iterable[int], actions: Iterable[str]) -> list[RecordingId]:
        """The recordings of ``subjects`` x ``actions`` x subs 1, 2 that are absent."""
        return [
            RecordingId(s, a, k)
            for s in subjects
            for a in actions
            for k in SUBS
            if not self.has(s, a, k)
        ]

    def iter_recordings(
        self, subjects: Iterable[int], actions: Iterable[str] | None = None, rate: int = 25
    ) -> Iterator[tuple[RecordingId, np.ndarray]]:
        """Every present recording of ``subjects`` x ``actions`` x subs 1, 2."""
        for s in subjects:
            for a in actions if actions is not None else self.actions(s):
                for k in SUBS:
                    if self.has(s, a, k):
                        yield RecordingId(s, a, k), self.load(s, a, k, rate)


class H36MDataset(RecordingSet):
    """A folder ``ROOT/S{n}/{action}_{sub}.txt[.gz]`` of Human3.6M (or synthetic) recordings.

    >>> ds = H36MDataset("data/h3.6m/dataset")          # doctest: +SKIP
    >>> ds.load(11, "walking", 1).shape                   # 25 Hz frames  # doctest: +SKIP
    (819, 99)

    Missing recordings are not an error until one is loaded: :meth:`has` and
    :meth:`missing` report them.
    """

    def __init__(self, root: str | os.PathLike, *, use_cache: bool = True):
        self.root = Path(root).expanduser()
        try:
            found = self.root.is_dir()
        except PermissionError:
            raise DataError(f"{self.root}: permission denied: this user may not open it") from None
        if not found:
            raise DataError(
                f"data folder not found: {self.root} (expected ROOT/S1/walking_1.txt[.gz] ...; "
                "see the README, 'Getting Human3.6M')"
            )
        self.use_cache = use_cache
        self._digests: dict[RecordingId, str] = {}
        self._warned: set[frozenset] = set()
        if not self.actions():
            raise DataError(self._no_recordings())

    def _no_recordings(self) -> str:
        names = [p.name + ("/" if p.is_dir() else "") for p in _entries(self.root)][:8]
        held = f"it holds {', '.join(names)}" if names else "it is empty"
        return (
            f"{self.root}: no recordings (expected ROOT/S1/walking_1.txt[.gz] ...: folders "
            f"S{{n}} of files {{action}}_{{1|2}}.txt[.gz]; {held})"
        )

    def __repr__(self) -> str:
        return f"H36MDataset({str(self.root)!r}, subjects={self.subjects})"

    @property
    def subjects(self) -> list[int]:
        """Subjects with a folder ``S{n}`` under the root."""
        found = []
        for p in _entries(self.root):
            if _SUBJECT_RE.fullmatch(p.name) and p.is_dir():
                found.append(int(p.name[1:]))
        return sorted(found)

    def actions(self, subject: int | None = None) -> list[str]:
        """Actions with at least one recording (of ``subject``, or of any subject), in
        the order of :data:`ACTIONS` (unknown names after, alphabetically)."""
        subjects = [subject] if subject is not None else self.subjects
        names = set()
        for s in subjects:
            folder = self.root / f"S{s}"
            if folder.is_dir():
                for p in _entries(folder):
                    m = _FILE_RE.match(p.name)
                    if m and int(m["sub"]) in SUBS:
                        names.add(m["action"])
        known = [a for a in ACTIONS if a in names]
        return known + sorted(names - set(ACTIONS))

    def path(self, subject: int, action: str, sub: int) -> Path | None:
        """The file of one recording (``.txt`` preferred over ``.txt.gz``), or None."""
        base = self.root / f"S{subject}" / f"{action}_{sub}.txt"
        for p in (base, base.with_name(base.name + ".gz")):
            if _is_file(p):
                return p
        return None

    def has(self, subject: int, action: str, sub: int) -> bool:
        return self.path(subject, action, sub) is not None

    def read(self, subject: int, action: str, sub: int) -> Recording:
        """Parse one recording at 50 Hz (through the cache), remembering its digest."""
        p = self.path(subject, action, sub)
        rid = RecordingId(subject, action, sub)
        if p is None:
            raise DataError(
                f"{self.root / f'S{subject}' / f'{action}_{sub}.txt[.gz]'}: "
                f"recording {rid} not found"
            )
        rec = read_recording(p, self.use_cache)
        self._note_digest(rid, rec.digest)
        return rec

    def load(self, subject: int, action: str, sub: int, rate: int = 25) -> np.ndarray:
        """Frames of one recording [N, 99] at ``rate`` Hz (25: lines 0, 2, 4, ...)."""
        return subsample(self.read(subject, action, sub).frames, rate)

    def _note_digest(self, rid: RecordingId, digest: str) -> None:
        self._digests[rid] = digest
        twins = [o for o, d in self._digests.items() if d == digest and o.subject != rid.subject]
        for other in twins:
            pair = frozenset((rid, other))
            if pair not in self._warned:
                self._warned.add(pair)
                warnings.warn(
                    f"{self.root}: {other} and {rid} are byte-identical recordings of "
                    "different subjects (a copy of one subject's recording under another's "
                    "name; keep test recordings out of training)",
                    DuplicateRecordingWarning,
                    stacklevel=3,
                )


# --- `scrnn data check` --------------------------------------------------------------


@dataclass
class DataCheck:
    """What a data folder holds: present, missing, unreadable and duplicated recordings,
    and ``layout``: what the reader would skip or choose silently (a file named like a
    subject, a file named like a recording it does not read, a ``.txt`` beside a
    ``.txt.gz`` of other content)."""

    root: Path
    subjects: list[int]
    actions: list[str]
    frames: dict[RecordingId, int] = field(default_factory=dict)  # present: 50 Hz lines
    bad: dict[RecordingId, str] = field(default_factory=dict)  # unreadable: the error
    missing: list[RecordingId] = field(default_factory=list)
    duplicates: list[list[RecordingId]] = field(default_factory=list)
    layout: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.bad and not self.duplicates and not self.layout

    def cell(self, subject: int, action: str) -> str:
        marks = []
        for k in SUBS:
            rid = RecordingId(subject, action, k)
            if rid in self.bad:
                marks.append(f"{k}!")
            elif rid in self.frames:
                dup = any(rid in g for g in self.duplicates)
                marks.append(f"{k}=" if dup else str(k))
            else:
                marks.append("-")
        return " ".join(marks)

    def roles(self) -> list[str]:
        """What the folder holds of the protocol's subjects, role by role; a missing test
        subject (S5, on which the paper's tables are scored) in words of its own."""
        have = set(self.subjects)
        words = []
        for role, subjects in PROTOCOL_ROLES:
            missing = [s for s in subjects if s not in have]
            names = " ".join(f"S{s}" for s in subjects)
            state = "present" if not missing else "missing " + " ".join(f"S{s}" for s in missing)
            words.append(f"{role} {names}: {state}")
        lines = ["protocol subjects: " + "; ".join(words) + "."]
        if not set(dict(PROTOCOL_ROLES)["test"]) <= have:
            lines.append(
                "S5, the paper's test subject, is not here: the paper's tables are scored on "
                "it, so scores on this folder are on another subject (scrnn evaluate --subject "
                "11; scrnn reproduce takes S11 and says so), not the paper's test numbers."
            )
        return lines

    def to_markdown(self) -> str:
        head = "| action | " + " | ".join(f"S{s}" for s in self.subjects) + " |"
        rule = "|---" * (len(self.subjects) + 1) + "|"
        rows = [
            f"| {a} | " + " | ".join(self.cell(s, a) for s in self.subjects) + " |"
            for a in self.actions
        ]
        n_present, n_all = len(self.frames), len(self.subjects) * len(self.actions) * len(SUBS)
        lines = [
            f"Data check of {self.root}",
            "",
            head,
            rule,
            *rows,
            "",
            "1 2: sub-sequences present; -: missing; !: unreadable; =: byte-identical to "
            "a recording of another subject",
            f"{n_present} of {n_all} recordings present "
            f"({sum(self.frames.values())} frames at 50 Hz), {len(self.missing)} missing, "
            f"{len(self.bad)} unreadable, {sum(len(g) for g in self.duplicates)} in "
            f"{len(self.duplicates)} duplicate group(s).",
        ]
        lines += self.roles()
        for rid, msg in sorted(self.bad.items()):
            lines.append(f"unreadable {rid}: {msg}")
        for group in self.duplicates:
            lines.append("byte-identical: " + ", ".join(str(r) for r in group))
        lines += [f"layout: {msg}" for msg in self.layout]
        return "\n".join(lines)


def check_dataset(
    root: str | os.PathLike,
    subjects: Iterable[int] | None = None,
    actions: Iterable[str] | None = None,
    progress: bool = False,
) -> DataCheck:
    """Read every recording once; a bad file is reported, never fatal."""
    ds = H36MDataset(root)
    subjects = sorted(subjects) if subjects is not None else ds.subjects
    if actions is None:
        actions = [a for a in ACTIONS] + [a for a in ds.actions() if a not in ACTIONS]
    actions = list(actions)
    report = DataCheck(ds.root, subjects, actions)
    by_digest: dict[str, list[RecordingId]] = {}
    ids = [RecordingId(s, a, k) for s in subjects for a in actions for k in SUBS]
    if progress:
        from tqdm.auto import tqdm

        ids = tqdm(ids, desc="checking", unit="file")
    for rid in ids:
        path = ds.path(rid.subject, rid.action, rid.sub)
        if path is None:
            report.missing.append(rid)
            continue
        try:
            rec = read_recording(path, use_cache=True)
        except DataError as e:
            report.bad[rid] = str(e)
            continue
        report.frames[rid] = len(rec.frames)
        by_digest.setdefault(rec.digest, []).append(rid)
    report.duplicates = [
        g for g in by_digest.values() if len(g) > 1 and len({r.subject for r in g}) > 1
    ]
    report.layout = layout_problems(ds, subjects)
    return report


def layout_problems(ds: H36MDataset, subjects: Iterable[int]) -> list[str]:
    """What the reader skips or chooses without a word, one sentence each."""
    problems = [
        f"{p.name}: named like a subject but not a folder S{{n}}; the reader skips it"
        for p in _entries(ds.root)
        if _LIKE_SUBJECT_RE.match(p.name) and not (_SUBJECT_RE.fullmatch(p.name) and p.is_dir())
    ]
    for s in subjects:
        folder = ds.root / f"S{s}"
        if not folder.is_dir():
            continue
        for p in _entries(folder):
            m = _FILE_RE.match(p.name)
            if m and int(m["sub"]) in SUBS:
                if p.suffix == ".gz" and _twin_differs(p):
                    problems.append(
                        f"S{s}/{p.name[:-3]} and {p.name} differ; the reader reads the .txt "
                        "and ignores the .txt.gz"
                    )
            elif p.name.lower().endswith((".txt", ".txt.gz")):
                problems.append(
                    f"S{s}/{p.name}: not read (recordings are named {{action}}_1.txt or "
                    "{action}_2.txt, lower case, optionally .gz)"
                )
    return problems


def _twin_differs(gz: Path) -> bool:
    """True when ``X.txt`` sits beside ``X.txt.gz`` and their texts differ (or one of the
    two cannot be read, so they cannot be shown to be the same)."""
    txt = gz.with_name(gz.name[:-3])
    if not txt.is_file():
        return False
    try:
        return _read_bytes(txt) != _read_bytes(gz)
    except DataError:
        return True
