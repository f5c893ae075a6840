"""Checkpoints: written atomically, loaded safely, checked against the config and version.

A checkpoint is a plain dict of tensors, numbers, strings and lists (so that
``torch.load(..., weights_only=True)`` can read it without running any code):

``{"format", "format_version", "library_version", "config" (RunConfig as a dict),
"stats" (normalisation statistics), "model" (state dict), "optimizer", "step", "rng",
"val_error", "best_val_error", "world_size"}``.

Writing goes to a temporary file in the same folder, then ``os.replace`` renames it over
the old one: a run killed at any moment leaves the last good checkpoint intact.

Reading checks every byte before trusting any: ``torch.save`` writes a zip archive with
a CRC-32 of each part (the pickled index, each tensor's storage), and ``torch.load``
does not verify them, so damaged tensor bytes would load as wrong weights. The loader
verifies them first, then that every part the kit writes is there.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Any

import torch

from data_tools.normalization import NormStats

from . import __version__
from .config import RunConfig, with_defaults
from .errors import ConfigError
from .outputs import atomic_output

FORMAT = "scrnn-kit/checkpoint"
# 2: the paper's parameters under their own names (W_zx, ..., B_c); 1 stored them stacked
# by gate. Format 1 checkpoints are upgraded on loading (upgrade_state_v1).
FORMAT_VERSION = 2
LAST, BEST = "last.pt", "best.pt"
# the parts every checkpoint holds (make_checkpoint), and those of its nested dicts
PARTS = ("config", "stats", "model", "optimizer", "step", "rng")
CONFIG_PARTS = ("model", "train")
STATS_PARTS = ("mean", "std", "ignored")
RNG_PARTS = ("numpy", "torch_noise")


def atomic_save(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` to ``path`` through a temporary file and a rename; a full disk or
    a folder that cannot be written is a ``ConfigError`` and keeps the old file."""
    with atomic_output(path) as tmp:
        torch.save(obj, tmp)


def make_checkpoint(
    run_config: RunConfig,
    stats: NormStats,
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer | None,
    step: int,
    rng: dict[str, Any],
    **extra: Any,
) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "library_version": __version__,
        "config": run_config.to_dict(),
        "stats": stats.to_dict(),
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "step": step,
        "rng": rng,
        **extra,
    }


def resolve(path: str | os.PathLike) -> Path:
    """A checkpoint file, or the best (else last) checkpoint of a run folder."""
    path = Path(path)
    if path.is_dir():
        for name in (BEST, LAST):
            if (path / name).is_file():
                return path / name
        raise ConfigError(f"{path}: run folder holds no checkpoint ({BEST} or {LAST})")
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint or run folder")
    return path


def verify_bytes(path: Path) -> None:
    """Refuse a file whose bytes do not match the CRC-32 checksums stored with them."""
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        raise ConfigError(
            f"{path}: not a readable checkpoint (not the zip archive that torch.save writes: {e})"
        ) from None
    try:
        with archive:
            bad = archive.testzip()
    except Exception as e:  # a damaged header: zipfile, zlib and OS errors alike
        raise ConfigError(
            f"{path}: damaged checkpoint ({type(e).__name__}: {e}); {_ADVICE}"
        ) from None
    if bad is not None:
        part = bad.split("/", 1)[-1]  # "<archive>/data/3" -> "data/3"
        raise ConfigError(
            f"{path}: damaged checkpoint: the bytes of its part {part!r} do not match the "
            f"checksum written with them; {_ADVICE}"
        )


_ADVICE = ("the file changed after it was written (a disk fault, a copy cut short); use "
           "another checkpoint of the run or train again")  # fmt: skip


def missing_parts(ckpt: dict) -> list[str]:
    """The parts a checkpoint of the kit holds and this one lacks, as dotted names."""
    missing = [k for k in PARTS if k not in ckpt]
    nested = (("config", CONFIG_PARTS), ("stats", STATS_PARTS))
    for key, parts in nested:
        if isinstance(ckpt.get(key), dict):
            missing += [f"{key}.{p}" for p in parts if p not in ckpt[key]]
        elif key in ckpt:
            missing.append(f"{key} (not a dict)")
    rng = ckpt.get("rng")
    if "rng" in ckpt:
        if not isinstance(rng, list) or len(rng) != ckpt.get("world_size", 1):
            missing.append(f"rng (one state per process, {ckpt.get('world_size', 1)})")
        else:
            for i, state in enumerate(rng):
                have = state if isinstance(state, dict) else {}
                missing += [f"rng[{i}].{p}" for p in RNG_PARTS if p not in have]
    return missing


def load_checkpoint(path: str | os.PathLike, map_location="cpu") -> dict[str, Any]:
    """Read and validate a checkpoint (``weights_only=True``: no code is executed): its
    bytes against their checksums, its format version, every part present."""
    path = resolve(path)
    verify_bytes(path)
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # a damaged file or not a torch file at all
        raise ConfigError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ConfigError(f"{path}: not a scrnn-kit checkpoint")
    if ckpt.get("format_version") == 1:
        ckpt["model"] = upgrade_state_v1(ckpt["model"])
        ckpt["config"] = RunConfig.from_dict(ckpt["config"], where=str(path)).to_dict()
        ckpt["format_version"] = FORMAT_VERSION
    if ckpt.get("format_version") != FORMAT_VERSION:
        raise ConfigError(
            f"{path}: checkpoint format {ckpt.get('format_version')} written by scrnn-kit "
            f"{ckpt.get('library_version')}; this is scrnn-kit {__version__} (format "
            f"{FORMAT_VERSION}); retrain or use the matching version"
        )
    missing = missing_parts(ckpt)
    if missing:
        raise ConfigError(
            f"{path}: the checkpoint lacks its part(s) {', '.join(missing)}; it was not "
            "written whole by scrnn-kit: use another checkpoint of the run or train again"
        )
    ckpt["path"] = str(path)
    return ckpt


