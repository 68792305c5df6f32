"""The training loop: dataset -> sampler -> processing -> actor -> AdamW, with checkpoint and
exact resume, DistributedDataParallel under `torchrun`, AMP on CUDA, a progress bar and a
CSV metrics log. The trainer knows the actor's interface, not the model's insides.

Exact resume: every sample is a function of (seed, global index), the step's indices follow
from the step number, and the checkpoint carries model, statistics network, optimizer, ADW
state and the torch RNG (RPM placements), so a resumed CPU run reproduces the losses of an
uninterrupted one.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import logging
import os
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch import nn
from torch.optim.swa_utils import AveragedModel, update_bn
from torch.utils.data import DataLoader
from tqdm import tqdm

from tracker.checkpoint import CheckpointError, load_checkpoint, read_checkpoint, save_checkpoint
from tracker.config import ModelConfig, get_config, load_model_config, named_configs
from tracker.model import STATrack

from .actor import STATrackActor, finite_or_raise
from .grid_qat import exported_on_grid, grid_weights
from .amim import AdaptiveMIWeight
from .config import DatasetSpec, TrainConfig
from .datasets.registry import build_dataset
from .processing import Processing
from .sampler import PairDataset, PairSampler, StepBatchSampler
from .validation import VALIDATION_FIELDS, check_held_out, validate, validation_sequences_checked

log = logging.getLogger(__name__)

METRIC_FIELDS = ["step", "epoch", "lr", "loss", "focal", "giou", "l1", "sim", "iou", "lambda_mi", "mi_estimate",
                 "pairs_per_s"]


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed() -> DistInfo:
    """Join the process group when started by torchrun (WORLD_SIZE > 1); gloo on CPU, NCCL on GPUs."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if torch.cuda.is_available() else "gloo")
    return DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))


def resolve_model_config(spec: str) -> ModelConfig:
    if spec in named_configs():
        return get_config(spec)
    return load_model_config(spec)


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def data_label(spec: DatasetSpec) -> str:
    """How a checkpoint's metadata names one training source, e.g. 'synthetic:4000x1.0 near 0.5'
    or 'otb:../sot-trainx1.5 without a,b'. The held-out sequences are part of the name: two
    checkpoints trained on the same root with different splits must not read alike."""
    label = f"{spec.kind}:{spec.root or spec.count}x{spec.weight}"
    if spec.near_distractor:
        label += f" near {spec.near_distractor}"
    if spec.sequences is not None:
        label += " only " + ",".join(spec.sequences)
    if spec.exclude:
        label += " without " + ",".join(spec.exclude)
    return label


def _val_label(cfg: TrainConfig) -> dict[str, str]:
    v = cfg.validation
    return {"data": f"{v.kind} seeds {v.first_seed}-{v.first_seed + v.count - 1}, {v.frames} frames"}


def weights_digest(module: torch.nn.Module) -> str:
    """sha256 of the trainable parameters. BatchNorm running statistics are left out: under DDP
    each rank updates them from its own batch (rank 0's are the ones saved)."""
    digest = hashlib.sha256()
    for name, tensor in sorted(module.named_parameters()):
        digest.update(name.encode())
        digest.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return digest.hexdigest()


