"""RRBC variants at tiny width on CPU: shapes, gradients, learning, ONNX parity."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from clearlane.derain.model import (  # noqa: E402
    RRBC,
    count_parameters,
    create_model,
    dilations_for_depth,
    list_models,
    marking_weight,
    stagewise_loss,
)
from clearlane.errors import ClearlaneError  # noqa: E402

TINY = {"channels": 6, "stages": 2}


def test_table2_dilations():
    assert dilations_for_depth(7) == [1, 2, 4, 8, 16, 1]
    assert dilations_for_depth(5) == [1, 2, 4, 1]
    with pytest.raises(ValueError):
        dilations_for_depth(3)


def test_registry_has_the_chapters_variants_and_the_fast_one():
    assert {"rrbc_gru_d7", "rrbc_lstm_d5", "rrbc_lstm_d7", "rrbc_none_d7", "rrbc_fast"} <= set(
        list_models()
    )
    with pytest.raises(ClearlaneError, match="rrbc_lstm_d7"):
        create_model("rrbc_transformer")


@pytest.mark.parametrize("name", list_models())
def test_every_variant_runs_forward_and_backward(name):
    torch.manual_seed(0)
    model = create_model(name, **TINY)
    m = model.multiple_px  # odd sizes otherwise: fully convolutional, no padding
    x = torch.rand(2, 3, 37 // m * m, 45 // m * m)
    derained, rains = model(x)
    assert derained.shape == x.shape and len(rains) == model.stages
    target = torch.rand_like(x) * 0.1
    loss = stagewise_loss(rains, target)
    loss.backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    assert torch.isfinite(derained).all()


def test_the_decibel_loss_weighs_each_crop_alike_and_is_minus_their_mean_psnr():
    target = torch.zeros(2, 3, 8, 8)
    heavy, light = torch.full((1, 3, 8, 8), 0.1), torch.full((1, 3, 8, 8), 0.01)  # 20, 40 dB
    rains = [torch.cat([heavy, light]).requires_grad_()]
    pooled, per_item = (
        stagewise_loss(rains, target),
        stagewise_loss(rains, target, per_item_log=True),
    )
    # minus the mean PSNR over 10, the 1e-5 floor lowering the 40 dB crop's a little
    expected = (np.log10(0.01 + 1e-5) + np.log10(1e-4 + 1e-5)) / 2
    assert float(per_item) == pytest.approx(expected, abs=1e-4)
    assert -3.0 < expected < -2.97
    g_pooled = torch.autograd.grad(pooled, rains)[0].abs().flatten(1).mean(1)
    g_item = torch.autograd.grad(per_item, rains)[0]
    # pooled, the heavy crop's gradient is 10x the light one's; per item in dB, 1/10
    assert float(g_pooled[0] / g_pooled[1]) == pytest.approx(10, rel=1e-3)
    ratio = g_item.abs().flatten(1).mean(1)
    # d log(m)/dx = (dm/dx) / m: 10x the error over 100x (+ the floor) the mean square
    assert float(ratio[0] / ratio[1]) == pytest.approx(10 * (1e-4 + 1e-5) / (0.01 + 1e-5), rel=1e-3)


def test_untrained_model_is_the_identity():
    model = create_model("rrbc_lstm_d5", **TINY).eval()
    x = torch.rand(1, 3, 24, 24)
    with torch.no_grad():
        assert torch.equal(model(x)[0], x)


def test_recurrence_carries_state_across_stages():
    torch.manual_seed(1)
    model = create_model("rrbc_lstm_d5", channels=6, stages=3)
    for p in model.decode.parameters():
        torch.nn.init.normal_(p, std=0.1)
    _, rains = model(torch.rand(1, 3, 20, 20))
    assert not torch.allclose(rains[1], rains[2])


def test_a_few_steps_lower_the_loss_on_a_fixed_batch():
    torch.manual_seed(2)
    model = create_model("rrbc_fast", channels=12)
    # smooth backgrounds and thin vertical streaks: the streaks are learnable, as in real rain
    clean = torch.nn.functional.interpolate(
        torch.rand(4, 3, 4, 4) * 0.6, size=(32, 32), mode="bilinear", align_corners=False
    )
    rain = torch.zeros(4, 3, 32, 32)
    cols = torch.randint(0, 32, (4, 6))
    for i in range(4):
        rain[i, :, 4:28, cols[i]] = 0.35
    rainy = (clean + rain).clamp(0, 1)
    target = rainy - clean
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(120):
        _, rains = model(rainy)
        loss = stagewise_loss(rains, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]


def test_ssim_term_is_an_option():
    model = create_model("rrbc_fast", channels=4)
    x = torch.rand(1, 3, 32, 32)
    derained, rains = model(x)
    plain = stagewise_loss(rains, torch.zeros_like(x))
    with_ssim = stagewise_loss(
        rains, torch.zeros_like(x), ssim_weight=1.0, derained=derained, clean=x * 0.5
    )
    assert with_ssim > plain


def test_marking_weight_falls_on_thin_bright_lines_only():
    clean = torch.full((2, 3, 64, 64), 0.35)
    clean[..., 20:24] = 0.9  # a lane line, 4 px
    clean[..., 40:64] = 0.8  # sunlit concrete, wide
    w = marking_weight(clean, extra=8.0)
    assert w.shape == (2, 1, 64, 64)
    assert torch.all(w[..., 18:26] == 9.0)  # the line and 2 px of its edges
    assert torch.all(w[..., :15] == 1.0) and torch.all(w[..., 44:] == 1.0)


def test_a_weighted_loss_counts_errors_on_the_weighted_pixels_more():
    target = torch.zeros(1, 3, 16, 16)
    err = torch.zeros(1, 3, 16, 16)
    err[..., 5] = 0.1  # the network took something from column 5
    weight = torch.ones(1, 1, 16, 16)
    assert stagewise_loss([err], target, weight=weight) == pytest.approx(
        float(stagewise_loss([err], target))
    )
    weight[..., 5] = 9.0
    assert stagewise_loss([err], target, weight=weight) == pytest.approx(
        9 * float(stagewise_loss([err], target))
    )


def test_onnx_export_matches_torch(tmp_path):
    pytest.importorskip("onnxruntime")
    from clearlane.derain.export import export_onnx
    from clearlane.derain.infer import Derainer

    torch.manual_seed(3)
    model = create_model("rrbc_lstm_d5", channels=6, stages=2)
    for p in model.decode.parameters():
        torch.nn.init.normal_(p, std=0.05)
    path = export_onnx(model, tmp_path / "m.onnx", variant="rrbc_lstm_d5", meta={"note": "t"})
    net = Derainer(path)
    x = np.random.default_rng(0).random((40, 56, 3), dtype=np.float32)
    ours = net.derain_float(x)
    with torch.no_grad():
        ref = model(torch.from_numpy(x.transpose(2, 0, 1)[None].copy()))[0].clamp(0, 1)
    diff = np.abs(ours - ref[0].numpy().transpose(1, 2, 0))
    # float32 kernels accumulate differently in the two runtimes, most at the zero-padded
    # border: half a grey level at most there, a tenth inside
    assert diff.max() < 2e-3 and diff[4:-4, 4:-4].max() < 4e-4 and diff.mean() < 5e-5
    assert net.meta["parameters"] == count_parameters(model)


def test_a_space_to_depth_export_matches_torch_and_stays_in_onnxruntimes_conv_layout(tmp_path):
    """pixel_(un)shuffle exports as one-hot (transposed) convolutions, the squeeze as
    GlobalAveragePool, and stage 1 reads O itself: the same numbers, none of the reshape,
    transpose or reduce ops that took a tenth of the fast model's time, and the weights
    still load back by name (a warm start from the .onnx)."""
    onnx = pytest.importorskip("onnx")
    from clearlane.derain.export import export_onnx, load_onnx_weights
    from clearlane.derain.infer import Derainer

    torch.manual_seed(4)
    model = create_model("rrbc_fast_s2", channels=8)
    for p in model.decode.parameters():
        torch.nn.init.normal_(p, std=0.05)
    path = export_onnx(model, tmp_path / "m.onnx", variant="rrbc_fast_s2", meta={})
    ops = {n.op_type for n in onnx.load(str(path)).graph.node}
    assert not ops & {"Transpose", "Reshape", "ReduceMean", "DepthToSpace", "ConstantOfShape"}
    assert {"ConvTranspose", "GlobalAveragePool"} <= ops
    x = np.random.default_rng(1).random((36, 50, 3), dtype=np.float32)
    with torch.no_grad():
        ref = model(torch.from_numpy(x.transpose(2, 0, 1)[None].copy()))[0].clamp(0, 1)
    ours = Derainer(path).session.run(None, {"rainy": x.transpose(2, 0, 1)[None].copy()})[0]
    assert np.abs(ours - ref.numpy()).max() < 1e-4
    again = load_onnx_weights(create_model("rrbc_fast_s2", channels=8), path)
    for a, b in zip(model.state_dict().values(), again.state_dict().values()):
        assert torch.equal(a, b)


def test_space_to_depth_weights_move_pixels_as_pixel_unshuffle_orders_them():
    from clearlane.derain.model import _one_hot_blocks

    x = torch.rand(2, 3, 8, 10)
    w = _one_hot_blocks(3, 2, x)
    unshuffled = torch.nn.functional.conv2d(x, w, stride=2)
    assert torch.equal(unshuffled, torch.nn.functional.pixel_unshuffle(x, 2))
    assert torch.equal(torch.nn.functional.conv_transpose2d(unshuffled, w, stride=2), x)


def test_checkpoint_round_trip(tmp_path):
    from clearlane.derain.export import load_checkpoint, save_checkpoint

    model = create_model("rrbc_gru_d7", **TINY)
    save_checkpoint(tmp_path / "c.pt", model, variant="rrbc_gru_d7", meta={"data": "x"}, step=5)
    again, ckpt = load_checkpoint(tmp_path / "c.pt")
    assert isinstance(again, RRBC) and ckpt["step"] == 5
    for a, b in zip(model.state_dict().values(), again.state_dict().values()):
        assert torch.equal(a, b)


def test_corrupt_checkpoint_is_a_clear_error(tmp_path):
    from clearlane.derain.export import load_checkpoint

    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ClearlaneError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "bad.pt")


def test_lstm_gates_start_open():
    layer = create_model("rrbc_lstm_d5", channels=4).layers[0]
    c = layer.w.out_channels // 4
    assert (layer.w.bias[: 3 * c] > 0.5).all()


def test_a_crafted_checkpoint_cannot_run_code(tmp_path):
    """weights_only loading: a pickle that calls a function on load is refused, not run."""
    import pickle

    from clearlane.derain.export import load_checkpoint

    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    with open(tmp_path / "evil.pt", "wb") as fh:
        pickle.dump({"format": "clearlane.rrbc/1", "x": Payload()}, fh)
    with pytest.raises(ClearlaneError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "evil.pt")
    assert not marker.exists()


def test_onnx_weights_warm_start_a_model(tmp_path):
    from clearlane.derain.export import export_onnx, load_onnx_weights

    torch.manual_seed(1)
    model = create_model("rrbc_fast")
    for p in model.parameters():
        torch.nn.init.normal_(p, std=0.1)
    path = export_onnx(model, tmp_path / "m.onnx", variant="rrbc_fast", meta={})
    again = load_onnx_weights(create_model("rrbc_fast"), path)
    for (k, a), b in zip(model.state_dict().items(), again.state_dict().values()):
        assert torch.equal(a, b), k
    with pytest.raises(ClearlaneError, match="do not fit"):
        load_onnx_weights(create_model("rrbc_fast", channels=8), path)


def test_widening_keeps_the_function_and_leaves_the_new_channels_to_train(tmp_path):
    from clearlane.derain.export import export_onnx, load_onnx_weights

    torch.manual_seed(2)
    narrow = create_model("rrbc_fast_s2")
    for p in narrow.parameters():
        torch.nn.init.normal_(p, std=0.1)
    path = export_onnx(narrow, tmp_path / "n.onnx", variant="rrbc_fast_s2", meta={})
    wide = load_onnx_weights(create_model("rrbc_wide_s2"), path, widen=True)
    x = torch.rand(2, 3, 40, 56)
    with torch.no_grad():
        a, b = narrow(x)[0], wide(x)[0]
    assert torch.allclose(a, b, atol=1e-5)
    # the new channels are not dead: a step of training moves the output
    loss = (wide(x)[0] - x * 0.5).pow(2).mean()
    loss.backward()
    grad = wide.decode.weight.grad[:, 24:]
    assert grad.abs().max() > 0
    # without the flag, or into a narrower model, the shapes must match
    with pytest.raises(ClearlaneError, match="do not fit"):
        load_onnx_weights(create_model("rrbc_wide_s2"), path)
    with pytest.raises(ClearlaneError, match="do not fit"):
        load_onnx_weights(create_model("rrbc_fast_s2", channels=16), path, widen=True)
    # nor from any other model whose weights a slice would fit: another space-to-depth
    # factor, depth, stage count or recurrence computes something else
    others = {
        "s1": create_model("rrbc_fast", channels=8),
        "deeper": create_model("rrbc_fast_s2", depth=6),
        "stages": create_model("rrbc_fast_s2", stages=3),
        "gru": create_model("rrbc_gru_d7", channels=8, depth=5, stages=2, space_to_depth=2),
    }
    for name, other in others.items():
        p = export_onnx(other, tmp_path / f"{name}.onnx", variant="x", meta={})
        with pytest.raises(ClearlaneError, match="do not fit"):
            load_onnx_weights(create_model("rrbc_wide_s2"), p, widen=True)
    # and a deeper model's weights do not load into a shallower one, widened or not
    with pytest.raises(ClearlaneError, match="do not fit"):
        load_onnx_weights(create_model("rrbc_fast_s2"), tmp_path / "deeper.onnx")


def test_space_to_depth_sees_twice_as_far_and_takes_odd_sizes_through_the_derainer(tmp_path):
    from clearlane.derain.export import export_onnx
    from clearlane.derain.infer import Derainer

    fast, s2 = create_model("rrbc_fast"), create_model("rrbc_fast_s2")
    assert s2.receptive_field == 2 * fast.receptive_field
    assert create_model("rrbc_fast_s4").receptive_field == 4 * fast.receptive_field
    for p in s2.decode.parameters():
        torch.nn.init.normal_(p, std=0.05)
    net = Derainer(export_onnx(s2, tmp_path / "s2.onnx", variant="rrbc_fast_s2", meta={}))
    img = np.random.default_rng(0).integers(0, 256, (37, 45, 3), dtype=np.uint8)
    assert net(img).shape == img.shape  # padded to whole 2x2 blocks and cropped back
    x = np.random.default_rng(1).random((38, 46, 3), dtype=np.float32)
    with torch.no_grad():
        ref = s2(torch.from_numpy(x.transpose(2, 0, 1)[None].copy()))[0].clamp(0, 1)
    assert np.abs(net.derain_float(x) - ref[0].numpy().transpose(1, 2, 0)).max() < 2e-3
