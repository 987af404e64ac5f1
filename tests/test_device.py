"""--device: provider selection and fallback (this machine has no GPU: the CUDA provider
is faked where a test needs it)."""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import pytest

from clearlane.derain.infer import Derainer
from clearlane.device import providers
from clearlane.errors import ClearlaneError

CUDA, CPU = "CUDAExecutionProvider", "CPUExecutionProvider"


@pytest.fixture
def fake_cuda(monkeypatch):
    """onnxruntime lists a CUDA provider (as onnxruntime-gpu does), but it cannot start."""
    monkeypatch.setattr(ort, "get_available_providers", lambda: [CUDA, CPU])
    real = ort.InferenceSession
    tried = []

    def session(path, options=None, providers=None, **kw):
        tried.append(list(providers or []))
        if providers and CUDA in providers:
            raise RuntimeError("CUDA failure 100: no CUDA-capable device is detected")
        return real(path, options, providers=providers, **kw)

    monkeypatch.setattr(ort, "InferenceSession", session)
    return tried


def test_auto_prefers_cuda_when_listed_and_cpu_otherwise(monkeypatch):
    monkeypatch.setattr(ort, "get_available_providers", lambda: [CUDA, CPU])
    assert providers("auto") == [CUDA, CPU] and providers("cuda") == [CUDA, CPU]
    assert providers("cpu") == [CPU]
    monkeypatch.setattr(ort, "get_available_providers", lambda: [CPU])
    assert providers("auto") == [CPU]


def test_cuda_without_a_cuda_provider_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(ort, "get_available_providers", lambda: [CPU])
    with pytest.raises(ClearlaneError, match=r"device 'cuda' \(--device\).*onnxruntime-gpu"):
        Derainer("rrbc_fast", device="cuda")
    with pytest.raises(ClearlaneError, match=r"device 'gpu' \(--device\)"):
        providers("gpu")


def test_auto_falls_back_to_the_cpu_when_cuda_cannot_start(fake_cuda):
    net = Derainer("rrbc_fast", device="auto")
    assert fake_cuda[0] == [CUDA, CPU] and fake_cuda[-1] == [CPU]
    assert net.device_used == "cpu" and net.providers == [CPU]
    out = net(np.full((64, 96, 3), 120, np.uint8))
    assert out.shape == (64, 96, 3)


def test_cuda_asked_for_does_not_fall_back_silently(fake_cuda):
    with pytest.raises(ClearlaneError, match="not a loadable ONNX model"):
        Derainer("rrbc_fast", device="cuda")


def test_a_lazy_network_a_dry_clip_never_needed_reports_no_device():
    net = Derainer("rrbc_fast", lazy=True)
    assert net.device_used is None
    net(np.full((32, 32, 3), 100, np.uint8))
    assert net.device_used == "cpu"


def test_the_blocked_layout_is_kept_only_where_its_block_divides_the_channels():
    from clearlane.device import nchwc_block, unblocked_optimizers

    avx2 = "processor\t: 0\nflags\t\t: fpu sse2 avx2 fma\n\nprocessor\t: 1\nflags\t\t: fpu\n"
    assert nchwc_block(avx2) == 8
    assert nchwc_block(avx2.replace("avx2", "avx2 avx512f")) == 16
    assert nchwc_block(avx2.replace("avx2", "sse4_1")) == 8  # the SSE kernels' blocks
    assert nchwc_block("processor\t: 0\n") == 8  # x86 flags that cannot be read
    assert unblocked_optimizers(12, block=8) == ["NchwcTransformer"]
    assert unblocked_optimizers(24, block=8) == unblocked_optimizers(48, block=16) == []
    assert unblocked_optimizers(24, block=16) == ["NchwcTransformer"]
    assert unblocked_optimizers(12, block=1) == []  # no blocked layout: nothing to turn off
    assert unblocked_optimizers(None) == unblocked_optimizers(True) == []


@pytest.mark.parametrize("model", ["rrbc_fast", "rrbc_fast_s2"])
def test_the_layout_chosen_is_the_one_run_and_leaves_the_output_as_it_was(model, tmp_path):
    """Turning the blocked layout off is a matter of speed alone; onnxruntime ignores an
    optimiser name it does not know, so the graph it ran is read back to see it was."""
    onnx = pytest.importorskip("onnx")
    from clearlane.device import nchwc_block, session

    net = Derainer(model, threads=1)
    x = np.random.default_rng(0).random((1, 3, 64, 96), dtype=np.float32)
    out, blocked_nodes = {}, {}
    for kind, channels in (("blocked", 48), ("plain", 7)):
        so = ort.SessionOptions()
        so.intra_op_num_threads = 1
        so.optimized_model_filepath = str(tmp_path / f"{kind}.onnx")
        out[kind] = session(net.path, so, "cpu", channels=channels).run(None, {"rainy": x})[0]
        graph = onnx.load(str(tmp_path / f"{kind}.onnx")).graph
        blocked_nodes[kind] = sum(n.domain == "com.microsoft.nchwc" for n in graph.node)
    if nchwc_block() > 1:  # x86: the blocked layout is there unless turned off
        assert blocked_nodes["plain"] == 0 < blocked_nodes["blocked"]
    assert np.abs(net.session.run(None, {"rainy": x})[0] - out["blocked"]).max() < 1e-5
    assert np.abs(out["plain"] - out["blocked"]).max() < 1e-5
