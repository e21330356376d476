"""The TSPulse Teacher (granite-tsfm), fitted from scratch or from local weights.

torch and ``tsfm_public`` are imported inside this module's functions only, so the
rest of faultbed (and the PCA Teacher) never pays for them.

Three ways in
-------------
1. **Pretrained weights** from a local Hugging Face directory (``config.json`` +
   ``model.safetensors``; ``weights=DIR``), read with ``local_files_only=True``; a
   ``pytorch_model.bin`` (pickle) is refused. ``weights="builtin"`` is the TSPulse
   faultbed ships, pretrained on its own simulated nominal corpus
   (``faultbed teacher pretrain``, :mod:`faultbed.models.teacher.pretrain`); a directory with
   a faultbed ``manifest.json`` has the sha256 of its files checked before loading.
   TSPulse in ``common_channel`` mode (encoder and decoder) treats every channel
   alike and never mixes them, so any channel count is served by folding channels
   into the batch and loading the model with ``num_input_channels = 1``; a
   ``mix_channel`` model (the built-in one) needs exactly its channels. ``fit``
   then fits only the scaling and the calibration, unless ``finetune=True``.
2. **From scratch** (no weights): the model is built from a small ``TSPulseConfig``
   (``context_length`` 256, ``d_model`` 16, ``num_layers`` 4 by default) and trained
   with TSPulse's own masked-reconstruction objective (its loss on masked positions,
   FFT branch included) on random windows of the nominal training data. The masks are
   patch-heavy, drawn by us from the seed and passed as ``past_observed_mask``
   (``mask_type = "user"``): half of the windows mask every ``mask_groups``-th patch
   (the pattern used for scoring), half mask each patch with probability
   ``train_mask_ratio``. With TSPulse's default point-heavy masking the time head only
   learns the window mean in minutes of CPU. Training stops at the time budget, at
   ``max_steps``, or early when the held-out loss has not improved for ``patience``
   evaluations; the best state on the held-out split is kept. Seeded: weights,
   dropout (``torch.manual_seed`` in a forked RNG state) and windows/masks (a numpy
   Generator); with ``max_steps`` and no time budget, the same seed gives the same
   model on the same machine.
3. **Save/load**: ``save_pretrained`` (``config.json``, ``model.safetensors``) plus our
   ``faultbed.json`` (channels, scaling, calibration, scoring settings); a reloaded
   Teacher scores identically.

Scoring, and how it relates to the stock pipeline
-------------------------------------------------
granite-tsfm's ``TimeSeriesAnomalyDetectionPipeline`` slides a window one step at a
time, masks each of the last patches in turn (``patchwise_stitched_reconstruction``),
takes the error of the last ``aggregation_length`` steps, and min-max rescales every
series on its own: minutes per thousand steps on 2 cores, and scores that cannot be
compared across recordings. Here the same reconstruction calls (time head and the
time series rebuilt from the FFT head, under a user mask) are made on windows taken
every ``stride`` steps (default: the context length, so windows tile the series; the
last window is aligned with the end). Within a window, patches are masked in
``mask_groups`` interleaved groups (group r = patches p with p mod g = r), one forward
pass per group, and each step takes the reconstruction from the pass in which its own
patch was hidden (stitching). A step's error per channel is the mean over the heads
of the squared error, averaged over the windows that cover it. Equivalent to the
stock "time" + "fft" modes evaluated once per step instead of at every offset, with
more context visible around each masked patch (the stock pipeline masks one patch,
we mask 1/g of them), no per-series min-max, and then:

* a **global input scaling** (:class:`faultbed.models.preprocess.ChannelScaler`) fitted once on
  the training data, applied before the model; TSPulse's per-window RevIN is optional
  (``revin``, off by default). The setting was chosen on validation-style missions
  only (``studies/tspulse_pretrained.py``: fitting seeds 6,000,000+, fault missions
  and twins 7,000,000+, never the paper test set or a test seed): from scratch, RevIN
  off gave a mean faulty-vs-twin AUROC of 0.70 against 0.64 with it on (GNSS jamming
  1.00 against 0.64); numbers and the pretrained model's choice in docs/teachers.md;
* **per-channel calibration** of the errors on held-out nominal data and a channel
  reduction (:mod:`faultbed.models.teacher.calibration`).

Channel-independent models make the work per (window, channel) unit; units already
seen (same values) are served from a bounded in-memory cache, so the unchanged parts
of augmented copies cost nothing (``cache=False`` turns it off). A GPU is used when
torch sees one (``device="auto"``); CPU threads are capped at the CPUs available. On
a machine shared with other work, ``threads=1`` is much faster than two threads
spinning for cores they do not get (measured in docs/teachers.md).
``last_score_stats`` reports the measured throughput in channel-steps per second.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import os
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from faultbed.models.preprocess import ChannelScaler
from faultbed.models.teacher.artifact import (
    check_channels,
    check_series,
    finite_scores,
    holdout_split,
    read_manifest,
    write_manifest,
)
from faultbed.models.teacher.calibration import ErrorCalibration
from faultbed.models.teacher.pretrain import MANIFEST as PRETRAINED_MANIFEST
from faultbed.models.teacher.pretrain import resolve_weights, verify_pretrained


def require_tspulse() -> None:
    """Raise :class:`faultbed.models.extras.MissingExtra` (one line naming ``faultbed[tspulse]``)
    when torch or granite-tsfm is not installed."""
    from faultbed.models.extras import require

    require("torch", "transformers", "tsfm_public", extra="tspulse", what="the TSPulse Teacher")


HEADS = ("time", "fft")
SCALINGS = ("auto", "corpus", "fit")
_HEAD_KEYS = {"time": "reconstruction_outputs", "fft": "reconstructed_ts_from_fft"}


def available_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class TSPulseTeacher:
    """TSPulse reconstruction Teacher (see the module docstring).

    Parameters
    ----------
    channels : sequence of str
        Channel names, in column order.
    weights : path or "builtin", optional
        Local Hugging Face directory with pretrained TSPulse weights; ``"builtin"``
        is the TSPulse pretrained on faultbed's own nominal corpus, shipped with the
        package (:mod:`faultbed.models.teacher.pretrain`). A directory with a faultbed
        ``manifest.json`` has its sha256 hashes verified first; the model's own
        config then decides ``mode`` and ``revin``.
    finetune : bool
        With ``weights``, also train on the nominal data (default: only scale and
        calibrate).
    scaling : {"auto", "corpus", "fit"}
        The input standardisation. ``"fit"``: each channel's mean and standard
        deviation over the training series. ``"corpus"``: the scaling the pretrained
        model was trained under (``corpus_scaling`` in the weights' faultbed
        ``manifest.json``). ``"auto"`` (default): ``"corpus"`` when the weights carry
        one for every channel, else ``"fit"``. A few training missions span a narrow
        band of a slow state such as the state of charge (0.016 against the corpus's
        0.12), so a refitted scaling feeds the model values many times outside what
        it saw in pretraining, and its error explodes on any mission whose charge
        lies outside that band (docs/teachers.md, "Input scaling").
    model_config : dict or TSPulseConfig, optional
        Extra or overriding ``TSPulseConfig`` fields for a model built from scratch
        (tests build tiny models this way).
    context_length, patch_length, d_model, num_layers, decoder_num_layers : int
        Model size when built from scratch. These defaults (``patch_length`` 8,
        ``common_channel``) are a run's own small model, fitted on a few missions; the
        built-in weights have the pretraining architecture
        (:func:`~faultbed.models.teacher.pretrain.pretrain_defaults`), and weights
        loaded from a directory keep their own config.
    mode : {"common_channel", "mix_channel"}
        Channel-independent (folded, cached) or channel-mixing model.
    revin : bool
        Also normalise each window on its own (TSPulse's RevIN).
    mask_groups : int
        Interleaved patch groups masked per window when scoring (one pass each).
    stride : int, optional
        Steps between scored windows (default: the context length).
    heads : tuple of str
        Reconstructions whose errors are averaged: ``"time"`` and/or ``"fft"``.
    time_budget_s : float
        Default training budget in seconds when ``fit`` gets none.
    max_steps, batch_size, lr, eval_every, patience, train_mask_ratio
        Training loop settings; ``batch_size`` counts single-channel sequences (a
        ``mix_channel`` batch holds ``batch_size // C`` windows of all channels).
    holdout, quantile, reduce, topk, smooth
        Held-out fraction and calibration (:mod:`faultbed.models.teacher.calibration`).
    device : str
        ``"auto"`` (CUDA when available), ``"cpu"`` or ``"cuda"``.
    threads : int, optional
        torch CPU threads (default and cap: the CPUs available).
    score_batch : int
        Units per forward pass when scoring (times ``mask_groups``).
    cache : bool
        Reuse errors of (window, channel) units already scored.
    """

    kind = "tspulse"

    def __init__(
        self,
        channels: Sequence[str],
        *,
        weights: str | Path | None = None,
        finetune: bool = False,
        scaling: str = "auto",
        model_config: Any = None,
        context_length: int = 256,
        patch_length: int = 8,
        d_model: int = 16,
        num_layers: int = 4,
        decoder_num_layers: int = 2,
        mode: str = "common_channel",
        revin: bool = False,
        mask_groups: int = 4,
        stride: int | None = None,
        heads: Sequence[str] = HEADS,
        time_budget_s: float = 240.0,
        max_steps: int | None = None,
        batch_size: int = 256,
        lr: float = 2e-3,
        eval_every: int = 20,
        patience: int = 6,
        train_mask_ratio: float = 0.3,
        holdout: float = 0.2,
        quantile: float = 0.99,
        reduce: str = "topk",
        topk: int = 3,
        smooth: int = 25,
        device: str = "auto",
        threads: int | None = None,
        score_batch: int = 256,
        cache: bool = True,
    ) -> None:
        require_tspulse()
        self.channels = check_channels(channels)
        if mode not in ("common_channel", "mix_channel"):
            raise ValueError(f"tspulse: mode must be common_channel or mix_channel, got {mode!r}")
        bad = [h for h in heads if h not in HEADS]
        if bad or not heads:
            raise ValueError(f"tspulse: unknown head(s) {bad}; choose from {HEADS}")
        if device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"tspulse: device must be auto, cpu or cuda, got {device!r}")
        if scaling not in SCALINGS:
            raise ValueError(f"tspulse: scaling must be one of {SCALINGS}, got {scaling!r}")
        self.scaling = scaling
        self.weights = None if weights is None else resolve_weights(weights)
        #: manifest.json of faultbed-pretrained weights (sha256-verified), else None
        self.pretrained: dict[str, Any] | None = None
        self.finetune = bool(finetune)
        self.model_config = model_config
        self.settings: dict[str, Any] = {
            "context_length": int(context_length),
            "patch_length": int(patch_length),
            "d_model": int(d_model),
            "num_layers": int(num_layers),
            "decoder_num_layers": int(decoder_num_layers),
            "mode": mode,
            "revin": bool(revin),
        }
        self.mask_groups = int(mask_groups)
        self.stride = None if stride is None else int(stride)
        self.heads = tuple(heads)
        self.time_budget_s = float(time_budget_s)
        self.max_steps = None if max_steps is None else int(max_steps)
        self.batch_size = int(batch_size)
        self.lr = float(lr)
        self.eval_every = int(eval_every)
        self.patience = int(patience)
        self.train_mask_ratio = float(train_mask_ratio)
        self.holdout = float(holdout)
        self.quantile = float(quantile)
        self.reduce = reduce
        self.topk = int(topk)
        self.smooth = int(smooth)
        self.device = device
        self.threads = threads
        self.score_batch = int(score_batch)
        self.cache = bool(cache)
        self.model: Any = None
        self.fold = mode == "common_channel"
        self.scaler: ChannelScaler | None = None
        self.calibration: ErrorCalibration | None = None
        self.fit_summary: dict[str, Any] = {}
        self.last_score_stats: dict[str, float] = {}
        self._cache: dict[bytes, np.ndarray] = {}
        self.cache_bytes = 64 * 2**20
        if self.weights is not None:
            if str(weights) == "builtin" or (self.weights / PRETRAINED_MANIFEST).is_file():
                # Hashes checked before torch reads a byte of the weights.
                self.pretrained = verify_pretrained(self.weights)
            self.model, self.fold = _load_model(self.weights, len(self.channels))
            if self.pretrained is not None and not self.fold:
                _check_channel_names(self.pretrained["channels"], self.channels, self.weights)
            # The loaded model's own config decides mode and RevIN, not the options.
            cfg = self.model.config
            self.settings.update(
                {
                    "context_length": int(cfg.context_length),
                    "patch_length": int(cfg.patch_length),
                    "d_model": int(cfg.d_model),
                    "num_layers": int(cfg.num_layers),
                    "decoder_num_layers": int(cfg.decoder_num_layers),
                    "mode": str(cfg.mode),
                    "revin": cfg.scaling == "revin",
                }
            )
        if scaling == "corpus" and self.corpus_scaler() is None:
            raise ValueError(
                f"tspulse: scaling = 'corpus' needs faultbed-pretrained weights whose "
                f"manifest.json holds corpus_scaling for every channel; "
                f"{self.weights or 'a model built from scratch'} has none"
            )

    # ----------------------------------------------------------------- properties
    @property
    def context_length(self) -> int:
        """The model's window length in steps."""
        if self.model is not None:
            return int(self.model.config.context_length)
        cfg = self.model_config
        if cfg is not None:
            value = cfg.get("context_length") if isinstance(cfg, dict) else cfg.context_length
            if value is not None:
                return int(value)
        return self.settings["context_length"]

    @property
    def min_length(self) -> int:
        """Shortest series the Teacher can fit on or score."""
        return self.context_length

    def corpus_scaler(self) -> ChannelScaler | None:
        """The pretraining corpus's scaling for these channels (by name), or None when
        the weights carry none or lack one of the channels."""
        doc = (self.pretrained or {}).get("corpus_scaling")
        names = (self.pretrained or {}).get("channels")
        if not isinstance(doc, dict) or not isinstance(names, list):
            return None
        try:
            mean = dict(zip(names, doc["mean"], strict=True))
            scale = dict(zip(names, doc["scale"], strict=True))
            m = np.array([float(mean[c]) for c in self.channels])
            sd = np.array([float(scale[c]) for c in self.channels])
        except (KeyError, TypeError, ValueError):
            return None
        if not (np.all(np.isfinite(m)) and np.all(np.isfinite(sd)) and np.all(sd > 0)):
            return None
        return ChannelScaler(m, sd)

    # ----------------------------------------------------------------- fitting
    def fit(
        self,
        series: Sequence[np.ndarray],
        *,
        seed: int,
        time_budget_s: float | None = None,
        progress: bool = False,
    ) -> TSPulseTeacher:
        """Fit scaling, (train the model), and calibrate on nominal (T, C) series."""
        import torch

        t0 = time.perf_counter()
        budget = self.time_budget_s if time_budget_s is None else float(time_budget_s)
        if len(series) == 0:
            raise ValueError("tspulse: no training series given")
        length = self.context_length
        series = [
            check_series(x, len(self.channels), length, f"training series {i}")
            for i, x in enumerate(series)
        ]
        train, held = holdout_split(series, self.holdout, length)
        corpus = None if self.scaling == "fit" else self.corpus_scaler()
        self.scaler = corpus if corpus is not None else ChannelScaler().fit(train)
        self._cache.clear()
        with self._torch_env(training=True), torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            if self.weights is None:
                # A fresh model each fit: fitting twice does not continue training.
                self.model = self._build_model()
            self.model.to(self._device())
            if self.weights is None or self.finetune:
                train_z = [self.scaler.transform(x).astype(np.float32) for x in train]
                held_z = [self.scaler.transform(x).astype(np.float32) for x in held]
                self.fit_summary = self._train(train_z, held_z, seed, budget, t0, progress)
            else:
                self.fit_summary = {"steps": 0, "stopped": "pretrained"}
            self.model.eval()
        self.fit_summary["scaling"] = "fit" if corpus is None else "corpus"
        errors = [self.channel_errors(x) for x in held]
        self.calibration = ErrorCalibration.fit(
            errors, quantile=self.quantile, reduce=self.reduce, k=self.topk, smooth=self.smooth
        )
        self.fit_summary["seconds"] = time.perf_counter() - t0
        return self

    def _build_model(self) -> Any:
        from tsfm_public.models.tspulse import TSPulseConfig, TSPulseForReconstruction

        s = self.settings
        fields: dict[str, Any] = {
            "context_length": s["context_length"],
            "patch_length": s["patch_length"],
            "patch_stride": s["patch_length"],
            "num_input_channels": 1 if self.fold else len(self.channels),
            "d_model": s["d_model"],
            "decoder_d_model": s["d_model"],
            "num_layers": s["num_layers"],
            "decoder_num_layers": s["decoder_num_layers"],
            "mode": s["mode"],
            "decoder_mode": s["mode"],
            "fuse_fft": True,
            "mask_type": "user",
            "mask_block_length": s["patch_length"],
            "scaling": "revin" if s["revin"] else None,
            # Without RevIN the FFT branch must work on the (globally scaled) input itself.
            "fft_applied_on": "scaled_ts" if s["revin"] else "raw_ts",
            "dropout": 0.1,
            "head_dropout": 0.1,
            "loss": "mse",
            "loss_apply_mode": "mask",
        }
        cfg = self.model_config
        if cfg is not None:
            extra = cfg if isinstance(cfg, dict) else cfg.to_dict()
            skip = {"architectures", "transformers_version", "model_type"}
            fields.update({k: v for k, v in extra.items() if k not in skip})
            fields["mask_type"] = "user"
        fields["patch_stride"] = fields["patch_length"]
        fields["mask_block_length"] = fields["patch_length"]
        if fields["context_length"] % (fields["patch_length"] * 2):
            raise ValueError(
                f"tspulse: context_length {fields['context_length']} must be a multiple of "
                f"2 x patch_length ({fields['patch_length']})"
            )
        self.fold = (
            fields["mode"] == "common_channel"
            and fields.get("decoder_mode", "common_channel") == "common_channel"
        )
        fields["num_input_channels"] = 1 if self.fold else len(self.channels)
        config = TSPulseConfig(**fields)
        model = TSPulseForReconstruction(config)
        _use_user_mask(model)
        return model

    def _train(
        self,
        train: list[np.ndarray],
        held: list[np.ndarray],
        seed: int,
        budget: float,
        t0: float,
        progress: bool,
        *,
        calibrate: bool = True,
        val_size: int | None = None,
        desc: str = "TSPulse fit",
    ) -> dict[str, Any]:
        """Masked-reconstruction training with early stopping on ``held``.

        ``calibrate`` keeps time in the budget for scoring the held-out part
        afterwards (a Teacher fit); pretraining has no such step. ``val_size`` is the
        number of held-out units in the fixed validation batch: windows of every
        channel for mix_channel, single-channel sequences otherwise (default: one
        training batch, at most 256).
        """
        import torch
        from tqdm.autonotebook import tqdm

        model = self.model
        dev = self._device()
        rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
        # batch_size counts channel sequences: a mix_channel window holds all channels.
        per_batch = self.batch_size if self.fold else max(1, self.batch_size // len(self.channels))
        n_val = min(256, per_batch) if val_size is None else int(val_size)
        val_x, val_obs = self._sample(held, n_val, rng)
        val_x, val_obs = torch.from_numpy(val_x).to(dev), torch.from_numpy(val_obs).to(dev)
        # Calibration scores every held-out window once per mask group: in units of
        # the validation forward pass, that is cal_passes passes (timed at each eval).
        length, stride = self.context_length, self.stride or self.context_length
        windows = sum(math.ceil((x.shape[0] - length) / stride) + 1 for x in held)
        sequences = windows * self.mask_groups * (len(self.channels) if self.fold else 1)
        cal_passes = sequences / val_x.shape[0] if calibrate else 0.0
        reserve = min(0.1 * budget, 30.0) if calibrate else 0.0
        step_s = 0.0  # the last step's duration: a step must fit before the deadline too
        opt = torch.optim.AdamW(model.parameters(), lr=self.lr, weight_decay=1e-4)
        warmup = 10
        best, best_state, bad, step, best_step = math.inf, None, 0, 0, 0
        history: list[float] = []
        train_history: list[float] = []
        stopped = "budget"
        total = self.max_steps if self.max_steps is not None else None
        bar = tqdm(total=total, desc=desc, disable=not progress, leave=False)
        train_loss = math.nan
        try:
            while True:
                if self.max_steps is not None and step >= self.max_steps:
                    stopped = "max_steps"
                    break
                # Stop in time to calibrate (score the held-out part) within the budget.
                if time.perf_counter() - t0 + reserve + step_s >= budget:
                    stopped = "budget"
                    break
                ts = time.perf_counter()
                model.train()
                xb, ob = self._sample(train, per_batch, rng)
                for g in opt.param_groups:
                    g["lr"] = self.lr * min(1.0, (step + 1) / warmup)
                out = model(
                    past_values=torch.from_numpy(xb).to(dev),
                    past_observed_mask=torch.from_numpy(ob).to(dev),
                )
                opt.zero_grad(set_to_none=True)
                out.loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                opt.step()
                step_s = time.perf_counter() - ts
                train_loss = float(out.loss.detach())
                step += 1
                bar.update(1)
                if step % self.eval_every == 0:
                    model.eval()
                    with torch.no_grad():
                        tv = time.perf_counter()
                        val = self._val_loss(val_x, val_obs)
                        if calibrate:
                            reserve = 1.5 * cal_passes * (time.perf_counter() - tv)
                    history.append(val)
                    train_history.append(train_loss)
                    bar.set_postfix(loss=f"{train_loss:.3f}", val=f"{val:.3f}")
                    if not math.isfinite(best) or val < best - 1e-4 * abs(best):
                        best, bad, best_step = val, 0, step
                        best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                    else:
                        bad += 1
                        if bad >= self.patience:
                            stopped = "early"
                            break
        finally:
            bar.close()
        if best_state is not None:
            model.load_state_dict(best_state)
        return {
            "steps": step,
            "best_val_loss": None if best == math.inf else best,
            "best_step": best_step,
            "val_windows": int(val_x.shape[0]),
            "val_history": history,
            "train_history": train_history,
            "stopped": stopped,
        }

    def _val_loss(self, val_x: Any, val_obs: Any) -> float:
        """Mean masked-reconstruction loss of the fixed validation batch (in chunks)."""
        model = self.model
        n = int(val_x.shape[0])
        chunk = max(1, self.batch_size if self.fold else self.batch_size // len(self.channels))
        total = 0.0
        for a in range(0, n, chunk):
            xb, ob = val_x[a : a + chunk], val_obs[a : a + chunk]
            total += float(model(past_values=xb, past_observed_mask=ob).loss) * xb.shape[0]
        return total / n

    def _sample(
        self, series: list[np.ndarray], n: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray]:
        """n random training windows (n, L, Cm) and their observed masks (bool)."""
        length = self.context_length
        p = int(self.model.config.patch_length)
        n_patch = length // p
        weights = np.array([x.shape[0] - length + 1 for x in series], dtype=np.float64)
        which = rng.choice(len(series), size=n, p=weights / weights.sum())
        starts = (rng.random(n) * weights[which]).astype(np.int64)
        if self.fold:
            ch = rng.integers(0, len(self.channels), size=n)
            xb = np.stack(
                [series[w][s : s + length, c] for w, s, c in zip(which, starts, ch, strict=True)]
            )
            xb = xb[:, :, None]
        else:
            xb = np.stack([series[w][s : s + length] for w, s in zip(which, starts, strict=True)])
        g = max(self.mask_groups, 2)
        grouped = rng.random(n) < 0.5
        offset = rng.integers(0, g, size=n)
        pid = np.arange(n_patch)
        masked = np.where(
            grouped[:, None],
            (pid[None, :] % g) == offset[:, None],
            rng.random((n, n_patch)) < self.train_mask_ratio,
        )
        none = ~masked.any(axis=1)
        masked[none, rng.integers(0, n_patch, size=int(none.sum()))] = True
        obs = np.repeat(~masked, p, axis=1)[:, :, None]
        obs = np.broadcast_to(obs, xb.shape).copy()
        return np.ascontiguousarray(xb, dtype=np.float32), obs

    # ----------------------------------------------------------------- scoring
    def channel_errors(self, x: np.ndarray) -> np.ndarray:
        """(T, C) uncalibrated error per step and channel (see the module docstring)."""
        if self.model is None or self.scaler is None:
            raise ValueError("tspulse: the Teacher is not fitted")
        length = self.context_length
        x = check_series(x, len(self.channels), length)
        z = self.scaler.transform(x).astype(np.float32)
        n_steps, n_ch = z.shape
        stride = self.stride or length
        starts = list(range(0, n_steps - length + 1, stride))
        if starts[-1] != n_steps - length:
            starts.append(n_steps - length)
        win = np.lib.stride_tricks.sliding_window_view(z, length, axis=0)[starts]  # (W, C, L)
        if self.fold:
            units = win.reshape(len(starts) * n_ch, length, 1)
        else:
            units = win.transpose(0, 2, 1)
        units = np.ascontiguousarray(units)
        errors = np.empty(units.shape, dtype=np.float64)
        keys = [hashlib.blake2b(u.tobytes(), digest_size=16).digest() for u in units]
        todo = []
        for i, k in enumerate(keys):
            hit = self._cache.get(k) if self.cache else None
            if hit is None:
                todo.append(i)
            else:
                errors[i] = hit
        t0 = time.perf_counter()
        if todo:
            fresh = self._unit_errors(units[todo])
            errors[todo] = fresh
            if self.cache:
                # Bounded: the oldest units go first.
                cache_max = max(1, self.cache_bytes // fresh[0].nbytes)
                for i, e in zip(todo, fresh, strict=True):
                    if len(self._cache) >= cache_max:
                        self._cache.pop(next(iter(self._cache)))
                    self._cache[keys[i]] = e
        dt = time.perf_counter() - t0
        if self.fold:
            errors = errors.reshape(len(starts), n_ch, length).transpose(0, 2, 1)
        total = np.zeros((n_steps, n_ch))
        count = np.zeros(n_steps)
        for w, s in enumerate(starts):
            total[s : s + length] += errors[w]
            count[s : s + length] += 1
        per_unit = length * (1 if self.fold else n_ch)
        computed = float(len(todo) * per_unit)
        self.last_score_stats = {
            "channel_steps": float(n_steps * n_ch),
            "computed_channel_steps": computed,
            "cached_units": float(len(keys) - len(todo)),
            "model_seconds": dt,
            "throughput": computed / dt if dt > 0 and computed else float("nan"),
        }
        return total / count[:, None]

    def _unit_errors(self, units: np.ndarray) -> np.ndarray:
        """Stitched masked reconstruction error of (N, L, Cm) units, mean over heads."""
        rec = self.stitched_reconstruction(units)
        x = units.astype(np.float64)
        return sum((rec[h] - x) ** 2 for h in self.heads) / len(self.heads)

    def stitched_reconstruction(self, units: np.ndarray) -> dict[str, np.ndarray]:
        """Reconstruction of (N, L, Cm) scaled units by each head, stitched so that
        every step comes from the forward pass in which its own patch was masked."""
        import torch

        model = self.model
        model.eval()
        dev = self._device()
        units = np.ascontiguousarray(units, dtype=np.float32)
        length = units.shape[1]
        p = int(model.config.patch_length)
        g = self.mask_groups
        group_of_step = (np.arange(length) // p) % g
        obs_t = torch.from_numpy(np.stack([group_of_step != r for r in range(g)])).to(dev)
        gidx = torch.from_numpy(group_of_step).to(dev)
        steps = torch.arange(length, device=dev)
        out = {h: np.empty(units.shape, dtype=np.float64) for h in self.heads}
        per_batch = max(1, self.score_batch // g)
        with self._torch_env(), torch.no_grad():
            for a in range(0, units.shape[0], per_batch):
                xb = torch.from_numpy(units[a : a + per_batch]).to(dev)
                nb, _, cm = xb.shape
                xr = xb.unsqueeze(1).expand(nb, g, length, cm).reshape(nb * g, length, cm)
                ob = obs_t.view(1, g, length, 1).expand(nb, g, length, cm)
                res = model(
                    past_values=xr,
                    past_observed_mask=ob.reshape(nb * g, length, cm),
                    return_loss=False,
                )
                for head in self.heads:
                    rec = res[_HEAD_KEYS[head]].view(nb, g, length, cm)
                    out[head][a : a + nb] = rec[:, gidx, steps, :].double().cpu().numpy()
        return out

    def channel_attribution(self, x: np.ndarray) -> np.ndarray:
        """(T, C) per step and channel: the smoothed reconstruction error over the
        channel's calibration scale, the values the score combines (a channel-mixing
        model reconstructs each channel from all of them, so a fault on one channel
        can raise another's error too)."""
        if self.calibration is None:
            raise ValueError("tspulse: the Teacher is not fitted")
        return self.calibration.calibrated(self.channel_errors(x))

    def score(self, x: np.ndarray) -> np.ndarray:
        """(T,) anomaly score, one finite value per step; higher is more anomalous."""
        if self.calibration is None:
            raise ValueError("tspulse: the Teacher is not fitted")
        return finite_scores(self.calibration.combine(self.channel_errors(x)))

    # ----------------------------------------------------------------- persistence
    def save(self, directory: Path) -> None:
        """Write ``config.json``, ``model.safetensors`` and ``faultbed.json``."""
        if self.model is None or self.calibration is None or self.scaler is None:
            raise ValueError("tspulse: cannot save an unfitted Teacher")
        directory = Path(directory)
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OSError(
                f"{directory}: cannot create the Teacher directory ({exc.strerror})"
            ) from None
        self.model.save_pretrained(str(directory), safe_serialization=True)
        write_manifest(
            directory,
            self.kind,
            self.channels,
            fold=self.fold,
            settings=self.settings,
            scoring={
                "mask_groups": self.mask_groups,
                "stride": self.stride,
                "heads": list(self.heads),
                "score_batch": self.score_batch,
                "cache": self.cache,
            },
            scaling={"mean": self.scaler.mean.tolist(), "scale": self.scaler.scale.tolist()},
            calibration={**self.calibration.to_json(), "scale": self.calibration.scale.tolist()},
            calibration_settings={
                "holdout": self.holdout,
                "quantile": self.quantile,
                "reduce": self.reduce,
                "topk": self.topk,
                "smooth": self.smooth,
            },
            fit=_jsonable(self.fit_summary),
        )

    @classmethod
    def load(
        cls, directory: Path, *, device: str = "auto", threads: int | None = None
    ) -> TSPulseTeacher:
        """Load a Teacher written by :meth:`save`."""
        directory = Path(directory)
        doc = read_manifest(directory, cls.kind)
        where = directory / "faultbed.json"
        try:
            scoring, cal, scaling = doc["scoring"], doc["calibration"], doc["scaling"]
            cs = doc["calibration_settings"]
            t = cls(
                doc["channels"],
                weights=directory,
                mask_groups=scoring["mask_groups"],
                stride=scoring["stride"],
                heads=tuple(scoring["heads"]),
                score_batch=scoring["score_batch"],
                cache=scoring["cache"],
                holdout=cs["holdout"],
                quantile=cs["quantile"],
                reduce=cs["reduce"],
                topk=cs["topk"],
                smooth=cs["smooth"],
                device=device,
                threads=threads,
                **doc["settings"],
            )
            n = len(t.channels)
            arrays = {
                "scaling.mean": scaling["mean"],
                "scaling.scale": scaling["scale"],
                "calibration.scale": cal["scale"],
            }
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{where}: missing or invalid field {exc}") from None
        for name, values in arrays.items():
            a = np.asarray(values, dtype=np.float64)
            if a.shape != (n,) or not np.all(np.isfinite(a)):
                raise ValueError(f"{where}: field {name!r} must be {n} finite numbers")
        t.scaler = ChannelScaler(np.asarray(scaling["mean"]), np.asarray(scaling["scale"]))
        try:
            scale = np.asarray(cal["scale"], dtype=np.float64)
            t.calibration = ErrorCalibration.from_json(cal, scale)
            t.fit_summary = dict(doc.get("fit", {}))
        except KeyError as exc:
            raise ValueError(f"{where}: missing field 'calibration.{exc.args[0]}'") from None
        except (TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{where}: invalid field 'calibration' ({exc})") from None
        return t

    # ----------------------------------------------------------------- helpers
    def _device(self) -> Any:
        import torch

        if self.device == "cuda" or (self.device == "auto" and torch.cuda.is_available()):
            if not torch.cuda.is_available():
                raise ValueError("tspulse: device 'cuda' asked for, but torch sees no GPU")
            return torch.device("cuda")
        return torch.device("cpu")

    @contextlib.contextmanager
    def _torch_env(self, *, training: bool = False) -> Iterator[None]:
        import torch

        before = torch.get_num_threads()
        deterministic = torch.are_deterministic_algorithms_enabled()
        n = min(self.threads or available_cpus(), available_cpus())
        torch.set_num_threads(max(1, n))
        # Same seed, same bytes: with several threads some CPU kernels of the backward
        # pass reduce in an order that varies from run to run (a quick-preset fit
        # differed in the last bits between two processes); torch's deterministic
        # kernels do not. Scoring (forward only) gave the same bits without them, and
        # is faster so. On a GPU an op without a deterministic kernel only warns.
        if training:
            torch.use_deterministic_algorithms(True, warn_only=self._device().type != "cpu")
        try:
            yield
        finally:
            torch.use_deterministic_algorithms(deterministic)
            torch.set_num_threads(before)


def _use_user_mask(model: Any) -> None:
    """Switch every sub-module's config to ``mask_type = "user"`` and check it took.

    The backbone, decoder and heads keep their own deep copies of the config; a
    training mask type left on in any of them would silently replace our mask.
    """
    import torch
    from transformers import PretrainedConfig

    for module in model.modules():
        for value in vars(module).values():
            if isinstance(value, PretrainedConfig) and hasattr(value, "mask_type"):
                value.mask_type = "user"
    if getattr(model.backbone, "time_masker", None) is None:
        raise ValueError("TSPulse weights have no mask token (the model was built without masking)")
    # Self-check: the model must report exactly the mask we pass.
    length = int(model.config.context_length)
    n_in = int(model.config.num_input_channels)
    obs = torch.ones(1, length, n_in, dtype=torch.bool)
    obs[:, : int(model.config.patch_length)] = False
    was_training = model.training
    model.eval()
    dev = next(model.parameters()).device
    with torch.no_grad():
        out = model(
            past_values=torch.zeros(1, length, n_in, device=dev),
            past_observed_mask=obs.to(dev),
            return_loss=False,
        )
    model.train(was_training)
    if not torch.equal(out.mask.bool().cpu(), ~obs):
        raise ValueError("TSPulse ignored the user mask; cannot score with this model")


def _check_channel_names(expected: Sequence[str], got: Sequence[str], where: Path) -> None:
    """A channel-mixing model serves exactly its channels, in its order."""
    if list(expected) == list(got):
        return
    for i, (a, b) in enumerate(zip(expected, got, strict=False)):
        if a != b:
            raise ValueError(
                f"{where}: the pretrained model's channel {i} is {a!r}, the data's is {b!r}; "
                "a mix_channel model needs exactly the channels it was pretrained on"
            )
    raise ValueError(
        f"{where}: the pretrained model has {len(expected)} channels, the data {len(got)}"
    )


def _load_model(directory: Path, n_channels: int) -> tuple[Any, bool]:
    """Load TSPulse weights from a local HF directory; returns (model, fold)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise OSError(f"{directory}: no such weights directory")
    cfg_path = directory / "config.json"
    if not cfg_path.is_file():
        raise OSError(f"{directory}: not a Hugging Face model directory (no config.json)")
    try:
        raw = json.loads(cfg_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{cfg_path}: not valid JSON ({exc})") from None
    if not isinstance(raw, dict) or raw.get("model_type") != "tspulse":
        got = raw.get("model_type") if isinstance(raw, dict) else None
        raise ValueError(f"{cfg_path}: field 'model_type' is {got!r}, expected 'tspulse'")
    if not (directory / "model.safetensors").is_file():
        raise OSError(
            f"{directory}: no model.safetensors "
            "(pickled weights such as pytorch_model.bin are refused)"
        )
    from tsfm_public.models.tspulse import TSPulseConfig, TSPulseForReconstruction

    config = TSPulseConfig.from_pretrained(str(directory), local_files_only=True)
    fold = config.mode == "common_channel" and config.decoder_mode == "common_channel"
    if fold:
        config.num_input_channels = 1
    elif config.num_input_channels != n_channels:
        raise ValueError(
            f"{cfg_path}: a mix_channel TSPulse for {config.num_input_channels} channels "
            f"cannot score {n_channels} channels"
        )
    # The loaded config may carry derived fields of another channel count; recompute them.
    for derived in ("num_patches",):
        if hasattr(config, derived):
            delattr(config, derived)
    config.init_processing = False
    _check_weights(directory / "model.safetensors", config)
    try:
        model = TSPulseForReconstruction.from_pretrained(
            str(directory), config=config, local_files_only=True, use_safetensors=True
        )
    except (OSError, RuntimeError) as exc:
        raise ValueError(f"{directory}: cannot load the TSPulse weights ({exc})") from None
    _use_user_mask(model)
    model.eval()
    return model, fold


def _check_weights(path: Path, config: Any) -> None:
    """Refuse a weights file that is not exactly the model's: names, shapes, dtypes, finite.

    ``from_pretrained`` alone accepts a foreign or partial file and initialises the
    missing weights at random; a Teacher scoring with those is silently wrong.
    """
    import torch
    from safetensors import safe_open
    from tsfm_public.models.tspulse import TSPulseForReconstruction

    # The model built on the meta device: its state dict without allocating anything.
    with torch.device("meta"):
        reference = TSPulseForReconstruction(copy.deepcopy(config)).state_dict()
    expected = {k: (tuple(v.shape), v.dtype) for k, v in reference.items()}
    problems: list[str] = []
    try:
        with safe_open(str(path), framework="pt") as f:
            names = list(f.keys())
            missing = sorted(set(expected) - set(names))
            extra = sorted(set(names) - set(expected))
            if missing:
                problems.append(f"{len(missing)} tensor(s) missing, first {missing[0]!r}")
            if extra:
                problems.append(f"{len(extra)} unexpected tensor(s), first {extra[0]!r}")
            for name in sorted(set(names) & set(expected)):
                if problems:
                    break
                shape, dtype = expected[name]
                sl = f.get_slice(name)
                if tuple(sl.get_shape()) != shape:
                    problems.append(
                        f"tensor {name!r} has shape {tuple(sl.get_shape())}, expected {shape}"
                    )
                    break
                tensor = f.get_tensor(name)
                if tensor.dtype != dtype:
                    problems.append(f"tensor {name!r} is {tensor.dtype}, expected {dtype}")
                elif tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                    problems.append(f"tensor {name!r} holds non-finite values")
    except Exception as exc:  # safetensors raises its own error types; any is unreadable
        raise ValueError(
            f"{path}: not a readable safetensors file ({' '.join(str(exc).split())[:200]})"
        ) from None
    if problems:
        raise ValueError(
            f"{path}: does not match the TSPulse model of config.json "
            f"({'; '.join(problems)}); refusing to score with it"
        )


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out[k] = v
    return out
