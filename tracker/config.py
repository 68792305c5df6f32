"""Model configuration for STATrack: one frozen dataclass, named variants, strict loading.

Every variant (the paper's STATrack and STATrack-S, the small test and demo models) is the
same code with a different `ModelConfig`; a checkpoint stores the config so that the file
alone rebuilds the network (how the parts compose is in model.py). A config with unknown keys
is refused.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

from .errors import StatrackError, yaml_problem

STRIDE = 16  # final feature stride of E-SpikeFormer (downsample4 changes channels only, at stride 1)


class ConfigError(StatrackError, ValueError):
    """A model configuration that cannot build a consistent network."""


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of one STATrack variant.

    embed_dims: E-SpikeFormer widths [e0, e1, e2, e3]; the stem outputs e0/2 (SDT-V3's stage layout).
    head_channels: the four spiking conv widths of each centre-head branch (SpikeFET: 256, 128, 64, 32).
    spike_levels: D = T, the integer range of the SFA neuron and the number of binary spike steps.
    template_size / search_size: crop sizes in pixels; the RPM canvas needs search = 2 x template.
    rpm_inference_placement: placement index used in eval mode (0 = templates right). A fixed
        placement is our choice, so that inference is deterministic; SpikeFET draws one per frame.
    """

    name: str = "custom"
    embed_dims: tuple[int, int, int, int] = (48, 96, 192, 240)
    num_heads: int = 8
    spike_levels: int = 4
    template_size: int = 128
    search_size: int = 256
    head_channels: tuple[int, ...] = (256, 128, 64, 32)
    num_type_embeddings: int = 3
    rpm_inference_placement: int = 0
    rpm_random_orientation: bool = True

    def __post_init__(self) -> None:
        # Lists arrive from YAML/JSON; store tuples so the config stays hashable and frozen.
        object.__setattr__(self, "embed_dims", tuple(int(v) for v in self.embed_dims))
        object.__setattr__(self, "head_channels", tuple(int(v) for v in self.head_channels))
        self.validate()

    def validate(self) -> None:
        if len(self.embed_dims) != 4 or min(self.embed_dims) <= 0:
            raise ConfigError(f"embed_dims must be four positive widths, got {self.embed_dims}")
        if self.embed_dims[0] % 2:
            raise ConfigError(f"embed_dims[0] must be even (the stem outputs e0/2), got {self.embed_dims[0]}")
        for stage, width in (("e2", self.embed_dims[2]), ("e3", self.embed_dims[3])):
            if width % self.num_heads:
                raise ConfigError(f"{stage}={width} is not divisible by num_heads={self.num_heads}")
        if self.spike_levels < 1:
            raise ConfigError(f"spike_levels must be >= 1, got {self.spike_levels}")
        if self.template_size <= 0 or self.template_size % STRIDE:
            raise ConfigError(f"template_size must be a positive multiple of {STRIDE}, got {self.template_size}")
        if self.search_size != 2 * self.template_size:
            raise ConfigError(
                f"search_size must be twice template_size for the RPM canvas, got {self.search_size} "
                f"and {self.template_size}"
            )
        if not self.head_channels or min(self.head_channels) <= 0:
            raise ConfigError(f"head_channels must be positive widths, got {self.head_channels}")
        if self.num_type_embeddings < 3:
            raise ConfigError("num_type_embeddings must be >= 3 (search, template 1, template 2)")
        if self.rpm_inference_placement not in (0, 1, 2, 3):
            raise ConfigError(f"rpm_inference_placement must be 0..3, got {self.rpm_inference_placement}")

    @property
    def search_feat(self) -> int:
        """Side of the search feature map (16 for a 256 crop)."""
        return self.search_size // STRIDE

    @property
    def template_feat(self) -> int:
        return self.template_size // STRIDE

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["embed_dims"] = list(self.embed_dims)
        data["head_channels"] = list(self.head_channels)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ModelConfig":
        """Build from a mapping, rejecting unknown keys so a typo never passes silently."""
        if not isinstance(data, Mapping):
            raise ConfigError(f"model config must be a mapping, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"unknown model config keys: {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        try:
            return cls(**dict(data))
        except TypeError as exc:
            raise ConfigError(f"bad model config: {exc}") from exc


# Named variants: STATrack on E-SpikeFormer-10M, STATrack-S on E-SpikeFormer-5.1M (12.6M and 7.4M
# parameters in all, as the paper reports). Widths are E-SpikeFormer's; the head is SpikeFET's.
_NAMED: dict[str, ModelConfig] = {
    "statrack": ModelConfig(name="statrack", embed_dims=(48, 96, 192, 240)),
    "statrack_s": ModelConfig(name="statrack_s", embed_dims=(32, 64, 128, 192)),
    # Small variants: same code, narrow widths and 64/128 inputs; for tests and the shipped demo model.
    "statrack_tiny": ModelConfig(
        name="statrack_tiny", embed_dims=(16, 32, 48, 64), template_size=64, search_size=128,
        head_channels=(64, 32, 16, 16),
    ),
    "statrack_demo": ModelConfig(
        name="statrack_demo", embed_dims=(24, 48, 96, 128), template_size=64, search_size=128,
        head_channels=(128, 64, 32, 32),
    ),
}


def load_model_config(path: str | Path) -> ModelConfig:
    """A `ModelConfig` from a YAML file: either the fields themselves or under a `model:` key.

    `base: NAME` starts from a named variant and overrides only the fields given.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"model config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path} is not valid YAML: {yaml_problem(exc)}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path} is not a text file (a YAML model config was expected)") from None
    if isinstance(data, Mapping) and set(data) == {"model"}:
        data = data["model"]
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path} must hold a mapping of model config fields")
    data = dict(data)
    base = data.pop("base", None)
    try:
        return get_config(str(base), **data) if base else ModelConfig.from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def named_configs() -> list[str]:
    return sorted(_NAMED)


def get_config(name: str, **overrides: Any) -> ModelConfig:
    """A named variant, optionally with fields replaced (e.g. `template_size=96`)."""
    try:
        base = _NAMED[name]
    except KeyError:
        raise ConfigError(f"unknown model {name!r}; choose one of {', '.join(named_configs())}") from None
    if not overrides:
        return base
    data = base.to_dict()
    data.update(overrides)
    return ModelConfig.from_dict(data)

