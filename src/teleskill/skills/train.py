"""Training of the HSN: RAdam, held-out episode validation, CSV + TensorBoard logs, checkpoints, resume,
fine-tuning (``init``) and torchrun data parallelism.

Output directory layout (written by rank 0 only)::

    out_dir/
      train_config.toml        the TrainConfig used
      metrics.csv              step, split, loss terms, lr, samples/s
      tb/events.out.tfevents.* TensorBoard scalars (tensorboardX's SummaryWriter)
      checkpoints/step_0000500/ periodic (model + optimizer state)
      best/                    lowest validation prior_recon (the action error of decoding the
                               prior's mean: what runs on the robot), model only
      final/                   last step (model + optimizer state): TrainResult.checkpoint

Normalisation: a fresh model computes its statistics from the training split (real steps only).
``init`` (fine-tuning on new data, the shared-autonomy policy update) KEEPS the initial model's
normaliser, so the decoder's and the prior's learned scales stay valid; the new data only adds
gradient steps. ``resume`` continues a run: model, optimiser state and step count (the interrupted
epoch continues where it stopped; single-process runs also restore the RNG state, so a resumed run
matches an uninterrupted one).

With a frozen image encoder and ``cache_features`` the image features are computed once (no
augmentation then) and training runs on the cached features.
"""

from __future__ import annotations

import csv
import logging
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset

from teleskill.cameras.views import view_names
from teleskill.config import dump_toml, to_dict
from teleskill.errors import ConfigError, DataError, TeleskillError
from teleskill.skills import distributed as D
from teleskill.skills.augment import Augmenter
from teleskill.skills.checkpoint import (
    load_checkpoint,
    load_training_state,
    observation_record,
    read_meta,
    save_checkpoint,
    save_training_state,
    trained_on,
)
from teleskill.skills.config import TrainConfig
from teleskill.skills.hsn import HSN

_log = logging.getLogger(__name__)

TERMS = ("loss", "recon", "kl", "prior", "prior_recon", "mode")  # "mode": 0 without model.mode_head
KEYS = ("state", "prev_action", "actions", "mask", "weight")


@dataclass
class TrainResult:
    """What :func:`train` produced.

    Attributes:
        checkpoint: the final checkpoint directory (model + training state).
        metrics: last training/validation figures (``train/loss``, ``val/loss``, ``val/prior_recon``,
            ``best_val_prior_recon``, ``samples_per_s``, ``wall_s``, ...).
        steps: optimisation steps done in total (including those before a resume).
    """

    checkpoint: Path
    metrics: dict[str, float] = field(default_factory=dict)
    steps: int = 0


class _ResumableSampler(torch.utils.data.Sampler):
    """A DistributedSampler that can skip the first ``skip`` indices of the current epoch (exact resume)."""

    def __init__(self, sampler: DistributedSampler) -> None:
        self.sampler = sampler
        self.skip = 0

    def set_epoch(self, epoch: int) -> None:
        self.sampler.set_epoch(epoch)

    def __iter__(self):  # noqa: ANN204 - an iterator of indices
        return iter(list(self.sampler)[self.skip :])

    def __len__(self) -> int:
        return len(self.sampler) - self.skip


class _CachedFeatures(Dataset):
    """In-memory items with precomputed image features instead of images."""

    def __init__(self, arrays: dict[str, torch.Tensor]) -> None:
        self.arrays = arrays

    def __len__(self) -> int:
        return len(self.arrays["state"])

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {k: v[i] for k, v in self.arrays.items()}


