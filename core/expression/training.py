"""Training the expression encoders (Sec. 5.3): eq. 5 on cross-identity pairs, with jitter.

Every iteration draws ``batch`` triples (expression i, identity a, identity b) and
minimises eq. 5, ``w ||E(x_i^a) - E(x_i^b)||^2 + ||D(E(x_i^a), 1_b) - x_i^b||^2`` (squared
norms summed over their values, averaged over the batch; ``w = Schedule.latent_weight``,
1 in the paper, 0 by default as measured better here), with the input ``x_i^a``
jittered (the paper perturbs the input only). The jitter is one random similarity
per sample (rotation within +-10 degrees, scale in [0.925, 1.075], translation within
+-0.025 of the image width = +-0.05 in [-1, 1] units) applied to keypoints *and*
Jacobians: ``kp' = A kp + t``, ``J' = A J``.

The three models (full, upper, lower) are tiny, so Python overhead dominates: they are
trained in one loop as one batched network (``torch.baddbmm`` over a leading model axis,
inputs zero-padded to the widest model, loss masked to each model's own outputs), which
is exactly three independent Adam trainings at a third of the cost. Jitter and batches
are drawn ``CHUNK`` iterations at a time with numpy.

Training resumes: a partial checkpoint (parameters, optimiser state, iteration) is written
atomically every ``checkpoint_every`` iterations and on cancel; batches come from an RNG
seeded by (seed, chunk), so a resumed run continues exactly where it stopped.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from ..common import integrity
from ..common.fileio import FormatError, load_torch, problem, save_torch
from ..common.progress import Cancelled
from ..common.regions import half_regions
from .encoder import MODEL_NAMES, EncoderBundle, EncoderConfig, ExpressionEncoder, feature_stats
from .features import FeatureError, Features, flatten_features, keypoint_count, split_flat

PAPER_STAGES: tuple[tuple[int, float], ...] = ((30000, 2e-3), (15000, 5e-4), (15000, 5e-5))
CHUNK = 500
PARTIAL_FORMAT = "fpc-encoder-training"
PARTIAL_VERSION = 2  # 2: checksum


@dataclass
class Schedule:
    """Iterations and learning rate per stage, batch size, jitter ranges and seed."""

    stages: tuple[tuple[int, float], ...] = PAPER_STAGES
    batch: int = 8
    rotation_deg: float = 10.0
    scale_range: tuple[float, float] = (0.925, 1.075)
    translation: float = 0.05  # [-1, 1] units: 0.025 of the image width
    jitter: bool = True
    seed: int = 0
    # Weight of eq. 5's latent term ||E(x_i^a) - E(x_i^b)||^2: 1 is the paper; 0 (the
    # default, an addition) the reconstruction alone. Measured with exact landmarks:
    # make demo's dense-solve weight MAE 0.0186 at 0 against 0.0260 at 1, its automatic
    # keyframe picks 0.0180 against 0.0271; ICT eq. 11 upper 0.060 against 0.072
    # (bench/bench_matching.py --latent-weight, 2 seeds); docs/solve.md.
    latent_weight: float = 0.0

    @property
    def iterations(self) -> int:
        return sum(n for n, _ in self.stages)

    def scaled(self, fraction: float) -> Schedule:
        """The same schedule with every stage's iteration count scaled (at least 1)."""
        stages = tuple((max(1, round(n * fraction)), lr) for n, lr in self.stages)
        return Schedule(**{**asdict(self), "stages": stages})

    def lr_at(self, iteration: int) -> float:
        for n, lr in self.stages:
            if iteration < n:
                return lr
            iteration -= n
        return self.stages[-1][1]


