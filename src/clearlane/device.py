"""Where onnxruntime runs the deraining network: ``--device auto|cpu|cuda``."""

from __future__ import annotations

from .errors import ClearlaneError

DEVICES = ("auto", "cpu", "cuda")
_CUDA, _CPU = "CUDAExecutionProvider", "CPUExecutionProvider"


def providers(device: str = "auto") -> list[str]:
    """onnxruntime execution providers for ``device``, in order of preference.

    ``auto`` takes CUDA when this onnxruntime has it (the ``onnxruntime-gpu`` build) and
    the CPU otherwise; ``cuda`` insists on it; ``cpu`` never uses it. The CPU provider is
    always last, so that nodes a GPU provider leaves out still run.

    Raises:
        ClearlaneError: an unknown device, or ``cuda`` without a CUDA provider.
    """
    import onnxruntime as ort

    if device not in DEVICES:
        raise ClearlaneError(f"--device {device}: use {', '.join(DEVICES)}")
    if device == "cpu":
        return [_CPU]
    available = ort.get_available_providers()
    if device == "cuda" and _CUDA not in available:
        raise ClearlaneError(
            "--device cuda: this onnxruntime has no CUDA provider (it has "
            f"{', '.join(available)}); install onnxruntime-gpu with a CUDA runtime, or use "
            "--device auto"
        )
    return ([_CUDA] if _CUDA in available else []) + [_CPU]


def session(path, options, device: str = "auto"):
    """An ``InferenceSession`` of ``path`` on ``device``. With ``auto``, a GPU provider that
    is listed but cannot start (no GPU, a driver mismatch) falls back to the CPU.

    Raises:
        Whatever onnxruntime raises for a model it cannot load.
    """
    import onnxruntime as ort

    chosen = providers(device)
    try:
        return ort.InferenceSession(str(path), options, providers=chosen)
    except Exception:
        if device != "auto" or chosen == [_CPU]:
            raise
        return ort.InferenceSession(str(path), options, providers=[_CPU])