def split_items(episodes: np.ndarray, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Item indices of the training and validation splits, holding out whole episodes
    (:func:`teleskill.data.split.split_episodes`, the one episode split, on the episode ids of the items).

    Args:
        episodes: episode id of every item (N,).
        val_fraction: fraction of episodes held out (at least one when > 0 and there are >= 2 episodes).
        seed: seed of the random episode choice.
    """
    from teleskill.data.split import split_episodes

    _, val_ids = split_episodes([int(e) for e in np.unique(episodes)], val_fraction, seed)
    is_val = np.isin(episodes, np.asarray(val_ids, dtype=np.int64))
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def _open_dataset(data: Dataset | str | Path, cfg: TrainConfig, model: HSN) -> Dataset:
    """``data`` itself, or the :class:`teleskill.data.dataset.SkillDataset` of a repository directory."""
    if isinstance(data, Dataset):
        return data
    root = Path(data)
    if not (root / "catalog.sqlite").exists():
        raise DataError(
            f"repository {root} does not exist or has no catalog.sqlite; record demonstrations first "
            f"(e.g. `teleskill collect`), or rebuild the catalog of a folder of episode files with "
            f"`teleskill data check --reindex --repo {root}`"
        )
    from teleskill.data.dataset import SkillDataset, drop_failed
    from teleskill.data.repository import Repository

    with Repository(root, create=False) as repo:
        tasks = [None] if cfg.task == "all" else cfg.task.split("+")
        rows = [r for t in tasks for r in repo.episodes(task=t)
                if (not cfg.sources or r.source in cfg.sources) and (not cfg.rounds or r.round in cfg.rounds)]
        if cfg.skip_failed:
            rows = drop_failed(rows)
        if not rows:
            raise DataError(f"no episodes in {root} to train on for task={cfg.task} sources={cfg.sources} "
                            f"rounds={cfg.rounds}{' (failed ones left out: skip_failed)' if cfg.skip_failed else ''}; "
                            f"list them with `teleskill data ls`")
        ids = sorted(r.id for r in rows)[: cfg.max_episodes or None]
        privileged = None
        if model.cfg.observation == "privileged":
            from teleskill.skills.privileged import start_positions

            privileged = start_positions(repo, ids, cfg.sim)
    return SkillDataset(
        root,
        horizon=model.cfg.horizon,
        image_size=tuple(model.cfg.image_size),
        camera=cfg.camera,
        task=None if cfg.task == "all" or "+" in cfg.task else cfg.task,  # several: the episode ids select them
        sources=list(cfg.sources) or None,
        rounds=list(cfg.rounds) or None,
        correction_weight=cfg.correction_weight,
        cache_dir=Path(cfg.dataset_cache) if cfg.dataset_cache else root / "cache",
        exclude_actors=tuple(cfg.exclude_actors),
        privileged=privileged,
        episode_ids=ids or None,
        on_corrupt=cfg.on_corrupt,
        skip_failed=cfg.skip_failed,
        task_balance=cfg.task_balance,
    )


def _scan(
    dataset: Dataset, model: HSN | None, cfg: TrainConfig, device: torch.device
) -> tuple[dict[str, torch.Tensor], np.ndarray]:
    """One pass over the data: states, action chunks, masks, weights, episode ids and (when ``model`` is
    given) image features. Non-finite values are a DataError naming the item."""
    loader = DataLoader(dataset, batch_size=max(cfg.batch_size, 64), shuffle=False, num_workers=cfg.num_workers)
    parts: dict[str, list[torch.Tensor]] = {k: [] for k in (*KEYS, "feat")}
    episodes: list[np.ndarray] = []
    seen = 0
    for batch in loader:
        for k in KEYS:
            v = batch[k].float()
            if not torch.isfinite(v).all():
                bad = seen + int(torch.nonzero(~torch.isfinite(v.reshape(len(v), -1)).all(dim=1))[0])
                raise DataError(
                    f"item {bad} of the dataset has a non-finite {k!r}; run `teleskill data check` on the repository"
                )
            parts[k].append(v)
        episodes.append(batch["episode"].numpy().astype(np.int64))
        if model is not None:
            with torch.no_grad():
                parts["feat"].append(model.encode_image(batch["image"].to(device)).cpu())
        seen += len(batch["state"])
    if not seen:
        raise DataError("the dataset is empty: check the task/sources/rounds filters or record demonstrations")
    arrays = {k: torch.cat(v) for k, v in parts.items() if v}
    return arrays, np.concatenate(episodes)


def _oversample_corrections(dataset: Dataset, train_idx: np.ndarray, share: float) -> np.ndarray:
    """``train_idx`` with its correction windows repeated to about ``share`` of the items (``correction_share``)."""
    from teleskill.data.dataset import oversample_items

    flags_of = getattr(dataset, "correction_items", None)
    if flags_of is None:
        raise ConfigError(f"correction_share={share} needs a SkillDataset (it knows which windows are corrections)")
    flags = flags_of()[train_idx]
    out = oversample_items(train_idx, flags, share)
    _log.info("correction_share %.2f: %d correction windows of %d repeated to %d of %d items", share,
              int(flags.sum()), len(train_idx), len(out) - (len(train_idx) - int(flags.sum())), len(out))
    return out


def _set_stats(model: HSN, arrays: dict[str, torch.Tensor], idx: np.ndarray) -> None:
    """Normaliser statistics over the training items' real steps (each item's first action is real)."""
    s = arrays["state"][idx].double()
    a = arrays["actions"][idx][:, 0].double()
    model.normalizer.set_stats(s.mean(0), s.std(0, unbiased=False), a.mean(0), a.std(0, unbiased=False))


def _set_privileged_stats(model: HSN, dataset: Dataset, item_episodes: np.ndarray, states: torch.Tensor) -> None:
    """Standardisation of the privileged features over the training items."""
    from teleskill.skills.privileged import privileged_features

    priv = getattr(dataset, "privileged", None)
    if not priv:
        raise DataError("model.observation='privileged' needs a repository dataset with privileged observations")
    p = torch.as_tensor(np.stack([priv[int(e)] for e in item_episodes]), dtype=torch.float64)
    x = privileged_features(p, states.double())
    model.image_encoder.set_stats(x.mean(0), x.std(0, unbiased=False))


def _pretrain_encoder(model: HSN, dataset: Dataset, cfg: TrainConfig, progress: bool) -> Any:
    """Keyframe pretraining of a fresh image encoder before it is frozen (:mod:`teleskill.skills.encoder_pretrain`);
    held-out episodes are the training run's own validation episodes."""
    from teleskill.skills.encoder_pretrain import episode_mode, keyframe_targets, pretrain_encoder

    if not hasattr(dataset, "episode_arrays"):
        raise ConfigError("model.encoder_pretrain_steps needs a dataset of whole episodes (a repository)")
    eps = dataset.episode_arrays()
    ids = np.array([e[0] for e in eps], np.int64)
    item_eps = np.repeat(ids, [len(e[2]) for e in eps])
    val_ids = set(item_eps[split_items(item_eps, cfg.val_fraction, cfg.seed)[1]].tolist())
    offset = model.cfg.encoder_pretrain_target == "offset"
    rep = pretrain_encoder(model, [e[1] for e in eps], [keyframe_targets(e[2], e[3], offset=offset) for e in eps],
                           [int(i) in val_ids for i in ids], steps=model.cfg.encoder_pretrain_steps,
                           batch_size=cfg.batch_size, lr=cfg.lr, seed=cfg.seed, progress=progress,
                           groups=[episode_mode(e[2]) for e in eps] if model.cfg.encoder_pretrain_balance else None)
    if rep.val_error_m is not None:
        _log.info("encoder keyframe pretraining: held-out error %.1f mm (first frames %.1f mm; mean target %.1f mm), "
                  "%.0f s", 1e3 * rep.val_error_m, 1e3 * rep.val_error_first_m, 1e3 * rep.baseline_error_m, rep.wall_s)
    return rep


