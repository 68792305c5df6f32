"""Training configuration: frozen dataclasses, one per component, loaded strictly from YAML.

Defaults are the STATrack paper's recipe: batch 32, AdamW, LR 6e-5, weight decay 1e-4,
300 epochs x 60,000 pairs, LR x0.1 after epoch 240, loss weights focal 1 / GIoU 2 / L1 5 /
similarity 0.5, adaptive MI weighting with lambda_base 0.1, beta 0.05, eta 10. What the paper
leaves open is a named field with our own default (lambda_max 0.2, ema_momentum 0.99,
mi_warmup_steps 100, the statistics network's form).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Mapping

import yaml

from tracker.config import ConfigError
from tracker.errors import yaml_problem


@dataclass(frozen=True)
class DatasetSpec:
    """One training source. kind: got10k | lasot | trackingnet | coco | otb | synthetic | rendered."""

    kind: str
    root: str | None = None
    weight: float = 1.0
    split: str | None = None  # GOT-10k split folder / COCO split name
    sequence_list: str | None = None  # GOT-10k: a file of sequence names (e.g. the vot-train split)
    sequences: tuple[str, ...] | None = None  # LaSOT / OTB: only these
    exclude: tuple[str, ...] = ()  # OTB: leave these out (validation)
    count: int = 1000  # synthetic / rendered: number of sequences
    first_seed: int = 0  # synthetic / rendered: seed of the first sequence
    frames: int = 60  # synthetic / rendered: frames per sequence
    near_distractor: float = 0.0  # synthetic: fraction of sequences with a look-alike beside the target


@dataclass(frozen=True)
class DataConfig:
    datasets: tuple[DatasetSpec, ...] = (DatasetSpec("got10k", "data/got10k"), DatasetSpec("lasot", "data/lasot"),
                                         DatasetSpec("coco", "data/coco"),
                                         DatasetSpec("trackingnet", "data/trackingnet"))
    samples_per_epoch: int = 60000
    max_gap: int = 200
    second_template: Literal["before", "after"] = "before"  # OSTrack causal / SpikeFET
    template_factor: float = 2.0
    search_factor: float = 4.0
    search_center_jitter: float = 3.0
    search_scale_jitter: float = 0.25
    template_center_jitter: float = 0.0
    template_scale_jitter: float = 0.0
    grayscale_prob: float = 0.05
    joint_flip_prob: float = 0.5
    image_flip_prob: float = 0.5
    brightness_jitter: float = 0.2
    # camera degradations (training/degrade.py), each drawn once per crop set (templates, search);
    # all off by default, and off they draw nothing, so older recipes sample as they did
    motion_blur_prob: float = 0.0
    motion_blur_max_px: int = 7
    jpeg_prob: float = 0.0
    jpeg_quality: tuple[int, int] = (30, 90)
    search_rotation_prob: float = 0.0
    search_rotation_deg: float = 8.0
    # hard negatives (training/distractors.py): with this probability a sample of a video dataset
    # of one of these kinds gets the target of another of its sequences pasted into the search
    # crop beside the target, its area the target's times a factor in distractor_paste_scale;
    # off by default, and off it draws nothing
    distractor_paste_prob: float = 0.0
    distractor_paste_scale: tuple[float, float] = (0.6, 1.6)
    distractor_paste_kinds: tuple[str, ...] = ("otb", "got10k", "lasot", "trackingnet")
    num_workers: int = 0

    def __post_init__(self) -> None:
        for name in ("grayscale_prob", "joint_flip_prob", "image_flip_prob", "motion_blur_prob", "jpeg_prob",
                     "search_rotation_prob", "distractor_paste_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability between 0 and 1, got {getattr(self, name)!r}")
        if self.motion_blur_max_px < 3:
            raise ValueError(f"motion_blur_max_px must be at least 3, got {self.motion_blur_max_px}")
        if len(self.jpeg_quality) != 2 or not all(1 <= q <= 100 for q in self.jpeg_quality):
            raise ValueError(f"jpeg_quality must be two qualities between 1 and 100, got {self.jpeg_quality!r}")
        if not 0.0 <= self.search_rotation_deg <= 45.0:
            raise ValueError(f"search_rotation_deg must be between 0 and 45, got {self.search_rotation_deg!r}")
        scale = self.distractor_paste_scale
        if len(scale) != 2 or not all(0.1 <= float(s) <= 10.0 for s in scale):
            raise ValueError(f"distractor_paste_scale must be two area factors between 0.1 and 10, got {scale!r}")


@dataclass(frozen=True)
class LossConfig:
    focal_weight: float = 1.0
    giou_weight: float = 2.0
    l1_weight: float = 5.0
    similarity_weight: float = 0.5
    mi: Literal["none", "fixed", "adaptive"] = "adaptive"
    lambda_base: float = 0.1
    beta: float = 0.05
    eta: float = 10.0
    lambda_max: float = 0.2
    ema_momentum: float = 0.99
    mi_warmup_steps: int = 100
    statistics_network: Literal["conv", "flat"] = "conv"
    statistics_hidden: int = 512


@dataclass(frozen=True)
class OptimConfig:
    batch_size: int = 32  # per process
    lr: float = 6e-5
    backbone_lr_scale: float = 1.0
    weight_decay: float = 1e-4
    epochs: int = 300
    lr_drop_epoch: int = 240
    lr_drop_factor: float = 0.1
    grad_clip: float = 0.1
    amp: bool = True  # mixed precision on CUDA (bf16 where supported, else fp16 with a grad scaler)
    cpu_bf16: bool = False  # bf16 autocast on CPU too (AMX/AVX-512 machines: about 2x faster steps)
    max_minutes: float | None = None  # stop cleanly after this much wall time (the steps done are recorded)
    max_steps: int | None = None  # stop early (smoke runs, benchmarks)
    # train through int8 power-of-two weight rounding (training/grid_qat.py) and export the
    # rounded model, which tracker.int8 runs exactly on int8 kernels
    weight_grid: bool = False
    # stochastic weight averaging (Izmailov et al. 2018, torch.optim.swa_utils): from this step on,
    # the equal-weight mean of the weights every `swa_every` steps is kept beside the training
    # weights, and model.pt holds that mean with BatchNorm statistics recomputed on
    # `swa_bn_batches` fresh training batches. None: model.pt holds the last weights.
    swa_start_step: int | None = None
    swa_every: int = 25
    swa_bn_batches: int = 40

    def __post_init__(self) -> None:
        if self.swa_start_step is not None and self.swa_start_step < 0:
            raise ValueError(f"swa_start_step must be >= 0, got {self.swa_start_step}")
        if self.swa_every < 1 or self.swa_bn_batches < 1:
            raise ValueError(f"swa_every and swa_bn_batches must be >= 1, got {self.swa_every}, "
                             f"{self.swa_bn_batches}")


@dataclass(frozen=True)
class ValidationConfig:
    """Tracking on held-out generated sequences while training: the same tracker and metrics as
    `statrack eval`, so a learning curve says whether more steps would help and `best.pt` keeps
    the best checkpoint. Off unless `every` > 0. The seeds must not be training seeds (checked
    when the trainer starts), and the benchmark seeds (5000-5029 by default) are better left out
    too, so that the figures reported on them are not the ones the choice was made with."""

    every: int = 0  # steps between validations (0: none); the last step is validated too
    first_seed: int = 6000
    count: int = 10
    frames: int = 60
    kind: Literal["synthetic", "rendered"] = "synthetic"


@dataclass(frozen=True)
class TrainConfig:
    model: str = "statrack"  # a named variant or a model-config YAML
    data: DataConfig = field(default_factory=DataConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    seed: int = 0
    # start from this checkpoint's weights (a fine-tune); the optimizer starts fresh
    init_from: str | None = None
    output_dir: str = "runs/train"
    checkpoint_every: int = 1000
    log_every: int = 10
    validation: ValidationConfig = field(default_factory=ValidationConfig)

    def to_dict(self) -> dict[str, Any]:
        return _plain(dataclasses.asdict(self))


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _build(cls: type, data: Any, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{where}: unknown keys {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(hints[name], value, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _convert(hint: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return _build(hint, value, where)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _convert(inner[0], value, where) if len(inner) == 1 else value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        item = args[0] if args else Any
        return tuple(_convert(item, v, f"{where}[{i}]") for i, v in enumerate(value))
    if origin is Literal:
        if value not in args:
            raise ConfigError(f"{where}: must be one of {', '.join(map(str, args))}, got {value!r}")
        return value
    if hint is float:
        # YAML 1.1 reads "1e-4" (no dot) as a string; accept any text float() accepts.
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        try:
            return float(value)
        except ValueError:
            raise ConfigError(f"{where}: expected a number, got {value!r}") from None
    if hint in (int, str, bool) and not isinstance(value, hint):
        raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
    return value


def _set_dotted(data: dict, dotted: str, value: Any) -> None:
    """Set `a.b.0.c` in nested dicts/lists; a number indexes a list (data.datasets.0.root)."""
    keys = dotted.split(".")
    node: Any = data
    for depth, key in enumerate(keys):
        last = depth == len(keys) - 1
        if isinstance(node, list):
            if not key.isdigit() or int(key) >= len(node):
                raise ConfigError(f"override {dotted}: {key} is not an index of a {len(node)}-item list")
            if last:
                node[int(key)] = value
            else:
                node = node[int(key)]
        elif isinstance(node, dict):
            if last:
                node[key] = value
            else:
                node = node.setdefault(key, {})
        else:
            raise ConfigError(f"override {dotted}: {keys[depth - 1]} is not a section")


def _merge(base: dict, override: dict) -> dict:
    """`override` laid over `base`: mappings merge key by key, anything else (lists included,
    so a derived config restates `data.datasets` whole) replaces."""
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _read_yaml(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """One config file with its `base:` chain resolved. An experiment config names the recipe it
    varies (`base: demo.yaml`, relative to its own folder) and states only what differs, so that
    the difference is what a reader sees. A key with dots (`data.datasets.0.weight: 2.5`) is set
    the way a command-line override is, after the merge, which is how one item of a list
    changes without restating the list."""
    if not path.is_file():
        raise ConfigError(f"training config not found: {path}"
                          + (f" (the base of {chain[-1]})" if chain else ""))
    resolved = path.resolve()
    if resolved in chain:
        raise ConfigError(f"{path}: base configs form a cycle: {' -> '.join(str(p) for p in (*chain, resolved))}")
    try:
        loaded = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {yaml_problem(exc)}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path} is not a text file (a YAML training config was expected)") from None
    if not isinstance(loaded, dict):
        raise ConfigError(f"{path}: the top level must be a mapping")
    base = loaded.pop("base", None)
    dotted = {key: loaded.pop(key) for key in [k for k in loaded if isinstance(k, str) and "." in k]}
    if base is not None:
        if not isinstance(base, str) or not base:
            raise ConfigError(f"{path}: base must be the path of another training config, got {base!r}")
        loaded = _merge(_read_yaml(path.parent / base, (*chain, resolved)), loaded)
    for key, value in dotted.items():
        try:
            _set_dotted(loaded, key, value)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    return loaded


def load_train_config(path: str | Path | None = None, overrides: list[str] | None = None) -> TrainConfig:
    """Read a YAML file (or the defaults), its `base:` configs first, and apply `key.sub=value`
    overrides (values parsed as YAML)."""
    data: dict[str, Any] = {}
    if path is not None:
        path = Path(path)
        data = _read_yaml(path)
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like section.key=value")
        key, raw = item.split("=", 1)
        _set_dotted(data, key.strip(), yaml.safe_load(raw))
    return _build(TrainConfig, data, str(path) if path else "config")