def jitter_params(
    rng: np.random.Generator,
    n: int,
    rotation_deg: float = 10.0,
    scale_range: tuple[float, float] = (0.925, 1.075),
    translation: float = 0.05,
) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random similarities: linear parts ``A (n, 2, 2)`` and translations ``t (n, 2)``."""
    angle = np.deg2rad(rng.uniform(-rotation_deg, rotation_deg, n))
    scale = rng.uniform(scale_range[0], scale_range[1], n)
    cos, sin = np.cos(angle) * scale, np.sin(angle) * scale
    a = np.stack([np.stack([cos, -sin], -1), np.stack([sin, cos], -1)], -2)
    t = rng.uniform(-translation, translation, (n, 2))
    return a.astype(np.float32), t.astype(np.float32)


def apply_jitter(kp, jac, a, t):
    """``kp' = A kp + t`` and ``J' = A J`` per sample (numpy arrays or torch tensors).

    Shapes: ``kp (B, K, 2)``, ``jac (B, K, 2, 2)``, ``a (B, 2, 2)``, ``t (B, 2)``.
    """
    return kp @ a.swapaxes(-1, -2) + t[:, None, :], a[:, None] @ jac


def _stack_identities(features: list[Features], regions: list[str]) -> np.ndarray:
    flats = [flatten_features(f, regions) for f in features]
    counts = {len(x) for x in flats}
    if len(counts) != 1:
        raise FeatureError(
            f"every identity needs the same samples (same poses); got counts {sorted(counts)}"
        )
    return np.stack(flats)


class _Grouped(torch.nn.Module):
    """G encoder/decoder pairs as batched weights ``(G, in, out)``; inputs padded to ``width``."""

    def __init__(self, models: list[ExpressionEncoder], width: int) -> None:
        super().__init__()
        self.width = width
        self.enc_w = torch.nn.ParameterList()
        self.enc_b = torch.nn.ParameterList()
        self.dec_w = torch.nn.ParameterList()
        self.dec_b = torch.nn.ParameterList()
        enc_layers = [list(_linears(m.encoder)) for m in models]
        dec_layers = [list(_linears(m.decoder)) for m in models]
        for layers, ws, bs, pad_in in (
            (enc_layers, self.enc_w, self.enc_b, True),
            (dec_layers, self.dec_w, self.dec_b, False),
        ):
            for k in range(len(layers[0])):
                first, last = k == 0, k == len(layers[0]) - 1
                w_list, b_list = [], []
                for group in layers:
                    lin = group[k]
                    w = lin.weight.detach().T.clone()  # (in, out)
                    b = lin.bias.detach().clone()
                    if pad_in and first:
                        w = torch.cat([w, w.new_zeros(width - w.shape[0], w.shape[1])])
                    if not pad_in and last:
                        w = torch.cat([w, w.new_zeros(w.shape[0], width - w.shape[1])], 1)
                        b = torch.cat([b, b.new_zeros(width - b.shape[0])])
                    w_list.append(w)
                    b_list.append(b[None])
                ws.append(torch.nn.Parameter(torch.stack(w_list)))
                bs.append(torch.nn.Parameter(torch.stack(b_list)))

    def forward(self, x: torch.Tensor, onehot: torch.Tensor) -> torch.Tensor:
        """``x (G, B, width)``, ``onehot (G, B, I)`` -> ``(G, B, width)``."""
        return self.decode(self.encode(x), onehot)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """``x (G, B, width)`` -> codes ``(G, B, code)``."""
        h = x
        n = len(self.enc_w)
        for k in range(n):
            h = torch.baddbmm(self.enc_b[k], h, self.enc_w[k])
            if k < n - 1:
                h = torch.relu(h)
        return h

    def decode(self, code: torch.Tensor, onehot: torch.Tensor) -> torch.Tensor:
        """Codes ``(G, B, code)`` and ``onehot (G, B, I)`` -> ``(G, B, width)``."""
        h = torch.cat([code, onehot], 2)
        n = len(self.dec_w)
        for k in range(n):
            h = torch.baddbmm(self.dec_b[k], h, self.dec_w[k])
            if k < n - 1:
                h = torch.relu(h)
        return h

    def export(self, models: list[ExpressionEncoder]) -> None:
        """Copy the trained weights back into the per-model modules."""
        with torch.no_grad():
            for g, model in enumerate(models):
                for part, ws, bs in (
                    (model.encoder, self.enc_w, self.enc_b),
                    (model.decoder, self.dec_w, self.dec_b),
                ):
                    for k, lin in enumerate(_linears(part)):
                        w = ws[k][g].T[: lin.out_features, : lin.in_features]
                        lin.weight.copy_(w)
                        lin.bias.copy_(bs[k][g, 0, : lin.out_features])


def _linears(seq: torch.nn.Sequential):
    return (m for m in seq if isinstance(m, torch.nn.Linear))


def train_expression_encoders(
    features: list[Features],
    schedule: Schedule | None = None,
    names: tuple[str, ...] = MODEL_NAMES,
    progress: Callable[[int, int, str], None] | None = None,
    should_cancel: Callable[[], bool] | None = None,
    partial_path: str | Path | None = None,
    checkpoint_every: int = 5000,
    config_extra: dict | None = None,
) -> EncoderBundle:
    """Train the ``names`` models on exact or motion-model features.

    Args:
        features: one feature set per identity (index = identity), each with the same S
            samples (the same poses, in order); regions as in ``HALF_REGIONS`` (a single-region
            model: every half reads the face, ``core.common.regions.half_regions``).
        schedule: stages, batch, jitter; default the paper's 60k-iteration schedule.
        partial_path: where to keep the resumable training state (deleted when done).
        config_extra: fields for :class:`EncoderConfig` (``features``, ``image_size``...).
    Returns:
        the trained :class:`EncoderBundle` (``extra["final_loss"]`` per model).
    """
    threads = torch.get_num_threads()
    # The matrices are tiny: more threads only add synchronisation (10x slower measured
    # with 2 threads on a busy 2-core machine), so train on one and restore afterwards.
    torch.set_num_threads(1)
    try:
        return _train(
            features,
            schedule or Schedule(),
            names,
            progress,
            should_cancel,
            partial_path,
            checkpoint_every,
            config_extra,
        )
    finally:
        torch.set_num_threads(threads)


def _train(
    features, schedule, names, progress, should_cancel, partial_path, checkpoint_every, config_extra
) -> EncoderBundle:
    identities = len(features)
    if identities < 2:
        raise FeatureError(
            f"expression training needs at least 2 identities (got {identities}): the loss "
            "pairs an expression on one identity with the same expression on another"
        )
    torch.manual_seed(schedule.seed)
    regions = {n: list(half_regions(features[0])[n]) for n in names}
    data = {n: _stack_identities(features, regions[n]) for n in names}  # (I, S, D)
    kcount = {n: keypoint_count(features[0], regions[n]) for n in names}
    stats = {n: feature_stats(data[n].reshape(-1, data[n].shape[-1]), kcount[n]) for n in names}
    dims = {n: data[n].shape[-1] for n in names}
    samples = data[names[0]].shape[1]
    width = max(dims.values())
    models = [ExpressionEncoder(dims[n], identities) for n in names]
    grouped = _Grouped(models, width)
    optimiser = torch.optim.Adam(grouped.parameters(), lr=schedule.lr_at(0), fused=True)
    # Eq. 5's squared norms summed over each model's own values, averaged over the batch.
    mask = torch.zeros(len(names), 1, width)
    for g, n in enumerate(names):
        mask[g, :, : dims[n]] = 1.0 / schedule.batch

    signature = {
        "identities": identities,
        "samples": samples,
        "dims": dims,
        "schedule": asdict(schedule),
    }
    start = 0
    state = _read_partial(partial_path)
    if state is not None and state.get("signature") == _jsonish(signature):
        grouped.load_state_dict(state["model"])  # same signature: same shapes (checksummed)
        optimiser.load_state_dict(state["optimiser"])
        start = int(state["iteration"])

    def save_partial(iteration: int) -> None:
        if partial_path is None:
            return
        payload = {
            "format": PARTIAL_FORMAT,
            "version": PARTIAL_VERSION,
            "signature": _jsonish(signature),
            "model": grouped.state_dict(),
            "optimiser": optimiser.state_dict(),
            "iteration": iteration,
        }
        save_torch(partial_path, payload)

    total = schedule.iterations
    losses = np.zeros(len(names))
    iteration = start
    while iteration < total:
        chunk = iteration // CHUNK
        rng = np.random.default_rng([schedule.seed, chunk])
        steps = min(CHUNK * (chunk + 1), total) - iteration
        skip = iteration - CHUNK * chunk  # resumed mid-chunk: redraw and drop the done part
        inputs, targets, onehot = _draw_chunk(
            rng, data, names, kcount, stats, schedule, skip + steps, width, identities
        )
        chunk_loss = np.zeros(len(names))
        for s in range(skip, skip + steps):
            for group in optimiser.param_groups:
                group["lr"] = schedule.lr_at(iteration)
            per_group = eq5_loss(
                grouped, inputs[s], targets[s], onehot[s], mask, schedule.latent_weight
            )
            optimiser.zero_grad(set_to_none=True)
            per_group.sum().backward()
            optimiser.step()
            chunk_loss += per_group.detach().numpy()
            iteration += 1
        losses = chunk_loss / steps
        if progress is not None:
            progress(
                iteration,
                total,
                "loss " + " ".join(f"{n} {v:.4f}" for n, v in zip(names, losses, strict=True)),
            )
        if iteration < total:
            if should_cancel is not None and should_cancel():
                save_partial(iteration)
                raise Cancelled()
            if (iteration // CHUNK) % max(1, checkpoint_every // CHUNK) == 0:
                save_partial(iteration)

    grouped.export(models)
    for m in models:
        m.eval()
    config = EncoderConfig(
        identities=identities,
        input_dims=dims,
        regions=regions,
        **(config_extra or {}),
    )
    bundle = EncoderBundle(
        config,
        dict(zip(names, models, strict=True)),
        stats,
        {
            "schedule": _jsonish(asdict(schedule)),
            "final_loss": {n: float(v) for n, v in zip(names, losses, strict=True)},
        },
    )
    if partial_path is not None and Path(partial_path).is_file():
        Path(partial_path).unlink()
    return bundle


def eq5_loss(
    grouped: _Grouped,
    inputs: torch.Tensor,
    targets: torch.Tensor,
    onehot: torch.Tensor,
    mask: torch.Tensor,
    latent_weight: float = 1.0,
) -> torch.Tensor:
    """Eq. 5 per model ``(G,)``: ``latent_weight ||E(x^a) - E(x^b)||^2 + ||D(E(x^a), 1_b) -
    x^b||^2``, each summed over its values (``mask (G, 1, width)``: 1/B on a model's own
    values, 0 on padding) and averaged over the batch. ``inputs`` x^a (jittered) and
    ``targets`` x^b ``(G, B, width)``, ``onehot`` 1_b ``(G, B, I)``."""
    code = grouped.encode(inputs)
    loss = (((grouped.decode(code, onehot) - targets) ** 2) * mask).sum(dim=(1, 2))
    if latent_weight:
        latent = ((code - grouped.encode(targets)) ** 2).sum(dim=2).mean(dim=1)
        loss = loss + latent_weight * latent
    return loss


def _draw_chunk(rng, data, names, kcount, stats, schedule, steps, width, identities):
    """Inputs/targets ``(steps, G, B, width)`` and one-hots ``(steps, G, B, I)`` for a chunk."""
    b = schedule.batch
    n_id, n_samples = data[names[0]].shape[:2]
    a_id = rng.integers(0, n_id, (steps, b))
    b_id = rng.integers(0, n_id, (steps, b))
    expr = rng.integers(0, n_samples, (steps, b))
    if schedule.jitter:
        a_mat, t_vec = jitter_params(
            rng, steps * b, schedule.rotation_deg, schedule.scale_range, schedule.translation
        )
    inputs = np.zeros((steps, len(names), b, width), np.float32)
    targets = np.zeros_like(inputs)
    for g, n in enumerate(names):
        x = data[n][a_id, expr].reshape(steps * b, -1)
        if schedule.jitter:
            kp, jac = split_flat(x, kcount[n])
            kp, jac = apply_jitter(kp, jac, a_mat, t_vec)
            x = np.concatenate([kp.reshape(steps * b, -1), jac.reshape(steps * b, -1)], 1)
        mean, scale = stats[n]
        d = x.shape[1]
        inputs[:, g, :, :d] = ((x - mean) / scale).reshape(steps, b, d)
        y = data[n][b_id, expr]
        targets[:, g, :, :d] = (y - mean) / scale
    onehot = np.zeros((steps, b, identities), np.float32)
    np.put_along_axis(onehot, b_id[..., None], 1.0, axis=2)
    onehot = np.repeat(onehot[:, None], len(names), axis=1)
    return torch.from_numpy(inputs), torch.from_numpy(targets), torch.from_numpy(onehot)


def _read_partial(partial_path: str | Path | None) -> dict | None:
    """The saved training state, or None: no file, or a damaged one or one of another
    version, which is set aside (``<name>.damaged``, with a warning) so training starts over."""
    if partial_path is None or not Path(partial_path).is_file():
        return None
    try:
        return load_torch(partial_path, PARTIAL_FORMAT, PARTIAL_VERSION)
    except FormatError as exc:
        integrity.set_aside(partial_path, f"{problem(exc)}; training starts from iteration 0")
        return None


def _jsonish(value):
    """Tuples -> lists, so a signature compares equal after a torch.save round trip."""
    if isinstance(value, dict):
        return {k: _jsonish(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonish(v) for v in value]
    return value
