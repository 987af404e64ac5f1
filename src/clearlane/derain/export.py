"""Checkpoints and ONNX export of RRBC models (needs PyTorch and onnx)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import torch

from ..io.writers import write_text
from .model import RRBC, count_parameters, create_model

FORMAT = "clearlane.rrbc/1"


class _DerainedOnly(torch.nn.Module):
    """Export wrapper: only B = O - R_M leaves the graph."""

    def __init__(self, model: RRBC) -> None:
        super().__init__()
        self.model = model

    def forward(self, rainy: torch.Tensor) -> torch.Tensor:
        return self.model(rainy)[0].clamp(0.0, 1.0)


def save_checkpoint(
    path: str | Path, model: RRBC, *, variant: str, meta: dict, optimizer=None, step: int = 0
) -> Path:
    """Weights plus the metadata that travels with them (variant, arguments, data, steps)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "variant": variant,
        "config": model.config,
        "step": step,
        "meta": meta,
        "state_dict": model.state_dict(),
    }
    if optimizer is not None:
        payload["optimizer"] = optimizer.state_dict()
    tmp = path.with_name(path.name + ".part")
    torch.save(payload, tmp)
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path) -> tuple[RRBC, dict]:
    """The model (eval mode) and the checkpoint dict; clear errors for bad files."""
    from ..errors import ClearlaneError

    p = Path(path)
    if not p.is_file():
        raise ClearlaneError(f"{p}: no such checkpoint")
    try:
        # weights_only: a crafted pickle must not run code; ours hold tensors and plain data
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many kinds for a damaged file
        raise ClearlaneError(f"{p}: not a readable checkpoint ({type(e).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ClearlaneError(f"{p}: not a clearlane RRBC checkpoint")
    model = create_model(ckpt["variant"], **ckpt["config"])
    model.load_state_dict(ckpt["state_dict"])
    return model.eval(), ckpt


def load_onnx_weights(model: RRBC, path: str | Path, *, widen: bool = False) -> RRBC:
    """Copy an exported model's weights into ``model`` (the same variant and arguments): a
    warm start from the shipped ``.onnx`` files, which carry no checkpoint.

    With ``widen``, a model with more channels per layer than the file's takes them too
    (:func:`fit_weights`): it starts as the same function and trains the new channels.

    Raises:
        ClearlaneError: unreadable file, or weights that do not fit ``model``.
    """
    found, config = _onnx_weights(path)
    fit_weights(model, found, source=str(path), widen=widen, source_config=config)
    return model


def _onnx_weights(path: str | Path) -> tuple[dict, dict | None]:
    """(the initializers of an exported model by parameter name, its metadata's model
    config or None)."""
    import onnx
    from onnx import numpy_helper

    from ..errors import ClearlaneError

    p = Path(path)
    try:
        graph = onnx.load(str(p)).graph
    except Exception as e:
        raise ClearlaneError(f"{p}: not a readable ONNX model ({type(e).__name__})") from None
    found = {
        i.name.removeprefix("model."): torch.from_numpy(numpy_helper.to_array(i).copy())
        for i in graph.initializer
    }
    try:
        config = json.loads(p.with_suffix(".json").read_text()).get("config")
    except (OSError, ValueError, AttributeError):
        config = None  # no metadata: the weights can still load as they are, not widened
    return found, config if isinstance(config, dict) else None


def warm_start(model: RRBC, init: str | Path) -> int | None:
    """Load ``init`` (an exported ``.onnx`` or a training checkpoint) into ``model``,
    widened where ``model`` has more channels (:func:`fit_weights`).

    Returns:
        The channels the weights were widened from, or None when they loaded as they are.

    Raises:
        ClearlaneError: an unreadable file, or weights that do not fit ``model``.
    """
    if str(init).endswith(".onnx"):
        found, config = _onnx_weights(init)
    else:
        _, ckpt = load_checkpoint(init)
        found, config = ckpt["state_dict"], ckpt["config"]
    return fit_weights(model, found, source=str(init), widen=True, source_config=config)


def fit_weights(
    model: RRBC,
    found: dict,
    *,
    source: str,
    widen: bool = False,
    source_config: dict | None = None,
) -> int | None:
    """Load the tensors ``found`` (names as in ``model.state_dict()``) into ``model``, widened
    where ``widen`` allows it: the weights' model (``source_config``, as in a checkpoint or
    an export's metadata) must then be ``model``'s but for fewer channels, without
    recurrence (:func:`widen_state`).

    Returns:
        The channels widened from, or None when the weights loaded as they are.

    Raises:
        ClearlaneError: weights that do not fit ``model``, or names it does not have.
    """
    from ..errors import ClearlaneError

    own = model.state_dict()
    missing = [k for k in own if k not in found or found[k].shape != own[k].shape]
    # a deeper model's extra layers would be dropped without a word
    extra = [k for k in found if k.split(".")[0] in ("layers", "se", "decode") and k not in own]
    if (missing or extra) and widen and _widenable(model.config, source_config):
        grown = None if extra else widen_state(own, found)
        if grown is not None:
            model.load_state_dict(grown)
            return int(source_config["channels"])
    if missing or extra:
        raise ClearlaneError(
            f"{source}: weights do not fit this model (first mismatch: {(missing or extra)[0]}); "
            "use the same variant and model arguments"
            + (", or only more channels of a model without recurrence" if widen else "")
        )
    model.load_state_dict({k: found[k] for k in own})
    return None


def _widenable(config: dict, source_config: dict | None) -> bool:
    """The weights' model is ``config``'s with fewer channels, and neither has recurrence."""
    if not isinstance(source_config, dict) or config.get("recurrence") != "none":
        return False
    rest = {k: v for k, v in config.items() if k != "channels"}
    theirs = {k: v for k, v in source_config.items() if k != "channels"}
    channels = source_config.get("channels")
    return rest == theirs and isinstance(channels, int) and channels < config["channels"]


def widen_state(own: dict, found: dict) -> dict | None:
    """``own`` (a wider model's fresh state) with a narrower model's weights ``found`` in its
    leading channels, so that the wider model computes what the narrower one did
    (function-preserving widening, after Chen et al.'s Net2Net, 2016).

    Each tensor's first axis is the output channels and its second the input channels. An
    old output channel keeps its weights and reads nothing from a new input channel (those
    weights are zero). A new output channel keeps its fresh random weights: it reads
    everything, and what it produces reaches the old channels only through zero weights,
    which training then grows. That holds through the plain layers, the squeeze-and-
    excitation's two 1x1 layers and the decoder, whose outputs keep their size. Recurrent
    layers stack their gates along the first axis, so they cannot be widened this way.

    Only for weights of the same model but for fewer channels (:func:`fit_weights` checks
    the two configs first: another depth, stage count, recurrence or space-to-depth factor
    would fit a slice too and compute something else). Returns None when some tensor is
    missing or is not a leading slice of its wider twin.
    """
    out = {}
    for k, new in own.items():
        old = found.get(k)
        if old is None or old.dim() != new.dim():
            return None
        if any(o > n for o, n in zip(old.shape, new.shape)):
            return None
        t = new.clone()
        if t.dim() >= 2:
            t[: old.shape[0], old.shape[1] :] = 0
        t[tuple(slice(0, n) for n in old.shape)] = old
        out[k] = t
    return out


def export_onnx(
    model: RRBC,
    path: str | Path,
    *,
    variant: str,
    meta: dict,
    sample_size: tuple[int, int] = (128, 128),
) -> Path:
    """Write ``path`` (.onnx, dynamic batch/height/width) and ``path.json`` metadata.

    The graph takes (N, 3, H, W) float32 RGB in 0..1 and returns the derained image, clamped.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    w, h = sample_size
    m = model.multiple_px
    x = torch.rand(1, 3, h // m * m, w // m * m)
    wrapper = _DerainedOnly(model.eval())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            wrapper,
            (x,),
            str(path),
            input_names=["rainy"],
            output_names=["derained"],
            dynamic_axes={"rainy": {0: "n", 2: "h", 3: "w"}, "derained": {0: "n", 2: "h", 3: "w"}},
            opset_version=17,
            dynamo=False,
        )
    info = {
        "format": FORMAT,
        "variant": variant,
        "config": model.config,
        "parameters": count_parameters(model),
        "input": {
            "layout": "NCHW",
            "colour_order": "RGB",
            "value_range": [0.0, 1.0],
            "dtype": "float32",
        },
        "receptive_field_px": model.receptive_field,
        "multiple_px": model.multiple_px,
        **meta,
    }
    write_text(path.with_suffix(".json"), json.dumps(info, indent=2))
    return path
