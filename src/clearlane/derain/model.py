"""RRBC, rain removal by circulation (chapter Sect. 2.2, Table 2, Eq. 8-18). Needs PyTorch.

M stages share one fully convolutional network. Stage m sees ``O_m = O - R_{m-1}`` and the
per-layer states of stage m-1 and predicts the rain layer ``R_m`` (Eq. 9); the output is
``B = O - R_M``. Layers: a 3x3 conv encoding RGB, 3x3 convs dilated 2, 4, 8, 16 (Table 2),
a 3x3 conv, and a 1x1 conv decoding to RGB with no non-linearity; squeeze-and-excitation
after every layer but the last. Each layer's recurrence across stages is an LSTM (Eq. 12-17:
gates from the dilated conv W of the layer below in this stage and a plain 3x3 conv U of the
same layer's previous-stage state), a GRU (with dropout), or none.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

_REGISTRY: dict[str, Callable[..., RRBC]] = {}


def register_model(fn: Callable[..., RRBC]) -> Callable[..., RRBC]:
    """Register a factory under its function name (timm's habit)."""
    _REGISTRY[fn.__name__] = fn
    return fn


def list_models() -> list[str]:
    return sorted(_REGISTRY)


def create_model(name: str, **kwargs) -> RRBC:
    """Build a registered variant; keyword arguments override its defaults."""
    if name not in _REGISTRY:
        from ..errors import ClearlaneError

        raise ClearlaneError(f"unknown model '{name}'; known: {', '.join(list_models())}")
    return _REGISTRY[name](**kwargs)


def dilations_for_depth(depth: int) -> list[int]:
    """Dilations of the 3x3 layers: 1, then doubling, then 1 (Table 2 for depth 7:
    1, 2, 4, 8, 16, 1; depth 5: 1, 2, 4, 1); the 1x1 decoder follows."""
    if depth < 4:
        raise ValueError("depth must be at least 4 (encoder, dilated layers, 3x3, decoder)")
    return [1] + [2**k for k in range(1, depth - 2)] + [1]


class SqueezeExcite(nn.Module):
    """Channel weights from global context (Hu et al.): the alpha_i per rain layer."""

    def __init__(self, channels: int, reduction: int = 4) -> None:
        super().__init__()
        hidden = max(channels // reduction, 4)
        self.fc1 = nn.Conv2d(channels, hidden, 1)
        self.fc2 = nn.Conv2d(hidden, channels, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # the same mean; exported as GlobalAveragePool, which onnxruntime runs in its
        # blocked conv layout (ReduceMean made it reorder every layer's output)
        pooled = (
            F.adaptive_avg_pool2d(x, 1)
            if torch.onnx.is_in_onnx_export()
            else x.mean(dim=(2, 3), keepdim=True)
        )
        w = torch.sigmoid(self.fc2(F.relu(self.fc1(pooled))))
        return x * w


class LSTMLayer(nn.Module):
    """One FCN layer with an LSTM across stages (Eq. 12-18)."""

    def __init__(self, cin: int, cout: int, dilation: int) -> None:
        super().__init__()
        self.w = nn.Conv2d(cin, 4 * cout, 3, padding=dilation, dilation=dilation)
        self.u = nn.Conv2d(cout, 4 * cout, 3, padding=1, bias=False)
        # Start with the forget, input and output gates open (bias +1): with sigmoids near
        # 0.5 the layer's output and its gradients are small, and training sat on a plateau
        # for ~120 steps on a toy problem instead of ~35.
        with torch.no_grad():
            self.w.bias[: 3 * cout] += 1.0

    def forward(self, x, state):
        gates = self.w(x)
        if state is not None:
            gates = gates + self.u(state[0])
        f, i, o, g = gates.chunk(4, dim=1)
        f, i, o, g = torch.sigmoid(f), torch.sigmoid(i), torch.sigmoid(o), torch.tanh(g)
        c = i * g if state is None else f * state[1] + i * g  # Eq. 16; c_0 = 0
        h = o * torch.tanh(c)  # Eq. 17
        return h, (h, c)


class GRULayer(nn.Module):
    """One FCN layer with a GRU across stages; dropout on its output (the chapter found
    GRU overfits without it)."""

    def __init__(self, cin: int, cout: int, dilation: int, dropout: float = 0.1) -> None:
        super().__init__()
        self.w = nn.Conv2d(cin, 3 * cout, 3, padding=dilation, dilation=dilation)
        self.u_zr = nn.Conv2d(cout, 2 * cout, 3, padding=1, bias=False)
        self.u_h = nn.Conv2d(cout, cout, 3, padding=1, bias=False)
        self.drop = nn.Dropout2d(dropout)

    def forward(self, x, state):
        wz, wr, wh = self.w(x).chunk(3, dim=1)
        if state is None:
            z = torch.sigmoid(wz)
            h = z * torch.tanh(wh)
        else:
            uz, ur = self.u_zr(state).chunk(2, dim=1)
            z, r = torch.sigmoid(wz + uz), torch.sigmoid(wr + ur)
            h = (1 - z) * state + z * torch.tanh(wh + self.u_h(r * state))
        h = self.drop(h)
        return h, h


class PlainLayer(nn.Module):
    """One FCN layer without recurrence: conv + leaky ReLU."""

    def __init__(self, cin: int, cout: int, dilation: int) -> None:
        super().__init__()
        self.w = nn.Conv2d(cin, cout, 3, padding=dilation, dilation=dilation)

    def forward(self, x, state):
        h = F.leaky_relu(self.w(x), 0.2)
        return h, None


class RRBC(nn.Module):
    """The multi-stage deraining network.

    Args:
        channels: feature maps per layer.
        depth: FCN layers including the 1x1 decoder (Table 2 uses 7).
        stages: M, how many times the rain is predicted and removed.
        recurrence: ``lstm``, ``gru`` or ``none``.
        dropout: GRU dropout.
        se_reduction: squeeze-and-excitation bottleneck ratio.
        space_to_depth: s > 1 runs the FCN on an s-times smaller image with s^2 times the
            channels (pixel unshuffle, then shuffle back): the same convolutions see s times
            further, at 1/s^2 of the cost per channel. Input sides must then be multiples
            of s (``Derainer`` pads them).

    Input and output: (N, 3, H, W) float in 0..1, any H and W (fully convolutional).
    ``forward`` returns the derained ``B`` and the list of per-stage rain layers ``R_m``.
    """

    def __init__(
        self,
        *,
        channels: int = 24,
        depth: int = 7,
        stages: int = 4,
        recurrence: str = "lstm",
        dropout: float = 0.1,
        se_reduction: int = 4,
        space_to_depth: int = 1,
    ) -> None:
        super().__init__()
        if space_to_depth < 1:
            raise ValueError("space_to_depth must be 1 or more")
        if recurrence not in ("lstm", "gru", "none"):
            raise ValueError(f"recurrence must be lstm, gru or none, not {recurrence!r}")
        self.config = {
            "channels": channels,
            "depth": depth,
            "stages": stages,
            "recurrence": recurrence,
            "dropout": dropout,
            "se_reduction": se_reduction,
        }
        if space_to_depth > 1:  # recorded only when used: older checkpoints load unchanged
            self.config["space_to_depth"] = space_to_depth
        self.s2d = space_to_depth
        self.stages = stages
        layers, ses = [], []
        cin = 3 * space_to_depth**2
        for d in dilations_for_depth(depth):
            if recurrence == "lstm":
                layers.append(LSTMLayer(cin, channels, d))
            elif recurrence == "gru":
                layers.append(GRULayer(cin, channels, d, dropout))
            else:
                layers.append(PlainLayer(cin, channels, d))
            ses.append(SqueezeExcite(channels, se_reduction))
            cin = channels
        self.layers = nn.ModuleList(layers)
        self.se = nn.ModuleList(ses)
        # no non-linearity (Table 2, layer 7)
        self.decode = nn.Conv2d(channels, 3 * space_to_depth**2, 1)
        # Start at R = 0, i.e. B = O: training then only has to learn the rain, and the
        # first steps do not destroy the image the way a random decoder does.
        nn.init.zeros_(self.decode.weight)
        nn.init.zeros_(self.decode.bias)

    @property
    def receptive_field(self) -> int:
        """Receptive field in pixels of the convolutions over all stages (each stage reads
        the previous one's output, and a recurrent layer's U conv adds 2 px per stage).
        Squeeze-and-excitation pools globally on top of that, so tiled inference can only
        approximate a single pass (see ``Derainer``)."""
        dil = dilations_for_depth(self.config["depth"])
        per_stage = 2 * sum(dil) + (2 * len(dil) if self.config["recurrence"] != "none" else 0)
        return (1 + self.stages * per_stage) * self.s2d

    @property
    def multiple_px(self) -> int:
        """Input sides must be multiples of this."""
        return self.s2d

    def forward(self, rainy: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        states: list = [None] * len(self.layers)
        s = self.s2d
        o = space_to_depth(rainy, s, channels=3) if s > 1 else rainy
        rain = None  # R_0 = 0
        rains = []
        for _ in range(self.stages):
            # O_m = O - R_{m-1} (Eq. 9), unshuffled pixels being the same pixels
            x = o if rain is None else o - rain
            for n, (layer, se) in enumerate(zip(self.layers, self.se)):
                h, states[n] = layer(x, states[n])
                x = se(h)
            rain = self.decode(x)
            rains.append(depth_to_space(rain, s, channels=3) if s > 1 else rain)
        return rainy - rains[-1], rains


def space_to_depth(x: torch.Tensor, s: int, *, channels: int) -> torch.Tensor:
    """``F.pixel_unshuffle(x, s)`` of ``x`` (N, C, H, W), C = ``channels`` (an int, not
    read from ``x``: a traced size would trace the weights' construction too): (N, C s^2,
    H/s, W/s), channel ``c s^2 + i s + j`` holding pixel ``(i, j)`` of each s x s block.

    In an ONNX export it is the same as a stride-s convolution with one-hot weights:
    pixel_unshuffle exports as reshapes around a 6-D transpose, which onnxruntime runs
    outside its blocked conv layout (about a tenth of the fast model's time at 640x360)."""
    if not torch.onnx.is_in_onnx_export():
        return F.pixel_unshuffle(x, s)
    return F.conv2d(x, _one_hot_blocks(channels, s, x), stride=s)


def depth_to_space(x: torch.Tensor, s: int, *, channels: int) -> torch.Tensor:
    """``F.pixel_shuffle(x, s)`` of ``x`` (N, C s^2, H, W) into ``channels`` = C, the
    inverse of :func:`space_to_depth` (exported as the transposed one-hot convolution)."""
    if not torch.onnx.is_in_onnx_export():
        return F.pixel_shuffle(x, s)
    return F.conv_transpose2d(x, _one_hot_blocks(channels, s, x), stride=s)


def _one_hot_blocks(channels: int, s: int, like: torch.Tensor) -> torch.Tensor:
    """(C s^2, C, s, s) weights: output channel ``c s^2 + i s + j`` reads pixel (i, j) of
    channel c's block, as pixel_unshuffle orders them. Products with exact zeros and ones:
    on finite inputs the float32 convolution moves values, it does not round them (an inf
    or NaN would spread through its block, 0 * inf being NaN)."""
    w = np.zeros((channels, s, s, channels, s, s), np.float32)
    for c, i, j in np.ndindex(channels, s, s):
        w[c, i, j, c, i, j] = 1.0
    # built in numpy: a constant to the tracer, one initializer in the graph
    return torch.from_numpy(w.reshape(channels * s * s, channels, s, s)).to(like)


def stagewise_loss(
    rains: list[torch.Tensor],
    target: torch.Tensor,
    *,
    ssim_weight: float = 0.0,
    derained: torch.Tensor | None = None,
    clean: torch.Tensor | None = None,
    weight: torch.Tensor | None = None,
    per_item_log: bool = False,
) -> torch.Tensor:
    """Eq. 8: ``sum_m ||R_m - R||^2`` (mean over pixels), plus an optional SSIM term on the
    final output (an ablation: ``ssim_weight * (1 - SSIM(B, clean))``). ``weight`` (N, 1,
    H, W), when given, weighs each pixel's squared error (see :func:`marking_weight`).

    ``per_item_log``: each stage's term is the batch mean of ``log10(MSE_i + 1e-5)`` over
    its items instead of the pooled MSE, i.e. minus their mean PSNR over 10 (items past
    50 dB count as 50). Pooled, a crop of downpour (20 dB) weighs as much as a hundred of
    drizzle (40 dB) and the network trades light rain for heavy; in decibels each crop
    counts alike, as the validation counts them."""
    sq = [(r - target) ** 2 if weight is None else weight * (r - target) ** 2 for r in rains]
    if per_item_log:
        loss = sum(torch.log10(e.flatten(1).mean(1) + 1e-5).mean() for e in sq)
    else:
        loss = sum(e.mean() for e in sq)
    if ssim_weight > 0:
        if derained is None or clean is None:
            raise ValueError("the SSIM term needs derained and clean images")
        loss = loss + ssim_weight * (1 - ssim_torch(derained, clean))
    return loss


def marking_weight(
    clean: torch.Tensor, *, extra: float, kernel_px: int = 15, level: float = 0.08
) -> torch.Tensor:
    """1 + ``extra`` on the thin bright structures of the clean crops, 1 elsewhere.

    What a streak remover must not take: lane paint, and anything else narrower than
    ``kernel_px`` and ``level`` (0..1) brighter than its surroundings in the clean frame (a
    white top-hat of the grey image, Eq. 27-28, grown by 2 px to take in the edges). The
    network forced on dry frames of other cameras took the edges of lane dashes and the
    far thin ones; a whole-crop loss barely sees those pixels.

    Args:
        clean: (N, 3, H, W) in 0..1.

    Returns:
        (N, 1, H, W).
    """
    grey = clean.mean(dim=1, keepdim=True)
    pad = kernel_px // 2
    eroded = -F.max_pool2d(-grey, kernel_px, stride=1, padding=pad)
    opened = F.max_pool2d(eroded, kernel_px, stride=1, padding=pad)
    mask = ((grey - opened) > level).to(clean.dtype)
    mask = F.max_pool2d(mask, 5, stride=1, padding=2)
    return 1.0 + extra * mask


def ssim_torch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Differentiable SSIM (11x11 Gaussian, sigma 1.5) on images in 0..1, mean over all."""
    c1, c2 = 0.01**2, 0.03**2
    g = torch.exp(-((torch.arange(11, dtype=a.dtype, device=a.device) - 5) ** 2) / (2 * 1.5**2))
    g = g / g.sum()
    win = (g[:, None] @ g[None, :]).expand(a.shape[1], 1, 11, 11)

    def filt(x):
        return F.conv2d(x, win, groups=a.shape[1])

    mu_a, mu_b = filt(a), filt(b)
    var_a = filt(a * a) - mu_a**2
    var_b = filt(b * b) - mu_b**2
    cov = filt(a * b) - mu_a * mu_b
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / (
        (mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2)
    )
    return s.mean()


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


@register_model
def rrbc_lstm_d7(**kw) -> RRBC:
    """The chapter's best: LSTM recurrence, depth 7."""
    return RRBC(**{"recurrence": "lstm", "depth": 7, **kw})


@register_model
def rrbc_lstm_d5(**kw) -> RRBC:
    return RRBC(**{"recurrence": "lstm", "depth": 5, **kw})


@register_model
def rrbc_gru_d7(**kw) -> RRBC:
    return RRBC(**{"recurrence": "gru", "depth": 7, **kw})


@register_model
def rrbc_none_d7(**kw) -> RRBC:
    """Ablation: the same FCN with no recurrence across stages."""
    return RRBC(**{"recurrence": "none", "depth": 7, **kw})


@register_model
def rrbc_fast(**kw) -> RRBC:
    """For real time on a CPU, meant for the bird's-eye road region: 12 channels, depth 5,
    2 stages, no recurrence. A recurrent layer costs 6 (GRU) to 8 (LSTM) times a plain one
    (its gate and state convolutions); measured with onnxruntime at 640x360 on 2 cores: ~50 ms
    without recurrence, ~300 ms with a GRU."""
    return RRBC(**{"recurrence": "none", "depth": 5, "stages": 2, "channels": 12, **kw})


@register_model
def rrbc_fast_s2(**kw) -> RRBC:
    """``rrbc_fast`` seeing twice as far at about its cost: the FCN runs on a half-size
    image with 12 channels in (space to depth) and 24 per layer, so its 33 px receptive
    field covers 66 px of the frame, for the long streaks of heavy rain."""
    return RRBC(
        **{"recurrence": "none", "depth": 5, "stages": 2, "channels": 24, "space_to_depth": 2, **kw}
    )


@register_model
def rrbc_wide_s2(**kw) -> RRBC:
    """``rrbc_fast_s2`` with twice the channels (48 per layer) for ``clearlane derain``:
    3.3x its time on onnxruntime here (111 against 34 ms per 480x320, two threads). It can
    start as ``rrbc_fast_s2``: ``clearlane train --variant rrbc_wide_s2 --init
    src/clearlane/data/weights/rrbc_fast_s2.onnx`` widens those weights, keeping their
    function (``export.fit_weights``)."""
    return RRBC(
        **{"recurrence": "none", "depth": 5, "stages": 2, "channels": 48, "space_to_depth": 2, **kw}
    )


@register_model
def rrbc_fast_s4(**kw) -> RRBC:
    """``rrbc_fast_s2`` seeing twice as far again at about its cost: space to depth 4 (48
    channels in) and 48 per layer, so the 33 px receptive field covers 132 px of the frame.
    An experiment for heavy rain's long streaks; train it on crops of 128 px or more."""
    return RRBC(
        **{"recurrence": "none", "depth": 5, "stages": 2, "channels": 48, "space_to_depth": 4, **kw}
    )
