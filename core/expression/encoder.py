"""The expression encoder of Sec. 5.1: keypoint features -> 32-d identity-free code.

Encoder: dense 64-48-32 with ReLU, then a linear layer to the 32-d code. Decoder:
dense 32-48-64 with ReLU on ``[code, one-hot identity]``, then a linear layer back to
the input size. Trained with eq. 5 (``core.encoder_train``): the code of expression i on
identity a, decoded for identity b, must give expression i on identity b, so the code
keeps the expression and drops the identity.

Three models are trained together: ``full`` (face region), ``upper`` (both eye-and-brow
regions) and ``lower`` (mouth region), see ``core.regions.HALF_REGIONS``.

Checkpoint (one file for the three models): ``torch.save`` of a plain dict
``{"format": "fpc-expression-encoder", "version": 2, "config": {...}, "models": {name:
state_dict}, "stats": {name: {"mean", "scale"}}, "extra": {...}, "checksum": "sha256:..."}``;
read back with ``torch.load(weights_only=True)`` and refused unless the checksum, the
config and every tensor's shape match and the values are finite.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..common.fileio import FormatError, damaged, load_torch, save_torch
from ..common.regions import HALF_REGIONS
from .features import FeatureError, Features, flatten_features

ENCODER_FORMAT = "fpc-expression-encoder"
ENCODER_VERSION = 2  # 2: checksum
ENCODER_FIX = "train it again with `fpc train-expression`"
CODE_DIM = 32
ENCODER_HIDDEN = (64, 48, 32)
DECODER_HIDDEN = (32, 48, 64)
MODEL_NAMES = ("full", "upper", "lower")


def mlp(sizes: list[int]) -> nn.Sequential:
    """Linear layers through ``sizes`` with ReLU between them (none after the last)."""
    layers: list[nn.Module] = []
    for k in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[k], sizes[k + 1]))
        if k < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class ExpressionEncoder(nn.Module):
    """One encoder/decoder pair for an input of ``input_dim`` values and ``identities`` rigs."""

    def __init__(self, input_dim: int, identities: int, code_dim: int = CODE_DIM) -> None:
        super().__init__()
        self.input_dim = input_dim
        self.identities = identities
        self.code_dim = code_dim
        self.encoder = mlp([input_dim, *ENCODER_HIDDEN, code_dim])
        self.decoder = mlp([code_dim + identities, *DECODER_HIDDEN, input_dim])

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, input_dim)`` normalised features -> ``(B, code_dim)`` codes."""
        return self.encoder(x)

    def decode(self, code: torch.Tensor, identity: torch.Tensor) -> torch.Tensor:
        """Codes ``(B, code_dim)`` and identity indices ``(B,)`` -> features ``(B, input_dim)``."""
        onehot = nn.functional.one_hot(identity.long(), self.identities).to(code.dtype)
        return self.decoder(torch.cat([code, onehot], dim=1))

    def forward(self, x: torch.Tensor, identity: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(x), identity)


