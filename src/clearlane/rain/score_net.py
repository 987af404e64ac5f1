"""Training the learned rain score (needs PyTorch): a small CNN that tells rainy from dry.

The hand-made cues of :func:`~clearlane.rain.score.rain_features` separate our streaks from
Udacity's road, but a linear model over six numbers cannot tell rain from the fine texture
of other scenes (on photographs it was not fitted on it called most dry ones rainy). This
network sees the grey frame at the score's working width (640 px) and learns the cue itself,
from the look mix (:class:`~clearlane.rain.looks.LookMix`) over the dry photographs of
``clean/``, with dry negatives that carry the mix's scene looks (wet road, motion blur, low
light) and camera jitter (noise, sharpening, JPEG), so that none of those reads as rain.

Layers: 3x3 convolutions of stride 2 (by default four: 8, 16, 24, 32 channels, ReLU; each
one more doubles the receptive field, 31 px for four, 63 px for five), then global mean and
max pooling and one linear unit: about 40 M multiply-adds on a 640x360 frame for four. Fully
convolutional, so it runs on the whole frame although it trains on crops.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .looks import SCENE_LOOKS, LookMix, apply_looks, camera_jitter, night_sensor
from .score import WIDTH_PX, net_input


class RainNet(nn.Module):
    """(N, 1, H, W) standardised grey -> (N,) logit of P(rain)."""

    def __init__(self, channels: Sequence[int] = (8, 16, 24, 32)) -> None:
        super().__init__()
        convs, cin = [], 1
        for c in channels:
            convs.append(nn.Conv2d(cin, c, 3, stride=2, padding=1))
            cin = c
        self.convs = nn.ModuleList(convs)
        self.head = nn.Linear(2 * cin, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv in self.convs:
            x = F.relu(conv(x))
        pooled = torch.cat([x.mean(dim=(2, 3)), x.amax(dim=(2, 3))], dim=1)
        return self.head(pooled)[:, 0]


def rain_net_from_onnx(path: str | Path) -> RainNet:
    """The network an exported score holds (its initialisers are the torch parameters,
    by name): a warm start for further training."""
    import onnx
    from onnx import numpy_helper

    weights = {i.name: numpy_helper.to_array(i) for i in onnx.load(str(path)).graph.initializer}
    channels = [int(weights[f"convs.{k}.weight"].shape[0]) for k in range(len(weights) // 2 - 1)]
    model = RainNet(channels)
    model.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in weights.items()})
    return model


def render_pool(
    frames: Sequence[np.ndarray],
    mix: LookMix,
    *,
    repeats: int = 2,
    fade: float = 0.0,
    fade_min: float = 0.15,
    night: float = 0.0,
    seed: int = 0,
    progress: bool = True,
) -> tuple[list[np.ndarray], np.ndarray]:
    """Rainy and dry versions of every frame, as the scorer sees them.

    Rain is drawn at the frame's own resolution (as a camera records it), then the frame is
    converted to the network input (grey, 640 px wide, standardised). With probability
    ``fade`` a rainy version keeps only a share of its rain's contrast, drawn uniformly
    from ``fade_min`` to 1. (Fainter rain made training fail: with 70 % faded, drawn
    log-uniformly from 0.05, the loss stayed at chance, 0.68-0.69, for 6000 steps.) With
    probability ``night`` each version, dry or rainy alike, is recorded at night
    (:func:`night_sensor`), so that a dark, noisy frame is not taken for rain.

    Returns:
        (list of (H, 640) float32 inputs, (N,) labels 1 rainy / 0 dry).
    """
    from tqdm import tqdm

    rng = np.random.default_rng(seed)
    scene = LookMix(probabilities=tuple((n, p) for n, p in mix.probabilities if n in SCENE_LOOKS))
    xs, ys = [], []
    for img in tqdm(frames, desc="render", unit="img", disable=None if progress else True):
        f = img.astype(np.float32) * np.float32(1 / 255)
        for _ in range(repeats):
            looks = scene.draw(rng)  # no primary rain in this mix: only scene looks
            dry = apply_looks(f, looks, rng)[0] if looks else f
            dry8 = camera_jitter(np.round(dry * 255).astype(np.uint8), rng)
            xs.append(net_input(night_sensor(dry8, rng) if rng.random() < night else dry8))
            ys.append(0)
            wet, base = apply_looks(f, mix.draw(rng), rng)
            if rng.random() < fade:
                # real rain is often far fainter than any preset (drizzle, a slow
                # shutter): the same rain at a fraction of its contrast is still rain
                wet = base + float(rng.uniform(fade_min, 1.0)) * (wet - base)
            rainy = np.round(np.clip(wet, 0, 1) * 255).astype(np.uint8)
            rainy = camera_jitter(rainy, rng) if rng.random() < 0.5 else rainy
            xs.append(net_input(night_sensor(rainy, rng) if rng.random() < night else rainy))
            ys.append(1)
    return xs, np.array(ys, np.float32)


def _crops(xs, ys, idx, rng, crop: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    ch, cw = crop
    out = np.zeros((len(idx), 1, ch, cw), np.float32)
    for k, i in enumerate(idx):
        x = xs[i]
        h, w = x.shape
        y0 = int(rng.integers(0, max(1, h - ch + 1)))
        x0 = int(rng.integers(0, max(1, w - cw + 1)))
        patch = x[y0 : y0 + ch, x0 : x0 + cw]
        if rng.random() < 0.5:
            patch = patch[:, ::-1]
        out[k, 0, : patch.shape[0], : patch.shape[1]] = patch
    return torch.from_numpy(out), torch.from_numpy(ys[idx])


def train_rain_net(
    xs: list[np.ndarray],
    ys: np.ndarray,
    *,
    steps: int = 3000,
    batch: int = 32,
    crop: tuple[int, int] = (192, 320),
    lr: float = 2e-3,
    channels: Sequence[int] = (8, 16, 24, 32),
    seed: int = 0,
    threads: int = 1,
    progress: bool = True,
    init: RainNet | None = None,
) -> tuple[RainNet, list[dict]]:
    """Adam with a cosine schedule on random crops, from scratch or from ``init`` (then
    ``channels`` is ``init``'s); returns the model and the loss curve."""
    from tqdm import tqdm

    torch.manual_seed(seed)
    torch.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    model = init.train() if init is not None else RainNet(channels)
    opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=1e-4)
    curve, running = [], []
    every = max(1, steps // 30)
    t0 = time.perf_counter()
    for step in tqdm(range(steps), desc="train", disable=None if progress else True):
        for g in opt.param_groups:
            g["lr"] = lr * 0.5 * (1 + math.cos(math.pi * step / steps))
        idx = rng.integers(0, len(xs), batch)
        x, y = _crops(xs, ys, idx, rng, crop)
        loss = F.binary_cross_entropy_with_logits(model(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
        running.append(loss.item())
        if (step + 1) % every == 0:
            curve.append(
                {
                    "step": step + 1,
                    "loss": float(np.mean(running[-every:])),
                    "seconds": time.perf_counter() - t0,
                }
            )
    return model.eval(), curve


@torch.no_grad()
def accuracy(model: RainNet, xs: list[np.ndarray], ys: np.ndarray) -> float:
    """Share of whole inputs classified right at P = 0.5."""
    right = [
        float((model(torch.from_numpy(x)[None, None]) > 0).item() == bool(y))
        for x, y in zip(xs, ys)
    ]
    return float(np.mean(right))


def export_rain_net(model: RainNet, path: str | Path) -> Path:
    """ONNX with dynamic height and width: (1, 1, H, W) float32 -> (1,) logit."""
    import warnings

    path = Path(path)
    x = torch.zeros(1, 1, 360, WIDTH_PX)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            model.eval(),
            (x,),
            str(path),
            input_names=["grey"],
            output_names=["logit"],
            dynamic_axes={"grey": {2: "h", 3: "w"}},
            opset_version=17,
            dynamo=False,
        )
    return path


@torch.no_grad()
def logits(model: RainNet, xs: list[np.ndarray]) -> np.ndarray:
    return np.array([float(model(torch.from_numpy(x)[None, None])[0]) for x in xs])


def calibrate(dry_logits: np.ndarray, *, false_rainy: float = 0.02) -> float:
    """The logit offset that puts P = 0.5 where ``false_rainy`` of held-out dry inputs
    score above it: a rainy call then means the same error rate whatever the network's
    raw scale (real rain is fainter than most synthetic rain, so the plain 0.5 of
    cross-entropy sits too high for it)."""
    return float(np.quantile(np.asarray(dry_logits, float), 1.0 - false_rainy))
