"""Training RRBC on synthetic rain over clean road frames (needs PyTorch)."""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from ..errors import ClearlaneError
from ..rain.dataset import RainPairs, load_clean_frames, training_sources
from ..rain.looks import LookMix
from .config import TrainConfig
from .export import load_checkpoint, save_checkpoint, warm_start
from .model import count_parameters, create_model, marking_weight, stagewise_loss


def _batch(ds: RainPairs, indices: np.ndarray) -> tuple[torch.Tensor, ...]:
    items = [ds[int(i)] for i in indices]

    def stack(k: str) -> torch.Tensor:
        # BGR (H, W, 3) -> RGB (N, 3, H, W): the exported model takes RGB, as papers do
        return torch.from_numpy(
            np.stack([it[k][..., ::-1] for it in items]).transpose(0, 3, 1, 2).copy()
        )

    return stack("rainy"), stack("clean"), stack("rain")


def _psnr(a: torch.Tensor, b: torch.Tensor) -> float:
    mse = torch.mean((a.clamp(0, 1) - b) ** 2, dim=(1, 2, 3))
    return float(torch.mean(10 * torch.log10(1.0 / mse.clamp_min(1e-10))))


def split_frames(config: TrainConfig, frames: list) -> tuple[list, list]:
    """(training, held-out) frames: the first ``val_fraction`` of a permutation seeded by
    ``config.seed`` hold out (folders load in name order, so a tail would hold out one
    source only). Runs of one seed and data hold out the same frames; runs of two seeds
    hold out different ones, so each trains on most of the other's (see
    :func:`held_out_indices`)."""
    order, n_val = _split_order(config, len(frames))
    return [frames[i] for i in order[n_val:]], [frames[i] for i in order[:n_val]]


def held_out_indices(config: TrainConfig, count: int) -> np.ndarray:
    """Indices of the frames (of ``count``, as loaded) the run holds out, in its order."""
    order, n_val = _split_order(config, count)
    return order[:n_val]


def _split_order(config: TrainConfig, count: int) -> tuple[np.ndarray, int]:
    n_val = max(1, int(round(count * config.val_fraction)))
    return np.random.default_rng(config.seed).permutation(count), n_val


def look_mix(config: TrainConfig) -> LookMix | None:
    """The run's mix of looks, or None for the chapter's streaks alone."""
    if not config.mix:
        return None
    return LookMix.of(config.looks, exclude=config.exclude_looks, downpour=config.downpour)


def validation_pairs(
    config: TrainConfig, val_frames: list, *, patch_px: int | None = None
) -> RainPairs:
    """The run's validation: ``config.val_items`` crops of the held-out frames with fixed
    seeds, no flips or jitter (``patch_px`` overrides the crop size, so that runs trained
    on crops of two sizes can be compared on one set)."""
    mix = look_mix(config)
    return RainPairs(
        val_frames,
        patch_px=patch_px or config.patch_px,
        length=config.val_items,
        seed=10_000 + config.seed,
        flips=False,
        jitter=0.0,
        fog=config.fog,
        scale_min=config.scale_min,
        looks=mix,
    )


def training_pairs(config: TrainConfig, frames_train: list) -> tuple[RainPairs, np.ndarray]:
    """The run's training crops (``steps * batch`` of them over ``frames_train``) and the
    order they are drawn in, both from ``config.draw_seed`` (default: ``config.seed``)."""
    # the held-out frames follow --seed alone, so that a warm start on fresh rain
    # (another draw seed) is still validated on frames no run of that seed trained on
    draws = config.seed if config.draw_seed is None else config.draw_seed
    pairs = RainPairs(
        frames_train,
        patch_px=config.patch_px,
        length=config.steps * config.batch,
        fog=config.fog,
        scale_min=config.scale_min,
        looks=look_mix(config),
        dry=config.dry,
        camera_jitter=config.camera_jitter,
        soften=config.soften,
        night=config.night,
        seed=draws,
    )
    return pairs, np.random.default_rng(draws).permutation(len(pairs))