def with_camera_views(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with the model's ``views`` set from the camera name: a view set of n cameras ("wrist+front") makes the
    model see n views side by side, its image (h, n * w) for the single-view (h, w) of ``model.image_size``. A model
    already configured for n views is kept; any other mismatch is a ConfigError."""
    try:
        n = len(view_names(cfg.camera))
    except ValueError as e:
        raise ConfigError(f"camera: {e}") from e
    m = cfg.model
    if m.views == n or m.observation != "image":
        return cfg
    if m.views == 1:
        h, w = m.image_size
        _log.info("camera %s: %d views side by side, the model sees %dx%d px", cfg.camera, n, h, n * w)
        return replace(cfg, model=replace(m, views=n, image_size=(h, n * w)))
    raise ConfigError(f"camera {cfg.camera!r} has {n} view(s) but model.views={m.views}; leave model.views at 1 "
                      "(training sets it from the camera) or name as many cameras")


def _build_model(cfg: TrainConfig, init: Path | None, resume: Path | None) -> tuple[HSN, bool]:
    """The model to train and whether its normaliser is already set (from ``init``/``resume``)."""
    src = resume or init
    if src is None:
        return HSN(cfg.model), False
    model, _ = load_checkpoint(src)
    if init is not None and to_dict(model.cfg) != to_dict(cfg.model):
        # fine-tuning keeps the initial architecture; training-only switches follow this run's config
        # (``encoder_frozen``: an encoder trained end to end can go on frozen, with cached features; a frozen one
        # stays frozen)
        frozen = model.cfg.encoder_frozen or (cfg.model.encoder_frozen and model.cfg.observation == "image")
        model.cfg = replace(model.cfg, kl_weight=cfg.model.kl_weight, prior_loss=cfg.model.prior_loss,
                            history_noise_std=cfg.model.history_noise_std)
        model.set_encoder_frozen(frozen)
    return model, True


def _loader(ds: Dataset, ctx: D.DistContext, cfg: TrainConfig, shuffle: bool) -> tuple[DataLoader, _ResumableSampler]:
    if cfg.batch_size % ctx.world_size:
        raise ConfigError(f"batch_size={cfg.batch_size} must be divisible by the {ctx.world_size} DDP processes")
    sampler = _ResumableSampler(
        DistributedSampler(ds, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=shuffle, seed=cfg.seed)
    )
    cached = isinstance(ds, _CachedFeatures) or (isinstance(ds, Subset) and isinstance(ds.dataset, _CachedFeatures))
    loader = DataLoader(
        ds,
        batch_size=cfg.batch_size // ctx.world_size,
        sampler=sampler,
        num_workers=0 if cached else cfg.num_workers,
        pin_memory=ctx.device.type == "cuda",
        persistent_workers=cfg.num_workers > 0 and not cached,
        generator=torch.Generator().manual_seed(cfg.seed),  # keeps the global RNG untouched (exact resume)
    )
    return loader, sampler


def _inputs(batch: dict[str, torch.Tensor], model: HSN, augment: Augmenter | None, device: torch.device) -> dict:
    kw: dict[str, Any] = {k: batch[k].to(device, non_blocking=True).float() for k in KEYS}
    if "feat" in batch:
        kw["feat"] = batch["feat"].to(device, non_blocking=True)
    elif "priv" in batch:
        kw["priv"] = batch["priv"].to(device, non_blocking=True)
    else:
        img = model.preprocess(batch["image"].to(device, non_blocking=True))
        kw["image"] = augment(img) if augment is not None else img
    return kw


def _validate(ddp: torch.nn.Module, model: HSN, loader: DataLoader, ctx: D.DistContext) -> dict[str, float]:
    model.eval()
    sums: dict[str, float] | None = None  # the terms this model has ("mode" only with a mode head)
    n = 0
    with torch.no_grad():
        for batch in loader:
            kw = _inputs(batch, model, None, ctx.device)
            terms = model(**kw, sample=False)
            b = len(kw["state"])
            if sums is None:
                sums = {k: 0.0 for k in TERMS if k in terms}
            for k in sums:
                sums[k] += float(terms[k]) * b
            n += b
    model.train()
    sums = {**(sums if sums is not None else dict.fromkeys(TERMS, 0.0)), "_n": float(n)}  # no batch: zeros, as before
    tot = D.all_reduce_mean(sums, ctx)
    return {k: tot[k] / max(tot["_n"], 1.0) for k in sums if k != "_n"}


class _Log:
    """Rank-0 metrics sink: CSV, TensorBoard events and the progress bar."""

    def __init__(self, out: Path, enabled: bool, total: int, start: int, progress: bool) -> None:
        self.enabled = enabled
        self.bar = None
        if not enabled:
            return
        self.csv_path = out / "metrics.csv"
        new = not self.csv_path.exists()
        self.csv = open(self.csv_path, "a", newline="")  # kept open for the run; closed by close()
        self.writer = csv.DictWriter(self.csv, fieldnames=["step", "split", *TERMS, "lr", "samples_per_s", "wall_s"])
        if new:
            self.writer.writeheader()
        from tensorboardX import SummaryWriter

        self.events = SummaryWriter(str(out / "tb"))
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=start, desc="train HSN", unit="step", dynamic_ncols=True)

    def row(self, step: int, split: str, values: dict[str, float], **more: float) -> None:
        if not self.enabled:
            return
        self.writer.writerow({"step": step, "split": split, **{k: f"{v:.6g}" for k, v in {**values, **more}.items()}})
        self.csv.flush()
        for k, v in {**values, **more}.items():
            self.events.add_scalar(f"{split}/{k}", v, step)
        self.events.flush()
        if self.bar is not None:
            self.bar.set_postfix({f"{split[0]}_{k}": f"{v:.3g}" for k, v in values.items() if k in TERMS}, refresh=False)

    def tick(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def close(self) -> None:
        if self.enabled:
            self.csv.close()
            self.events.close()
            if self.bar is not None:
                self.bar.close()


def train(
    cfg: TrainConfig,
    dataset_or_repo: Dataset | str | Path,
    out_dir: str | Path,
    init: str | Path | None = None,
    resume: str | Path | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train (or fine-tune, or resume) an HSN.

    Args:
        cfg: the run configuration.
        dataset_or_repo: a torch Dataset with :class:`teleskill.data.dataset.SkillDataset` items, or a
            repository directory (opened with ``cfg.task``/``sources``/``rounds``/``correction_weight``).
        out_dir: output directory (see the module docstring).
        init: checkpoint to fine-tune from (new step count and optimiser; keeps its normaliser).
        resume: checkpoint of an interrupted run to continue (step count, optimiser state).
        progress: show a progress bar (rank 0).

    Returns:
        A :class:`TrainResult`. Under torchrun every rank returns it; only rank 0 wrote the files.
    """
    if init is not None and resume is not None:
        raise ConfigError("give either --init (fine-tune) or --resume (continue a run), not both")
    if cfg.lr_schedule not in LR_SCHEDULES:
        raise ConfigError(f"lr_schedule={cfg.lr_schedule!r}: choose one of {LR_SCHEDULES}")
    cfg = with_camera_views(cfg)
    ctx = D.init_distributed(cfg.device)
    try:
        return _train(cfg, dataset_or_repo, Path(out_dir), init and Path(init), resume and Path(resume), progress, ctx)
    finally:
        D.shutdown(ctx)


def _trained_on(dataset: Any, init: Path | None) -> dict:
    """``{"trained_on": fingerprints}`` of a repository-backed dataset's episodes (train and validation), with
    those of the ``init`` checkpoint a fine-tune starts from, so that the state kNN, RND and eps calibration fitted
    beside the checkpoint later draw on every episode the policy saw; empty for other datasets."""
    from teleskill.data.dataset import episode_fingerprints

    rows = getattr(dataset, "rows", None)
    if not rows:
        return {}
    before = trained_on(read_meta(init)) if init is not None else None
    return {"trained_on": sorted(set(episode_fingerprints(rows)) | set(before or []))}


def _train(
    cfg: TrainConfig,
    data: Dataset | str | Path,
    out: Path,
    init: Path | None,
    resume: Path | None,
    progress: bool,
    ctx: D.DistContext,
) -> TrainResult:
    t0 = time.perf_counter()
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    model, stats_set = _build_model(cfg, init, resume)
    model.to(ctx.device)
    dataset = _open_dataset(data, cfg, model)
    cache = model.cfg.encoder_frozen and cfg.cache_features
    pretrain = None
    # bf16 autocast for the encoder's training passes only: cached features, validation and the saved weights stay fp32
    autocast = torch.bfloat16 if resolve_precision(cfg.precision, ctx.device) == "bf16" else None
    if not stats_set and model.cfg.encoder_frozen and model.cfg.encoder_pretrain_steps and model.cfg.observation == "image":
        model.encoder_autocast = autocast
        try:
            pretrain = _pretrain_encoder(model, dataset, cfg, progress and ctx.is_main)
        finally:
            model.encoder_autocast = None
    model.eval()
    arrays, episodes = _scan(dataset, model if cache else None, cfg, ctx.device)
    train_idx, val_idx = split_items(episodes, cfg.val_fraction, cfg.seed)
    if not stats_set:
        _set_stats(model, arrays, train_idx)
        if model.cfg.observation == "privileged":
            _set_privileged_stats(model, dataset, episodes[train_idx], arrays["state"][train_idx])
    if cfg.correction_share > 0.0:  # after the statistics, which count every window once
        train_idx = _oversample_corrections(dataset, train_idx, cfg.correction_share)
    base: Dataset = _CachedFeatures(arrays) if cache else dataset
    train_ds, val_ds = Subset(base, train_idx.tolist()), Subset(base, val_idx.tolist())

    model.train()
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.RAdam(params, lr=cfg.lr)
    step, epoch, batch_i = 0, 0, 0
    torch.manual_seed(cfg.seed + 1_000_003 * ctx.rank)  # per-rank noise (augmentation, posterior samples)
    if resume is not None:
        state, rng = load_training_state(resume, opt)
        step, epoch, batch_i = int(state["step"]), int(state["epoch"]), int(state.get("batch", 0))
        if rng is not None and not ctx.distributed:
            torch.set_rng_state(rng)
        else:
            torch.manual_seed(cfg.seed + 1_000_003 * ctx.rank + 7_919 * step)
    ddp: torch.nn.Module = model
    if ctx.distributed:
        from torch.nn.parallel import DistributedDataParallel

        ddp = DistributedDataParallel(model, device_ids=[ctx.device.index] if ctx.device.type == "cuda" else None)
    loader, sampler = _loader(train_ds, ctx, cfg, shuffle=True)
    per_epoch = len(loader)
    if batch_i >= per_epoch:
        epoch, batch_i = epoch + 1, 0
    val_loader = _loader(val_ds, ctx, cfg, shuffle=False)[0] if len(val_ds) else None
    total = cfg.steps if cfg.steps > 0 else cfg.epochs * per_epoch
    if total <= 0:
        raise ConfigError("nothing to train: set steps > 0 or epochs > 0")
    augment = Augmenter(cfg.augment) if cfg.augment.enabled and not cache else None

    if ctx.is_main:
        out.mkdir(parents=True, exist_ok=True)
        (out / "train_config.toml").write_text(dump_toml(cfg))
    log = _Log(out, ctx.is_main, total, step, progress)
    extra_base = {
        "train_config": to_dict(cfg),
        "normalizer_source": "init" if init is not None else ("resume" if resume else "data"),
        "precision": "bf16" if autocast is not None else "fp32",
        "init": str(init) if init else "",
        "episodes": {"train": int(len(np.unique(episodes[train_idx]))), "val": int(len(np.unique(episodes[val_idx])))},
        # training windows per epoch (with ``correction_share``, the correction windows repeated) and validation ones
        "items": {"train": int(len(train_idx)), "unique_train": int(len(np.unique(train_idx))), "val": int(len(val_idx))},
        **({"encoder_pretrain": asdict(pretrain)} if pretrain is not None else {}),
        **_trained_on(dataset, init),
    }
    observation = observation_record(getattr(dataset, "camera", cfg.camera), cfg.task, model.cfg)
    metrics: dict[str, float] = {}
    best = math.inf
    acc = dict.fromkeys(TERMS[:4], 0.0)
    acc_n, samples, t_log = 0, 0, time.perf_counter()

    def save(d: Path, with_state: bool) -> None:
        if ctx.is_main:
            save_checkpoint(d, model, {**extra_base, "step": step, "epoch": epoch, "metrics": metrics}, observation)
            if with_state:
                save_training_state(d, opt, {"step": step, "epoch": epoch, "batch": batch_i}, torch.get_rng_state())

    def validate() -> None:
        nonlocal best
        if val_loader is None:
            return
        model.encoder_autocast = None
        v = _validate(ddp, model, val_loader, ctx)
        model.encoder_autocast = autocast
        metrics.update({f"val/{k}": x for k, x in v.items()})
        log.row(step, "val", v)
        if v["prior_recon"] < best:
            best = v["prior_recon"]
            metrics["best_val_prior_recon"] = best
            save(out / "best", with_state=False)

    model.encoder_autocast = autocast  # training passes only: validate() runs fp32, and the finally clears it
    try:
        while step < total:
            sampler.set_epoch(epoch)
            sampler.skip = batch_i * loader.batch_size
            for batch in loader:
                for group in opt.param_groups:
                    group["lr"] = learning_rate(cfg, step, total)
                kw = _inputs(batch, model, augment, ctx.device)
                terms = ddp(**kw, sample=cfg.posterior_sample)
                opt.zero_grad(set_to_none=True)
                terms["loss"].backward()
                gnorm = torch.nn.utils.clip_grad_norm_(params, float("inf"))
                if not torch.isfinite(gnorm):
                    raise TeleskillError(
                        f"training diverged at step {step} (non-finite loss or gradient): lower lr (now {cfg.lr}) "
                        "or check the data with `teleskill data check`; no checkpoint was written for this step"
                    )
                opt.step()
                step += 1
                batch_i += 1
                samples += len(kw["state"]) * ctx.world_size
                for k in acc:
                    acc[k] += float(terms[k].detach())
                acc_n += 1
                log.tick()
                if step % cfg.log_every == 0 or step == total:
                    mean = D.all_reduce_mean({k: v / acc_n for k, v in acc.items()}, ctx)
                    now = time.perf_counter()
                    rate = samples / max(now - t_log, 1e-9)
                    metrics.update({f"train/{k}": v for k, v in mean.items()})
                    metrics["samples_per_s"] = rate
                    log.row(step, "train", mean, lr=opt.param_groups[0]["lr"], samples_per_s=rate, wall_s=now - t0)
                    acc = dict.fromkeys(acc, 0.0)
                    acc_n, samples, t_log = 0, 0, now
                if cfg.val_every > 0 and step % cfg.val_every == 0 and step < total:
                    validate()
                if cfg.ckpt_every > 0 and step % cfg.ckpt_every == 0 and step < total:
                    save(out / "checkpoints" / f"step_{step:07d}", with_state=True)
                if step >= total:
                    break
            else:
                epoch, batch_i = epoch + 1, 0
        validate()
        metrics["wall_s"] = time.perf_counter() - t0
        save(out / "final", with_state=True)
        D.barrier(ctx)
    finally:
        model.encoder_autocast = None
        log.close()
    return TrainResult(checkpoint=out / "final", metrics=dict(metrics), steps=step)


LR_SCHEDULES = ("constant", "cosine")


def resolve_precision(precision: str, device: torch.device) -> str:
    """``TrainConfig.precision`` on ``device``: ``"auto"`` becomes ``"bf16"`` where the device computes bfloat16
    natively (CPU: AVX-512 BF16 or AMX; CUDA: ``torch.cuda.is_bf16_supported``), else ``"fp32"``."""
    if precision != "auto":
        return precision
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    if device.type == "cpu":
        native = getattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)() or \
            getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)()
        return "bf16" if native else "fp32"
    return "fp32"


def learning_rate(cfg: TrainConfig, step: int, total: int) -> float:
    """Learning rate of optimisation step ``step`` (0-based) of ``total``: ``cfg.lr``, or with ``"cosine"``
    ``lr_min + (lr - lr_min) * (1 + cos(pi * step / total)) / 2`` with ``lr_min = lr * lr_min_ratio``."""
    if cfg.lr_schedule == "constant" or total <= 1:
        return cfg.lr
    lo = cfg.lr * cfg.lr_min_ratio
    return lo + (cfg.lr - lo) * 0.5 * (1.0 + math.cos(math.pi * min(step, total) / total))


def describe_checkpoint(path: str | Path) -> dict[str, Any]:
    """Step, epoch and metrics recorded in a checkpoint's ``config.json`` (for the CLI and reports)."""
    extra = read_meta(path).get("extra", {})
    return {k: extra.get(k) for k in ("step", "epoch", "metrics", "normalizer_source", "init")}