def expression_loss(decoded: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 5: squared error between the decoding for identity b and expression i on b.

    Averaged over batch and feature dimensions (eq. 5's sum up to a constant factor,
    which Adam's update ignores).
    """
    return ((decoded - target) ** 2).mean()


@dataclass
class EncoderConfig:
    """What a checkpoint needs to rebuild its models and feed them the same input."""

    identities: int
    input_dims: dict[str, int]
    regions: dict[str, list[str]] = field(
        default_factory=lambda: {k: list(v) for k, v in HALF_REGIONS.items()}
    )
    code_dim: int = CODE_DIM
    features: str = "exact"
    image_size: int = 256
    motion_model: str = ""
    # How a sequence's features are made relative before encoding ("median":
    # core.features.relative_to_median); encoding applies it per sequence, not per frame.
    reference: str = "median"
    # Jacobians relative to the same rest face (J @ inv(J_ref)); motion encoders from before
    # this field saw absolute Jacobians and are refused on load.
    jacobians: str = "relative"


@dataclass
class EncoderBundle:
    """The three trained models with their input normalisation (per-dimension mean and a
    pooled scale for keypoints and Jacobians, from the training data)."""

    config: EncoderConfig
    models: dict[str, ExpressionEncoder]
    stats: dict[str, tuple[np.ndarray, np.ndarray]]
    extra: dict = field(default_factory=dict)

    def normalise(self, name: str, x: np.ndarray) -> np.ndarray:
        """Raw flat features ``(N, D)`` -> normalised model input ``(N, D)``."""
        mean, scale = self.stats[name]
        return ((np.asarray(x, np.float32) - mean) / scale).astype(np.float32)

    def encode_flat(self, name: str, x: np.ndarray) -> np.ndarray:
        """Raw flat features ``(N, D)`` of model ``name`` -> codes ``(N, code_dim)``."""
        model = self.models[name]
        if x.ndim != 2 or x.shape[1] != model.input_dim:
            raise FeatureError(
                f"the {name} encoder takes {model.input_dim} values per sample, got {x.shape}; "
                "the features do not match the ones it was trained on"
            )
        with torch.no_grad():
            return model.encode(torch.from_numpy(self.normalise(name, x))).numpy()

    def encode(self, features: Features, name: str) -> np.ndarray:
        """Codes ``(N, code_dim)`` of model ``name`` ("full", "upper", "lower")."""
        return self.encode_flat(name, flatten_features(features, self.config.regions[name]))

    def save(self, path: str | Path) -> Path:
        """Write the checkpoint atomically."""
        payload = {
            "format": ENCODER_FORMAT,
            "version": ENCODER_VERSION,
            "config": asdict(self.config),
            "models": {k: m.state_dict() for k, m in self.models.items()},
            "stats": {
                k: {"mean": torch.from_numpy(m), "scale": torch.from_numpy(s)}
                for k, (m, s) in self.stats.items()
            },
            "extra": self.extra,
        }
        return save_torch(path, payload)

    @classmethod
    def load(cls, path: str | Path) -> EncoderBundle:
        """Read a checkpoint written by :meth:`save`; refuses other formats and versions."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(
                f"{path}: encoder file not found; train one with `fpc train-expression`"
            )
        data = load_torch(path, ENCODER_FORMAT, ENCODER_VERSION, ENCODER_FIX)
        if not isinstance(data.get("config"), dict):
            raise FormatError(f"{path}: expression encoder has no config; {ENCODER_FIX}")
        if data["config"].get("features") == "motion" and "jacobians" not in data["config"]:
            raise FormatError(
                f"{path}: this landmark-model encoder was trained on absolute Jacobians by an "
                "earlier FPC, which now feeds relative ones; retrain it with "
                "`fpc train-expression --features motion MODEL`"
            )
        try:
            config, models, stats = _rebuild(data)
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
            raise FormatError(
                f"{path}: not a usable expression encoder ({type(exc).__name__}: {exc}); "
                f"{ENCODER_FIX}"
            ) from exc
        if not all(np.isfinite(m).all() and np.isfinite(s).all() for m, s in stats.values()):
            raise damaged(path, "non-finite feature statistics", ENCODER_FIX)
        for model in models.values():
            if not all(torch.isfinite(p).all() for p in model.parameters()):
                raise damaged(path, "non-finite weights", ENCODER_FIX)
        return cls(config, models, stats, dict(data.get("extra", {})))


def _rebuild(data: dict) -> tuple[EncoderConfig, dict, dict]:
    """Config, models and stats of a checkpoint dict; raises on a wrong structure."""
    config = EncoderConfig(**data["config"])
    if not set(data["models"]) <= set(MODEL_NAMES) or set(data["stats"]) != set(data["models"]):
        raise ValueError(f"models {sorted(data['models'])} do not match {MODEL_NAMES}")
    models = {}
    for name, state in data["models"].items():
        model = ExpressionEncoder(config.input_dims[name], config.identities, config.code_dim)
        model.load_state_dict(state)
        model.eval()
        models[name] = model
    stats = {}
    for name, value in data["stats"].items():
        mean, scale = (value[k].numpy().astype(np.float32) for k in ("mean", "scale"))
        if mean.shape != (config.input_dims[name],) or scale.shape != mean.shape:
            raise ValueError(f"stats of {name} have shape {mean.shape}")
        stats[name] = (mean, scale)
    return config, models, stats


def feature_stats(x: np.ndarray, keypoints: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean ``(D,)`` and a scale ``(D,)`` pooled over the keypoint values and
    over the Jacobian values of flat features ``x (N, D)`` (1 where a part does not vary,
    as exact landmarks' identity Jacobians)."""
    x = np.asarray(x, np.float64)
    mean = x.mean(axis=0)
    dev = x - mean
    scale = np.ones(x.shape[1])
    for part in (slice(0, 2 * keypoints), slice(2 * keypoints, None)):
        std = float(np.sqrt((dev[:, part] ** 2).mean())) if dev[:, part].size else 0.0
        scale[part] = std if std > 1e-6 else 1.0
    return mean.astype(np.float32), scale.astype(np.float32)
