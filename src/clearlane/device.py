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
        raise ClearlaneError(f"device {device!r} (--device): use {', '.join(DEVICES)}")
    if device == "cpu":
        return [_CPU]
    available = ort.get_available_providers()
    if device == "cuda" and _CUDA not in available:
        raise ClearlaneError(
            "device 'cuda' (--device): this onnxruntime has no CUDA provider (it has "
            f"{', '.join(available)}); install onnxruntime-gpu with a CUDA runtime, or use "
            "--device auto"
        )
    return ([_CUDA] if _CUDA in available else []) + [_CPU]


def session(path, options, device: str = "auto", *, channels: int | None = None):
    """An ``InferenceSession`` of ``path`` on ``device``. With ``auto``, a GPU provider that
    is listed but cannot start (no GPU, a driver mismatch) falls back to the CPU.
    ``channels``: the model's feature channels, for :func:`unblocked_optimizers`.

    Raises:
        Whatever onnxruntime raises for a model it cannot load.
    """
    import onnxruntime as ort

    chosen = providers(device)
    off = unblocked_optimizers(channels)
    extra = {"disabled_optimizers": off} if off else {}
    try:
        return ort.InferenceSession(str(path), options, providers=chosen, **extra)
    except Exception:
        if device != "auto" or chosen == [_CPU]:
            raise
        return ort.InferenceSession(str(path), options, providers=[_CPU], **extra)


def nchwc_block(cpuinfo: str | None = None) -> int:
    """The channel block of onnxruntime's blocked (NCHWc) convolutions on this CPU: on x86,
    16 with AVX-512 and 8 otherwise (its kernels for AVX2 and for the SSE baseline alike);
    1 elsewhere, where onnxruntime's own choice stands. ``cpuinfo``: the text of
    ``/proc/cpuinfo`` (read when None)."""
    import platform

    if cpuinfo is None:
        if platform.machine().lower() not in ("x86_64", "amd64", "i686", "x86"):
            return 1
        try:
            with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
                cpuinfo = f.read(1 << 16)  # the first core's flags are enough
        except OSError:
            return 8
    flags = next(
        (ln.split(":", 1)[1].split() for ln in cpuinfo.splitlines() if ln.startswith("flags")), []
    )
    return 16 if "avx512f" in flags else 8


def unblocked_optimizers(channels: int | None, *, block: int | None = None) -> list[str]:
    """The onnxruntime optimisers to turn off for a network of ``channels`` feature
    channels: the NCHWc layout when its block does not divide them. The blocked layout
    pads the channels to whole blocks and adds reorders around each squeeze-and-excitation
    product (which it cannot hold blocked); for ``rrbc_fast``'s 12 channels on AVX2 (blocks
    of 8) that made a road box 1.35x slower, while ``rrbc_fast_s2``'s 24 ran 1.2x faster
    with it (docs/benchmarks.md, session 21). ``block``: :func:`nchwc_block` when None."""
    if not isinstance(channels, int) or isinstance(channels, bool) or channels < 1:
        return []  # a model that does not say: onnxruntime's own choice
    block = nchwc_block() if block is None else block
    return ["NchwcTransformer"] if block > 1 and channels % block else []