def config_differences(a: dict, b: dict, prefix: str = "") -> list[str]:
    """Keys whose values differ between two nested config dicts, as ``key: a -> b``."""
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key, "<absent>"), b.get(key, "<absent>")
        if isinstance(va, dict) and isinstance(vb, dict):
            out += config_differences(va, vb, f"{prefix}{key}.")
        elif va != vb and not (isinstance(va, list | tuple) and list(va) == list(vb or [])):
            out.append(f"{prefix}{key}: {va!r} -> {vb!r}")
    return out


def check_same_config(ckpt: dict, run_config: RunConfig, ignore: tuple[str, ...] = ()) -> None:
    """Refuse to continue a run under a different config (names every differing key)."""
    diffs = [
        d for d in config_differences(with_defaults(ckpt["config"]), run_config.to_dict())
        if not any(d.startswith(i) for i in ignore)
    ]  # fmt: skip
    if diffs:
        raise ConfigError(
            f"{ckpt.get('path', 'checkpoint')}: written with another config; differing "
            "keys:\n  " + "\n  ".join(diffs)
        )


def load_model_state(model: torch.nn.Module, ckpt: dict) -> None:
    """Load weights, turning a shape or key mismatch into a clear message."""
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as e:
        first = str(e).splitlines()[0:3]
        raise ConfigError(
            f"{ckpt.get('path', 'checkpoint')}: weights do not fit the model built from its "
            f"config ({' '.join(first)})"
        ) from None


def _split(t: torch.Tensor, names: tuple[str, ...], dim: int) -> dict[str, torch.Tensor]:
    return dict(zip(names, t.chunk(len(names), dim)))


def upgrade_state_v1(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A format-1 state dict (gates stacked, ``nn.Linear`` weights) in the format-2 layout
    (the paper's names): the same numbers, split and renamed. Keys of models that did not
    change (the recurrent baselines' ``torch.nn`` layers) pass through."""
    out: dict[str, torch.Tensor] = {}
    renamed = {
        "readout.weight": "readout.W_p", "readout.bias": "readout.b_p",
        "readout_out.weight": "readout_out.W_p", "readout_out.bias": "readout_out.b_p",
        "gate.W_fh.weight": "gate.W_fh", "gate.W_fh.bias": "gate.b_h",
        "gate.W_fm.weight": "gate.W_fm", "gate.W_fm.bias": "gate.b_m",
        "skeleton_attention.U_eh.weight": "skeleton_attention.U_eh",
        "skeleton_attention.U_ef.weight": "skeleton_attention.U_ef",
        "joint_attention.U_cb.weight": "joint_attention.U_cb",
        "joint_attention.U_cm.weight": "joint_attention.U_cm",
    }  # fmt: skip
    is_scrnn = any(k.startswith("spatial_gru.") for k in state)
    for key, value in state.items():
        prefix, _, rest = key.partition(".")
        if prefix in ("cell", "encoder_cell") and rest in ("W_x.weight", "W_x.bias"):
            names = ("W_zx", "W_rx", "W_cx") if rest == "W_x.weight" else ("b_z", "b_r", "b_c")
            out.update({f"{prefix}.{n}": v for n, v in _split(value, names, 0).items()})
        elif prefix in ("cell", "encoder_cell") and rest == "W_h.weight":
            out.update({f"{prefix}.{n}": v for n, v in _split(value, ("W_zh", "W_rh"), 0).items()})
        elif prefix in ("cell", "encoder_cell") and rest == "W_ch.weight":
            out[f"{prefix}.W_ch"] = value
        elif prefix in ("cell", "encoder_cell") and rest == "W_a.weight":
            H = state[f"{prefix}.W_ch.weight"].shape[0]
            names = ("W_za", "W_ra", "W_ca")[: value.shape[0] // H]
            out.update({f"{prefix}.{n}": v for n, v in _split(value, names, 0).items()})
        elif prefix == "spatial_gru":
            out.update(_upgrade_spatial(rest, value, state))
        elif key in renamed and (is_scrnn or not key.startswith("readout")):
            out[renamed[key]] = value
        else:
            out[key] = value
    return {k: v.contiguous() for k, v in out.items()}


def _upgrade_spatial(rest: str, value: torch.Tensor, state: dict) -> dict[str, torch.Tensor]:
    """One format-1 spatial GRU tensor ([(K,) gates, ...]) as the cells' parameters."""
    names = {
        "W_m.weight": ("W_zm", "W_rm", "W_cm"), "W_q.weight": ("W_zq", "W_rq"),
        "W_cq.weight": ("W_cq",), "W_o.weight": ("W_zo", "W_ro", "W_co"),
        "B": ("B_z", "B_r", "B_c"),
    }[rest]  # fmt: skip
    # per-joint weights carry a leading K: the bias [K, 3 gates, 3, T+1 | 1] has 4 dims
    per_joint = state["spatial_gru.B"].dim() == 4
    gates = value.shape[1 if per_joint else 0]
    names = names[:gates]
    if not per_joint:
        return {f"spatial_gru.cell.{n}": value[g] for g, n in enumerate(names)}
    return {
        f"spatial_gru.cells.{k}.{n}": value[k, g]
        for k in range(value.shape[0]) for g, n in enumerate(names)
    }  # fmt: skip
