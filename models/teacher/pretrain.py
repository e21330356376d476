"""Pretraining TSPulse on a corpus of nominal series, and the weights faultbed ships.

The corpus itself (simulated nominal missions) is built by the caller
(:mod:`faultbed.detector.pipeline.corpus`); this module sees numpy arrays only.

A pretrained weights directory holds ``config.json`` and ``model.safetensors`` (a
Hugging Face TSPulse directory, loaded with ``local_files_only=True``) and
``manifest.json``: the model config, channels, corpus, training run, final losses,
the command that reproduces it, and the sha256 of both files. :func:`verify_pretrained`
checks those hashes before anything is loaded, so an altered or truncated file is
refused with one error instead of scoring with weights nobody trained.

The weights faultbed ships live in :data:`BUILTIN` (package data); a TSPulse Teacher
uses them with ``weights="builtin"``.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.models.preprocess import ChannelScaler
from faultbed.models.teacher.artifact import read_versioned_json

#: The pretrained TSPulse shipped with faultbed.
BUILTIN = Path(__file__).resolve().parent / "pretrained" / "tspulse-faultbed"
MANIFEST = "manifest.json"
FORMAT = "faultbed-pretrained-tspulse"
VERSION = 1
HASHED = ("model.safetensors", "config.json")


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def resolve_weights(weights: str | Path) -> Path:
    """``"builtin"`` names :data:`BUILTIN`; anything else is a directory path."""
    return BUILTIN if str(weights) == "builtin" else Path(weights)


def verify_pretrained(directory: Path) -> dict[str, Any]:
    """Read ``manifest.json`` and check the sha256 of every file it lists.

    Returns
    -------
    dict
        The manifest.

    Raises
    ------
    OSError
        The directory, manifest or a hashed file is missing.
    ValueError
        The manifest is invalid, or a file's sha256 differs from the manifest's.
    """
    directory = Path(directory)
    path = directory / MANIFEST
    if not path.is_file():
        raise OSError(f"{directory}: no {MANIFEST} (not a faultbed pretrained TSPulse)")
    doc = read_versioned_json(path, FORMAT, VERSION)
    sha = doc.get("sha256")
    if not isinstance(sha, dict) or set(sha) != set(HASHED):
        raise ValueError(f"{path}: field 'sha256' must give the hash of {', '.join(HASHED)}")
    channels = doc.get("channels")
    if not isinstance(channels, list) or not all(isinstance(c, str) for c in channels):
        raise ValueError(f"{path}: field 'channels' must be a list of channel names")
    for name in HASHED:
        f = directory / name
        if not f.is_file():
            raise OSError(f"{directory}: no {name}, which {MANIFEST} lists")
        got = sha256_file(f)
        if got != sha[name]:
            raise ValueError(
                f"{f}: sha256 {got[:16]}... does not match {MANIFEST} ({str(sha[name])[:16]}...); "
                "the file was altered or is not the one pretrained, refusing to load it"
            )
    return doc


def pretrain_tspulse(
    train: Sequence[np.ndarray],
    val: Sequence[np.ndarray],
    channels: Sequence[str],
    *,
    seed: int,
    mode: str = "mix_channel",
    revin: bool = False,
    context_length: int = 256,
    patch_length: int = 16,
    d_model: int = 16,
    num_layers: int = 4,
    decoder_num_layers: int = 2,
    model_config: dict[str, Any] | None = None,
    max_steps: int | None = None,
    max_time_s: float = 540.0,
    patience: int = 8,
    eval_every: int = 20,
    batch_windows: int = 8,
    val_windows: int = 64,
    lr: float = 2e-3,
    device: str = "cpu",
    threads: int | None = 1,
    progress: bool = False,
) -> tuple[Any, dict[str, Any]]:
    """Pretrain a TSPulse model on nominal (T, C) series with masked reconstruction.

    Same objective and masks as a from-scratch Teacher fit
    (:meth:`faultbed.models.teacher.tspulse.TSPulseTeacher.fit`), but on a corpus with a
    held-out part ``val`` (whole missions) for early stopping: training stops when the
    validation loss has not improved for ``patience`` evaluations (every
    ``eval_every`` steps), at ``max_steps``, or at ``max_time_s``; the best state on
    ``val`` is kept. Inputs are standardised per channel over ``train``.

    Parameters
    ----------
    train, val : sequences of (T, C) arrays
        Corpus parts (training, validation), columns in ``channels`` order.
    channels : sequence of str
        Channel names.
    seed : int
        Seeds the weights, dropout, windows and masks: with ``max_steps`` reached
        before ``max_time_s``, the same seed gives the same weights on one machine.
    mode : {"mix_channel", "common_channel"}
        ``mix_channel`` mixes channels in the encoder and decoder (the weights then
        serve exactly these channels); ``common_channel`` treats each alone.
    batch_windows, val_windows : int
        Windows per training batch and in the fixed validation batch (a window holds
        every channel; in ``common_channel`` mode, one channel sequence counts as one).

    Returns
    -------
    (TSPulseTeacher, dict)
        A Teacher holding the model (unfitted: no calibration) and the run summary.
    """
    import torch
    from faultbed.models.teacher.artifact import check_series
    from faultbed.models.teacher.tspulse import TSPulseTeacher

    if not (isinstance(max_time_s, int | float) and math.isfinite(max_time_s) and max_time_s > 0):
        raise ValueError(f"pretrain: max_time_s must be a positive number, got {max_time_s!r}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"pretrain: max_steps must be at least 1, got {max_steps}")
    if not train or not val:
        raise ValueError("pretrain: need training and validation series (both non-empty)")
    n_ch = len(channels)
    unit = n_ch if mode == "mix_channel" else 1
    t = TSPulseTeacher(
        channels,
        mode=mode,
        revin=revin,
        context_length=context_length,
        patch_length=patch_length,
        d_model=d_model,
        num_layers=num_layers,
        decoder_num_layers=decoder_num_layers,
        model_config=model_config,
        max_steps=max_steps,
        batch_size=batch_windows * unit,
        lr=lr,
        eval_every=eval_every,
        patience=patience,
        device=device,
        threads=threads,
    )
    length = t.context_length
    train = [
        check_series(x, n_ch, length, f"corpus training series {i}") for i, x in enumerate(train)
    ]
    val = [
        check_series(x, n_ch, length, f"corpus validation series {i}") for i, x in enumerate(val)
    ]
    t0 = time.perf_counter()
    t.scaler = ChannelScaler().fit(train)
    train_z = [t.scaler.transform(x).astype(np.float32) for x in train]
    val_z = [t.scaler.transform(x).astype(np.float32) for x in val]
    with t._torch_env(training=True), torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        t.model = t._build_model()
        dev = t._device()
        t.model.to(dev)
        if dev.type == "cuda":
            torch.cuda.manual_seed_all(seed)
        summary = t._train(
            train_z,
            val_z,
            seed,
            float(max_time_s),
            t0,
            progress,
            calibrate=False,
            val_size=val_windows,
            desc="TSPulse pretrain",
        )
        t.model.eval()
        t.model.to("cpu")
    summary["seconds"] = time.perf_counter() - t0
    summary["device"] = dev.type
    summary["final_train_loss"] = summary["train_history"][-1] if summary["train_history"] else None
    summary["final_val_loss"] = summary["val_history"][-1] if summary["val_history"] else None
    return t, summary


def pretrain_defaults() -> dict[str, Any]:
    """The keyword defaults of :func:`pretrain_tspulse`, the one place they are declared.

    ``faultbed teacher pretrain`` takes its option defaults from here, so the command
    line and Python cannot drift apart. They are the built-in weights' architecture
    (``patch_length`` 16, ``mix_channel``), which differs on purpose from a Teacher
    built from scratch in a run (:class:`~faultbed.models.teacher.tspulse.TSPulseTeacher`:
    ``patch_length`` 8, ``common_channel``, a smaller model trained on a few missions).

    Examples
    --------
    >>> d = pretrain_defaults()
    >>> d["patch_length"], d["mode"]
    (16, 'mix_channel')
    """
    sig = inspect.signature(pretrain_tspulse)
    return {
        name: p.default
        for name, p in sig.parameters.items()
        if p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is not inspect.Parameter.empty
    }


def write_pretrained(
    teacher: Any,
    directory: Path,
    *,
    summary: dict[str, Any],
    corpus: dict[str, Any],
    command: str,
    settings: dict[str, Any],
) -> dict[str, Any]:
    """Write ``config.json``, ``model.safetensors`` and ``manifest.json`` into ``directory``.

    The manifest is written last (atomically), so a directory whose manifest exists
    holds complete weights; its hashes cover both model files.
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OSError(
            f"{directory}: cannot create the weights directory ({exc.strerror})"
        ) from None
    old = directory / MANIFEST
    if old.exists():
        old.unlink()  # never leave a manifest that vouches for files being replaced
    teacher.model.save_pretrained(str(directory), safe_serialization=True)
    import torch
    import tsfm_public

    doc = {
        "format": FORMAT,
        "version": VERSION,
        "channels": list(teacher.channels),
        "model_config": {
            k: v for k, v in teacher.model.config.to_dict().items() if k in _CONFIG_KEYS
        },
        "training": {**settings, **{k: v for k, v in summary.items() if k != "train_history"}},
        "train_history": summary.get("train_history", []),
        "corpus_scaling": {
            "mean": teacher.scaler.mean.tolist(),
            "scale": teacher.scaler.scale.tolist(),
        },
        "corpus": corpus,
        "command": command,
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor() or platform.machine(),
            "python": platform.python_version(),
            "torch": torch.__version__,
            "granite_tsfm": getattr(tsfm_public, "__version__", "unknown"),
        },
        "sha256": {name: sha256_file(directory / name) for name in HASHED},
        "weights_bytes": (directory / "model.safetensors").stat().st_size,
    }
    tmp = directory / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(_clean(doc), indent=2, allow_nan=False) + "\n")
    tmp.replace(directory / MANIFEST)
    return doc


_CONFIG_KEYS = (
    "context_length",
    "patch_length",
    "patch_stride",
    "num_input_channels",
    "d_model",
    "decoder_d_model",
    "num_layers",
    "decoder_num_layers",
    "mode",
    "decoder_mode",
    "scaling",
    "fft_applied_on",
    "fuse_fft",
    "expansion_factor",
    "patch_register_tokens",
    "dropout",
    "head_dropout",
)


def _clean(x: Any) -> Any:
    """JSON-safe copy: non-finite floats become None."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
