"""What a training run depends on, without PyTorch: the CLI reads its defaults here."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..rain.looks import DERAIN_LOOKS


@dataclass(frozen=True)
class TrainConfig:
    """Everything a run depends on; saved beside its checkpoints.

    Attributes:
        variant: registered model name; ``model_args`` override its defaults.
        data: clean frames (image files, folders, videos). Never evaluation sets.
        patch_px, batch, steps: crop size, batch size and optimiser steps.
        lr, lr_min: Adam learning rate, cosine-annealed to ``lr_min``.
        val_every: steps between validations (an "epoch"); ``val_items`` crops are drawn
            from held-out frames (the last ``val_fraction`` of them) with fixed seeds.
        ssim_weight: weight of the optional SSIM term (an ablation of Eq. 8).
        fog: train on rain with the presets' veil too (see ``RainPairs``).
        scale_min: random downscaling of the frames down to this factor (see ``RainPairs``).
        mix: draw rain from the mix of looks (:class:`~clearlane.rain.looks.LookMix`)
            instead of the chapter's presets alone.
        looks: the looks the mix draws (default
            :data:`~clearlane.rain.looks.DERAIN_LOOKS`).
        exclude_looks: looks the mix never draws (leave-one-look-out validation).
        downpour: the share of the mix's texture draws that are downpours (see
            :meth:`~clearlane.rain.looks.TextureRain.random_downpour`); the validation
            draws them too.
        loss: ``mse``, Eq. 8 as the chapter pools it, or ``psnr``: each crop's error in
            decibels (see :func:`~clearlane.derain.model.stagewise_loss`'s
            ``per_item_log``).
        mark_weight: extra loss weight on the clean crop's thin bright structures, lane
            paint among them (:func:`~clearlane.derain.model.marking_weight`); 0: off.
        dry, camera_jitter, soften, night: shares of training items with no rain, with
            another camera's processing, shrunk and enlarged back, and recorded at night and
            brightened for the network (see ``RainPairs``). The validation
            keeps none of them, so runs with and without them validate on the same crops.
        init: warm start from these weights (a checkpoint ``.pt`` or an exported ``.onnx``
            of the same variant); empty for a fresh start.
        max_frames: at most this many clean frames are loaded.
        seed, draw_seed: ``seed`` picks the held-out frames; ``draw_seed`` (default:
            ``seed``) the rain drawn and the crops' order, so that a warm start can see
            fresh rain and still validate on frames no run of ``seed`` trained on.
    """

    variant: str = "rrbc_fast"
    model_args: dict = field(default_factory=dict)
    data: tuple[str, ...] = ()
    out: str = "runs/rrbc"
    patch_px: int = 96
    batch: int = 8
    steps: int = 2000
    lr: float = 5e-4
    lr_min: float = 1e-5
    val_every: int = 250
    val_items: int = 48
    val_fraction: float = 0.1
    video_stride: int = 8
    ssim_weight: float = 0.0
    fog: bool = False
    scale_min: float = 1.0
    mix: bool = False
    looks: tuple[str, ...] = DERAIN_LOOKS
    exclude_looks: tuple[str, ...] = ()
    downpour: float = 0.0
    loss: str = "mse"
    mark_weight: float = 0.0
    dry: float = 0.0
    camera_jitter: float = 0.0
    soften: float = 0.0
    night: float = 0.0
    init: str = ""
    max_frames: int = 2000
    seed: int = 0
    draw_seed: int | None = None
    threads: int = 2

    def __post_init__(self) -> None:
        import math

        from ..errors import ClearlaneError

        for name in ("patch_px", "batch", "steps", "val_every", "val_items", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ClearlaneError(f"--{_flag(name)} {v}: give a whole number of 1 or more")
        if self.draw_seed is not None and not (
            isinstance(self.draw_seed, int)
            and not isinstance(self.draw_seed, bool)
            and self.draw_seed >= 0
        ):
            raise ClearlaneError(f"--draw-seed {self.draw_seed}: give a whole number of 0 or more")
        if self.patch_px < 16:
            raise ClearlaneError(f"--patch {self.patch_px}: crops under 16 px hold no streak")
        for name in ("lr", "lr_min"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ClearlaneError(f"--{_flag(name)} {v}: give a positive learning rate")
        if not 0 < self.scale_min <= 1:
            raise ClearlaneError(f"--scale-min {self.scale_min}: give a factor in (0, 1]")
        if self.loss not in ("mse", "psnr"):
            raise ClearlaneError(f"--loss {self.loss}: use mse or psnr")
        for name in ("dry", "camera_jitter", "soften", "night", "downpour"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 <= v <= 1):
                raise ClearlaneError(f"--{_flag(name)} {v}: give a share in 0..1")
        if not (isinstance(self.mark_weight, int | float) and 0 <= self.mark_weight <= 1000):
            raise ClearlaneError(f"--mark-weight {self.mark_weight}: give 0..1000")
        if not (math.isfinite(self.ssim_weight) and self.ssim_weight >= 0):
            raise ClearlaneError(f"--ssim-weight {self.ssim_weight}: give 0 or more")


def _flag(name: str) -> str:
    return {"patch_px": "patch"}.get(name, name.replace("_", "-"))