def train(config: TrainConfig, *, resume: bool = False, progress: bool = True) -> dict:
    """Train, validate every ``val_every`` steps, checkpoint, and write the curve.

    Writes ``out/last.pt``, ``out/best.pt`` (by validation PSNR), ``out/config.json``,
    ``out/curve.csv`` and ``out/curve.png``.

    Returns:
        A summary: steps, best validation PSNR, seconds, parameters.
    """
    from tqdm import tqdm

    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    out = Path(config.out)
    if resume and not (out / "last.pt").exists():
        raise ClearlaneError(
            f"{out}: nothing to resume (no last.pt there); drop --resume to start afresh"
        )
    if not config.data:
        raise ClearlaneError("no training data: pass clean frames or videos (--data)")
    frames = load_clean_frames(
        config.data, video_stride=config.video_stride, max_frames=config.max_frames
    )
    if len(frames) < 2:
        raise ClearlaneError("need at least two clean frames to hold one out for validation")
    frames_train, val_frames = split_frames(config, frames)
    out.mkdir(parents=True, exist_ok=True)  # only once the data is known to be usable
    train_ds, order = training_pairs(config, frames_train)
    val_ds = validation_pairs(config, val_frames)
    model = create_model(config.variant, **config.model_args)
    warm = warm_start_record(config.init)
    if config.init and not (resume and (out / "last.pt").exists()):
        widened = warm_start(model, config.init)
        if warm is not None and widened is not None:  # its new channels start untrained
            warm["widened_from_channels"] = widened
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    start, best, history = 0, -math.inf, []
    if resume and (out / "last.pt").exists():
        model, ckpt = load_checkpoint(out / "last.pt")
        opt = torch.optim.Adam(model.parameters(), lr=config.lr)
        if "optimizer" in ckpt:
            opt.load_state_dict(ckpt["optimizer"])
        start = int(ckpt["step"])
        best = float(ckpt["meta"].get("best_val_psnr", -math.inf))
        history = list(ckpt["meta"].get("history", []))
        # resuming needs no --init: the run keeps the warm start it began from, so the
        # exported model still says how many steps its weights have had
        warm = ckpt["meta"].get("warm_start") or warm
        if not config.init:
            began = (ckpt["meta"].get("train_config") or {}).get("init") or ""
            config = replace(config, init=began)
    sources = training_sources(config.data)
    (out / "config.json").write_text(json.dumps(asdict(config), indent=2))
    val = _batch(val_ds, np.arange(len(val_ds)))
    t0 = time.perf_counter()
    bar = tqdm(
        range(start, config.steps),
        initial=start,
        total=config.steps,
        desc="train",
        disable=None if progress else True,
        dynamic_ncols=True,
    )
    running = []
    for step in bar:
        lr = config.lr_min + 0.5 * (config.lr - config.lr_min) * (
            1 + math.cos(math.pi * step / config.steps)
        )
        for g in opt.param_groups:
            g["lr"] = lr
        model.train()
        rainy, clean, rain = _batch(
            train_ds, order[step * config.batch : (step + 1) * config.batch]
        )
        derained, rains = model(rainy)
        weight = marking_weight(clean, extra=config.mark_weight) if config.mark_weight else None
        loss = stagewise_loss(
            rains,
            rain,
            ssim_weight=config.ssim_weight,
            derained=derained,
            clean=clean,
            weight=weight,
            per_item_log=config.loss == "psnr",
        )
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        running.append(_psnr(derained.detach(), clean))
        bar.set_postfix(loss=f"{loss.item():.4f}", psnr=f"{np.mean(running[-50:]):.2f}")
        if (step + 1) % config.val_every == 0 or step + 1 == config.steps:
            model.eval()
            with torch.no_grad():
                v_psnr = _psnr(model(val[0])[0], val[1])
            in_psnr = _psnr(val[0], val[1])
            history.append(
                {
                    "step": step + 1,
                    "loss": float(loss.item()),
                    "train_psnr": float(np.mean(running[-config.val_every :])),
                    "val_psnr": v_psnr,
                    "val_input_psnr": in_psnr,
                    "lr": lr,
                }
            )
            meta = {
                "history": history,
                "best_val_psnr": max(best, v_psnr),
                "train_config": asdict(config),
                "frames": len(frames),
                "sources": sources,
                "warm_start": warm,
            }
            save_checkpoint(
                out / "last.pt",
                model,
                variant=config.variant,
                meta=meta,
                optimizer=opt,
                step=step + 1,
            )
            if v_psnr > best:
                best = v_psnr
                save_checkpoint(
                    out / "best.pt", model, variant=config.variant, meta=meta, step=step + 1
                )
            _write_curve(out, history)
    bar.close()
    best_step = max(history, key=lambda h: h["val_psnr"])["step"] if history else None
    return {
        "steps": config.steps,
        "best_val_psnr": best,
        "best_step": best_step,  # of this run's validations (a resumed run's own)
        "val_input_psnr": history[-1]["val_input_psnr"] if history else None,
        "seconds": time.perf_counter() - t0,
        "parameters": count_parameters(model),
        "out": str(out),
    }


def warm_start_record(init: str) -> dict | None:
    """Where a warm start came from and how many steps those weights had had."""
    if not init:
        return None
    prior = None
    try:
        if init.endswith(".onnx"):
            meta = json.loads(Path(init).with_suffix(".json").read_text())
            prior = meta.get("trained_steps") if isinstance(meta, dict) else None
        elif init.endswith(".pt"):  # a checkpoint: its own steps, and its warm start's
            ckpt = torch.load(init, map_location="cpu", weights_only=True)
            before = ((ckpt.get("meta") or {}).get("warm_start") or {}).get("trained_steps")
            prior = int(ckpt.get("step", 0)) + (before if isinstance(before, int) else 0)
    except (OSError, ValueError, RuntimeError, AttributeError):
        pass
    return {"from": init, "trained_steps": prior if isinstance(prior, int) else None}


def _write_curve(out: Path, history: list[dict]) -> None:
    with open(out / "curve.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(history[0]))
        w.writeheader()
        w.writerows(history)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=110)
    steps = [h["step"] for h in history]
    ax.plot(steps, [h["train_psnr"] for h in history], label="train PSNR")
    ax.plot(steps, [h["val_psnr"] for h in history], label="validation PSNR")
    ax.plot(steps, [h["val_input_psnr"] for h in history], "--", label="validation input")
    ax.set_xlabel("step")
    ax.set_ylabel("PSNR RGB (dB)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "curve.png")
    plt.close(fig)
