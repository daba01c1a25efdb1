"""Models: shapes, profiles, ablation switches, permutation invariance, checkpoints and their errors."""

from __future__ import annotations

import pytest
import torch
from model_fixtures import cloud_batch, trained_looking

from perception.models import (
    MODEL_NAMES,
    build_model,
    count_parameters,
    load_checkpoint,
    save_checkpoint,
)
from perception.models.blocks import (
    ContextualAnchorAttention,
    DepthwiseSeparable,
    LinearBNReLU,
    StarBlock,
    fuse_batchnorm,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


_x = cloud_batch


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_forward_shape_and_permutation_invariance(name):
    torch.manual_seed(0)
    model = build_model(name).eval()
    x = _x()
    perm = torch.randperm(x.shape[1], generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        out = model(x)
        out_perm = model(x[:, perm])
    assert out.shape == (2, 256, 4)
    torch.testing.assert_close(out_perm, out[:, perm], atol=1e-4, rtol=1e-4)


@pytest.mark.parametrize(
    "name,ablation",
    [(n, {}) for n in MODEL_NAMES] + [("pointsafnet", {"literal_blocks": True, "star_layers": [1, 2]})],
)
def test_fused_batchnorm_gives_the_eval_output(name, ablation):
    torch.manual_seed(0)
    model = build_model(name, **ablation)
    with torch.no_grad():  # non-trivial norms: running statistics of a few batches, random affine terms
        for i in range(3):
            model.train()(_x(4, 256, seed=10 + i) * (1 + i))
        for bn in (m for m in model.modules() if isinstance(m, torch.nn.BatchNorm1d)):
            bn.weight.uniform_(0.5, 1.5)
            bn.bias.uniform_(-0.3, 0.3)
    model.eval()
    fused = fuse_batchnorm(model)
    x = _x(2, 256, seed=1)
    with torch.no_grad():
        ref, out = model(x), fused(x)
    torch.testing.assert_close(out, ref, atol=1e-4, rtol=1e-4)
    assert not model.training and any(isinstance(m, torch.nn.BatchNorm1d) for m in model.modules())
    left = [m for m in fused.modules() if isinstance(m, torch.nn.BatchNorm1d)]
    # only a literal Star Block's first norm (after a convolution) stays
    literal_star = (
        sum(isinstance(m, StarBlock) for m in fused.modules()) if ablation.get("literal_blocks") else 0
    )
    assert len(left) == literal_star


def test_folded_depthwise_steps_give_the_eval_output():
    """The folded DSC layers and Star Blocks (`FoldedDepthwiseLinear`, `FoldedStarBlock`) compute what the
    blocks they replace compute, with trained-looking (non-identity) depthwise weights and norms."""
    from perception.models.blocks import FoldedDepthwiseLinear, FoldedStarBlock

    model = trained_looking("pointsafnet", 20)
    fused = fuse_batchnorm(model)
    kinds = [type(m) for m in fused.modules()]
    assert FoldedStarBlock in kinds and FoldedDepthwiseLinear in kinds
    assert StarBlock not in kinds and DepthwiseSeparable not in kinds
    x = _x(2, 256, seed=3)
    with torch.no_grad():
        ref, out = model(x), fused(x)
    torch.testing.assert_close(out, ref, atol=1e-4, rtol=1e-4)
    assert (out.argmax(-1) == ref.argmax(-1)).float().mean() > 0.999


def test_paper_profile_is_larger_and_runs():
    for name in MODEL_NAMES:
        assert count_parameters(build_model(name, profile="paper")) > count_parameters(build_model(name))
    model = build_model("pointsafnet", profile="paper").eval()
    with torch.no_grad():
        assert model(_x(1, 128)).shape == (1, 128, 4)


def test_pointsafnet_placements_and_ablation_switches():
    net = build_model("pointsafnet")
    kinds = [{type(m) for m in sa.modules()} for sa in net.sa]
    assert StarBlock in kinds[1] and StarBlock not in kinds[0] | kinds[2]
    assert ContextualAnchorAttention in kinds[2] and ContextualAnchorAttention not in kinds[0] | kinds[1]
    assert DepthwiseSeparable in kinds[2] and DepthwiseSeparable in kinds[1]  # DSC around the Star Block
    msg = build_model("pointnet2_msg")
    assert not any(t in {StarBlock, ContextualAnchorAttention, DepthwiseSeparable} for k in
                   [{type(m) for m in msg.modules()}] for t in k)  # fmt: skip
    alt = build_model("pointnet2_msg", dsc_layers=[1], star_layers=[3], caa_layers=[2])
    kinds = [{type(m) for m in sa.modules()} for sa in alt.sa]
    assert DepthwiseSeparable in kinds[0] and StarBlock in kinds[2] and ContextualAnchorAttention in kinds[1]
    lit = build_model("pointsafnet", literal_blocks=True).eval()
    x, perm = _x(1, 256), torch.randperm(256, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():  # canonical grouping order: even the literal port ignores input order
        torch.testing.assert_close(lit(x[:, perm]), lit(x)[:, perm], atol=1e-4, rtol=1e-4)
    with pytest.raises(ValueError, match="dsc_layers"):
        build_model("pointsafnet", dsc_layers=[4])
    with pytest.raises(ValueError, match="unknown model options"):
        build_model("pointsafnet", attention=True)
    with pytest.raises(ValueError, match="unknown model"):
        build_model("dgcnn")
    with pytest.raises(ValueError, match="profile"):
        build_model("pointnet", profile="gpu")
    with pytest.raises(ValueError, match="pointnet takes no ablation"):
        build_model("pointnet", dsc_layers=[1])


def test_dsc_on_a_1x1_mlp_has_more_parameters():
    """The second trap: a depthwise step on a 1x1 shared MLP adds parameters, it does not save them."""
    plain, dsc = LinearBNReLU(64, 128), DepthwiseSeparable(64, 128)
    assert count_parameters(dsc) > count_parameters(plain)


def test_bad_input_shape_is_rejected():
    with pytest.raises(ValueError, match=r"\(B, N, 6\)"):
        build_model("pointsafnet")(torch.zeros(1, 100, 3))


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = build_model("pointsafnet", star_layers=[1, 2]).eval()
    save_checkpoint(tmp_path / "m.pt", model, {"num_points": 512})
    loaded, meta = load_checkpoint(tmp_path / "m.pt")
    assert meta["name"] == "pointsafnet" and meta["profile"] == "cpu" and meta["num_points"] == 512
    assert meta["kwargs"]["star_layers"] == [1, 2]
    assert meta["params"] == count_parameters(model)
    x = _x(1, 200)
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), model(x))


def test_checkpoint_errors_say_how_to_train(tmp_path):
    with pytest.raises(FileNotFoundError, match="safflower train --model"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="safflower train"):
        load_checkpoint(tmp_path / "junk.pt")
    model = build_model("pointnet2")
    save_checkpoint(tmp_path / "m.pt", model)
    payload = torch.load(tmp_path / "m.pt", weights_only=False)
    payload["state_dict"].pop(next(iter(payload["state_dict"])))
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="do not match.*safflower train --model pointnet2"):
        load_checkpoint(tmp_path / "bad.pt")
    payload = torch.load(tmp_path / "m.pt", weights_only=False)
    payload["kwargs"]["head_width"] = 32
    torch.save(payload, tmp_path / "shape.pt")
    with pytest.raises(ValueError, match="do not match"):
        load_checkpoint(tmp_path / "shape.pt")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_device_follows_input():
    model = build_model("pointsafnet").cuda().eval()
    with torch.no_grad():
        assert model(_x(1, 256).cuda()).device.type == "cuda"