class Trainer:
    def __init__(self, cfg: TrainConfig, device: str | None = None) -> None:
        self.cfg = cfg
        self.dist = init_distributed()
        if device is None:
            device = f"cuda:{self.dist.local_rank}" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        torch.manual_seed(cfg.seed)  # same initial weights on every rank
        self.model_config = resolve_model_config(cfg.model)
        self.model = STATrack(self.model_config)
        self.init_meta: dict[str, Any] | None = None
        if cfg.init_from:
            self._init_from(cfg.init_from)
        self.actor = STATrackActor(self.model, cfg.loss).to(self.device)
        self.mi_weight = AdaptiveMIWeight(cfg.loss)
        self.optimizer = self._optimizer()
        o = cfg.optim
        self.steps_per_epoch = max(cfg.data.samples_per_epoch // (o.batch_size * self.dist.world_size), 1)
        total = o.epochs * self.steps_per_epoch
        self.total_steps = min(total, o.max_steps) if o.max_steps else total
        self.drop_step = o.lr_drop_epoch * self.steps_per_epoch
        self.step = 0
        # the running mean of the weights (optim.swa_start_step); buffers are recomputed at the end
        self.swa: AveragedModel | None = AveragedModel(self.model) if o.swa_start_step is not None else None
        self._val_sequences = None  # rank 0 only
        if cfg.validation.every:
            check_held_out(cfg)
            if self.dist.main:
                self._val_sequences = validation_sequences_checked(cfg.validation)
        self._best_auc = float("-inf")
        self._validated_step = -1
        self.commit = git_commit()  # the code that trains, not whatever is checked out when it ends
        self.curves: Path | None = None  # curves.png once this run has drawn it
        self.output = Path(cfg.output_dir)
        on_cpu = self.device.type == "cpu"
        self.use_amp = (o.amp and self.device.type == "cuda") or (o.cpu_bf16 and on_cpu)
        self.amp_dtype = torch.bfloat16 if on_cpu or (self.use_amp and torch.cuda.is_bf16_supported()) \
            else torch.float16
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.use_amp and self.amp_dtype == torch.float16)
        self.train_module: torch.nn.Module = self.actor
        if self.dist.world_size > 1:
            self.train_module = torch.nn.parallel.DistributedDataParallel(
                self.actor, device_ids=[self.device.index] if self.device.type == "cuda" else None)

    # -- set-up ------------------------------------------------------------------------------
    def _optimizer(self) -> torch.optim.Optimizer:
        o = self.cfg.optim
        backbone = [p for n, p in self.actor.named_parameters() if n.startswith("model.backbone.")]
        rest = [p for n, p in self.actor.named_parameters() if not n.startswith("model.backbone.")]
        groups = [{"params": backbone, "lr": o.lr * o.backbone_lr_scale, "base_lr": o.lr * o.backbone_lr_scale},
                  {"params": rest, "lr": o.lr, "base_lr": o.lr}]
        return torch.optim.AdamW(groups, lr=o.lr, weight_decay=o.weight_decay)

    def _loader(self, start_step: int, stop_step: int | None = None) -> DataLoader:
        """Training batches for steps start..stop-1 (stop: the run's end). Steps past the run's end
        are fresh samples of the same stream: what BatchNorm statistics are recomputed on."""
        cfg = self.cfg
        datasets = [build_dataset(spec) for spec in cfg.data.datasets]
        sampler = PairSampler(datasets, [spec.weight for spec in cfg.data.datasets], cfg.data)
        processing = Processing(cfg.data, self.model_config.template_size, self.model_config.search_size)
        pairs = PairDataset(sampler, processing, cfg.seed, cfg.data.samples_per_epoch)
        stop = self.total_steps if stop_step is None else stop_step
        batches = StepBatchSampler(start_step, stop, cfg.optim.batch_size, self.dist.rank,
                                   self.dist.world_size)
        return DataLoader(pairs, batch_sampler=batches, num_workers=cfg.data.num_workers,
                          generator=torch.Generator(), pin_memory=self.device.type == "cuda")

    def _init_from(self, path: str) -> None:
        """Weights (and BatchNorm statistics) of a checkpoint of the same model config."""
        initial, meta = load_checkpoint(path, expect=self.model_config)
        self.model.load_state_dict(initial.state_dict())
        # the parent's own recipe and parent, so that a chain of stages can be retraced (and each
        # stage rerun with `statrack train`) from the last checkpoint alone
        self.init_meta = {"path": path, "steps": meta.get("steps"), "commit": meta.get("commit"),
                          "data": meta.get("data"), "seed": meta.get("seed"),
                          "train_config": meta.get("train_config"),
                          "initialised_from": meta.get("initialised_from")}
        log.info("initialised from %s (%s steps, commit %s)", path, meta.get("steps"), meta.get("commit"))

    def _lr_factor(self, step: int) -> float:
        return self.cfg.optim.lr_drop_factor if step >= self.drop_step else 1.0

    def _mi_weight(self, giou: torch.Tensor) -> float:
        value = giou.float()
        if self.dist.world_size > 1:  # every rank uses the same lambda
            value = value.clone()
            dist.all_reduce(value)
            value /= self.dist.world_size
        return self.mi_weight(float(value))

    # -- checkpoints -------------------------------------------------------------------------
    def _metadata(self) -> dict[str, Any]:
        return {"name": self.model_config.name, "train_config": self.cfg.to_dict(), "seed": self.cfg.seed,
                "steps": self.step, "data": [data_label(d) for d in self.cfg.data.datasets],
                "commit": self.commit, "world_size": self.dist.world_size,
                "initialised_from": self.init_meta, "weight_grid": self.cfg.optim.weight_grid,
                "swa": self._swa_label()}

    def _swa_label(self) -> dict[str, int] | None:
        if self.swa is None:
            return None
        o = self.cfg.optim
        return {"start_step": o.swa_start_step, "every": o.swa_every, "averaged": int(self.swa.n_averaged),
                "bn_batches": o.swa_bn_batches}

    def save(self, path: Path) -> Path:
        extra = {"step": self.step, "optimizer": self.optimizer.state_dict(), "adw": self.mi_weight.state_dict(),
                 "torch_rng": torch.get_rng_state(),
                 "stat_net": self.actor.stat_net.state_dict() if self.actor.stat_net is not None else None,
                 "scaler": self.scaler.state_dict(),
                 "swa": self.swa.state_dict() if self.swa is not None else None}
        return save_checkpoint(path, self.model, self._metadata(), extra=extra)

    def load(self, path: str | Path) -> None:
        payload = read_checkpoint(path, map_location=self.device)
        state = payload.get("training")
        if state is None:
            raise CheckpointError(f"{path} holds no training state (a slim model file?); resume from last.pt")
        if payload["config"] != self.model_config.to_dict():
            raise CheckpointError(f"{path} was trained with another model config: {payload['config']['name']}")
        self.model.load_state_dict(payload["state_dict"])
        if self.actor.stat_net is not None:
            if state["stat_net"] is None:
                raise CheckpointError(f"{path} has no statistics network but loss.mi={self.cfg.loss.mi}")
            self.actor.stat_net.load_state_dict(state["stat_net"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.mi_weight.load_state_dict(state["adw"])
        torch.set_rng_state(state["torch_rng"].cpu())
        self.scaler.load_state_dict(state["scaler"])
        self.step = int(state["step"])
        if self.swa is not None:
            if state.get("swa") is not None:
                self.swa.load_state_dict(state["swa"])
            elif self.step > self.cfg.optim.swa_start_step:
                raise CheckpointError(f"{path} is at step {self.step}, past optim.swa_start_step="
                                      f"{self.cfg.optim.swa_start_step}, but holds no weight average: "
                                      "it was trained without SWA")
        log.info("resumed from %s at step %d", path, self.step)

    # -- loop --------------------------------------------------------------------------------
    def fit(self, resume: str | Path | None = None) -> Path | None:
        """Train to `total_steps`; returns the final slim model file (rank 0) or None."""
        if resume:
            self.load(resume)
        self.output.mkdir(parents=True, exist_ok=True)
        if self.dist.main:
            if resume:
                self._resume_validation()
            else:  # a fresh run: an earlier run's validation in this folder is not this one's
                for stale in ("validation.csv", "best.pt", "curves.png"):
                    (self.output / stale).unlink(missing_ok=True)
        metrics_path = self.output / "metrics.csv"
        writer = None
        if self.dist.main:
            new = not metrics_path.exists() or not resume
            metrics_file = open(metrics_path, "w" if new else "a", newline="")
            writer = csv.DictWriter(metrics_file, fieldnames=METRIC_FIELDS, extrasaction="ignore")
            if new:
                writer.writeheader()
        self.actor.train()
        loader = self._loader(self.step)
        bar = tqdm(total=self.total_steps, initial=self.step, desc="train", unit="step", disable=not self.dist.main,
                   dynamic_ncols=True)
        pairs_per_step = self.cfg.optim.batch_size * self.dist.world_size
        last_time = started = time.perf_counter()
        budget_s = self.cfg.optim.max_minutes * 60.0 if self.cfg.optim.max_minutes else None
        try:
            for batch in loader:
                stats = self._train_step(batch)
                self.step += 1
                if self._swa_due():
                    self.swa.update_parameters(self.model)
                now = time.perf_counter()
                stats["pairs_per_s"] = pairs_per_step / max(now - last_time, 1e-9)
                last_time = now
                bar.update(1)
                bar.set_postfix(loss=f"{stats['loss']:.3f}", iou=f"{stats['iou']:.2f}",
                                lam=f"{stats['lambda_mi']:.3f}", pairs_s=f"{stats['pairs_per_s']:.1f}")
                if writer is not None and (self.step % self.cfg.log_every == 0 or self.step == self.total_steps):
                    writer.writerow({"step": self.step, "epoch": self.step / self.steps_per_epoch,
                                     "lr": self.optimizer.param_groups[1]["lr"], **stats})
                    metrics_file.flush()
                if self.dist.main and self.step % self.cfg.checkpoint_every == 0:
                    self.save(self.output / "last.pt")
                final_averaged = self.swa is not None and self.step == self.total_steps
                if self.cfg.validation.every and self.step % self.cfg.validation.every == 0 and not final_averaged:
                    self._validate()
                    last_time = time.perf_counter()  # the next step's pairs/s leaves validation out
                if budget_s is not None and self._out_of_time(now - started, budget_s):
                    log.warning("optim.max_minutes=%g reached: stopping at step %d of %d",
                                self.cfg.optim.max_minutes, self.step, self.total_steps)
                    break
        finally:
            bar.close()
            if writer is not None:
                metrics_file.close()
        (self.output / f"weights_rank{self.dist.rank}.sha256").write_text(weights_digest(self.model) + "\n")
        if not self.dist.main:
            return None
        self.save(self.output / "last.pt")
        weights = self._averaged_weights()
        exported = exported_on_grid(weights) if self.cfg.optim.weight_grid else weights
        final = save_checkpoint(self.output / "model.pt", exported, self._metadata())
        log.info("wrote %s (%d steps%s)", final, self.step,
                 f", the mean of {int(self.swa.n_averaged)} weight snapshots" if weights is not self.model else "")
        if self.cfg.validation.every and (self._validated_step != self.step or weights is not self.model):
            self._validate(weights)  # the final weights are always scored, once they are safe on disk
        self._plot_curves()
        return final

    def _plot_curves(self) -> None:
        """curves.png beside metrics.csv; a plot that cannot be drawn costs a warning, not the run."""
        from .plots import training_curves_plot

        try:
            path = training_curves_plot(self.output / "metrics.csv", self.output / "validation.csv",
                                        self.output / "curves.png")
        except Exception as exc:  # noqa: BLE001 - the checkpoints are written; the plot is a convenience
            log.warning("no training curves plot: %s: %s", type(exc).__name__, exc)
            return
        self.curves = path
        log.info("wrote %s", path)

    def _resume_validation(self) -> None:
        """Keep the validation rows up to the resumed step (later ones are redone) and their best."""
        path = self.output / "validation.csv"
        if not path.exists():
            return
        with open(path, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= self.step]
        with open(path, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=VALIDATION_FIELDS)
            writer.writeheader()
            writer.writerows(rows)
        if rows:
            self._best_auc = max(float(r["auc"]) for r in rows)
            self._validated_step = int(rows[-1]["step"])
        best = self.output / "best.pt"
        if best.exists() and (saved := read_checkpoint(best)["metadata"].get("steps", 0)) > self.step:
            best.unlink()  # from a step that is redone: the next validation writes a new one
            self._best_auc = float("-inf")
            log.warning("best.pt was from step %d, after the resumed step %d: removed; the next validation "
                        "writes a new one", saved, self.step)

    def _swa_due(self) -> bool:
        start = self.cfg.optim.swa_start_step
        return self.swa is not None and self.step >= start and (self.step - start) % self.cfg.optim.swa_every == 0

    def _averaged_weights(self) -> nn.Module:
        """What model.pt holds: the training weights, or with SWA their running mean with BatchNorm
        statistics recomputed for it (the running statistics belong to the last weights, not the
        mean). A run stopped before any snapshot keeps its last weights, with a warning."""
        if self.swa is None:
            return self.model
        if int(self.swa.n_averaged) == 0:
            log.warning("no weights were averaged: the run stopped at step %d, before optim.swa_start_step=%d; "
                        "model.pt holds the last weights", self.step, self.cfg.optim.swa_start_step)
            return self.model
        averaged = copy.deepcopy(self.swa.module)
        batches = self.cfg.optim.swa_bn_batches
        log.info("recomputing BatchNorm statistics of the averaged weights on %d training batches", batches)
        rng = torch.get_rng_state()  # RPM placements draw from it; last.pt's stream must stay as saved
        try:
            update_bn(self._loader(self.total_steps, self.total_steps + batches),
                      _CropsForward(averaged, self.device, self.amp_dtype, self.use_amp, self.cfg.optim.weight_grid))
        finally:
            torch.set_rng_state(rng)
        return averaged

    def _validate(self, weights: nn.Module | None = None) -> None:
        """Score a copy of the current weights (on the grid when training through it: what model.pt
        would hold) on the held-out sequences, on rank 0; the others wait at the next gradient
        all-reduce. The training model is not touched, so a run with validation trains exactly
        like one without. A failure is logged and ends validation for the run; it must not cost
        the training."""
        self._validated_step = self.step
        if not self.dist.main or self._val_sequences is None:
            return
        weights = self.model if weights is None else weights
        snapshot = exported_on_grid(weights) if self.cfg.optim.weight_grid else copy.deepcopy(weights)
        rng = torch.get_rng_state()  # validation must not move the training stream (RPM orientations draw from it)
        try:
            result = validate(snapshot, self._val_sequences, device=self.device)
            improved = result.auc > self._best_auc
            if improved:
                self._best_auc = result.auc
                save_checkpoint(self.output / "best.pt", snapshot,
                                {**self._metadata(), "validation": {**result.row(self.step), **_val_label(self.cfg)}})
            path = self.output / "validation.csv"
            new = not path.exists()
            with open(path, "a", newline="") as fh:
                writer = csv.DictWriter(fh, fieldnames=VALIDATION_FIELDS)
                if new:
                    writer.writeheader()
                writer.writerow(result.row(self.step))
        except Exception as exc:  # noqa: BLE001 - any failure here must leave the training running
            log.error("validation at step %d failed (%s: %s); training goes on without validation",
                      self.step, type(exc).__name__, exc)
            self._val_sequences = None
            return
        finally:
            torch.set_rng_state(rng)
        log.info("validation at step %d: AUC %.1f, precision %.1f on %d %s sequences (%.0f s)%s", self.step,
                 100 * result.auc, 100 * result.precision, result.sequences, self.cfg.validation.kind,
                 result.seconds, "; new best.pt" if improved else "")

    def _out_of_time(self, elapsed_s: float, budget_s: float) -> bool:
        """Every rank stops at the same step: rank 0's clock decides."""
        over = torch.tensor([1.0 if elapsed_s >= budget_s else 0.0])
        if self.dist.world_size > 1:
            dist.broadcast(over, src=0)
        return bool(over.item())

    def _train_step(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        factor = self._lr_factor(self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = group["base_lr"] * factor
        batch = {k: v.to(self.device, non_blocking=True) for k, v in batch.items()}
        with grid_weights(self.model, self.cfg.optim.weight_grid):
            with torch.autocast(self.device.type, dtype=self.amp_dtype, enabled=self.use_amp):
                loss, stats = self.train_module(batch, self._mi_weight)
            finite_or_raise(loss, self.step)
            self.optimizer.zero_grad(set_to_none=True)
            self.scaler.scale(loss).backward()
        if self.cfg.optim.grad_clip > 0:
            self.scaler.unscale_(self.optimizer)
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), self.cfg.optim.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        stats.setdefault("mi_estimate", float("nan"))
        return stats


class _CropsForward(nn.Module):
    """`update_bn` calls model(batch) on each batch of its loader: this runs the network on a
    training batch's three crops as a training step does (device, autocast, grid rounding), so the
    recomputed BatchNorm statistics are those the exported weights see."""

    def __init__(self, model: STATrack, device: torch.device, dtype: torch.dtype, autocast: bool,
                 weight_grid: bool) -> None:
        super().__init__()
        self.model, self.device, self.dtype, self.autocast, self.weight_grid = \
            model, device, dtype, autocast, weight_grid

    def forward(self, batch: dict[str, torch.Tensor]) -> None:
        crops = [batch[k].to(self.device) for k in ("template1", "template2", "search")]
        with grid_weights(self.model, self.weight_grid):
            with torch.autocast(self.device.type, dtype=self.dtype, enabled=self.autocast):
                self.model(*crops)
