"""The FDN's losses and model: the cycle loss of Section IV-A, the TCN triplet
baseline, shapes of the presets, and a few steps lowering the loss."""

from __future__ import annotations

import pytest
import torch

from legnav.errors import LegnavError
from legnav.learning.models.fdn import FDN, PRESETS, FDNConfig, preset, to_input, to_uint8
from legnav.learning.train.losses import cycle_loss, fdn_loss, semihard_triplet_loss


@pytest.fixture(autouse=True)
def one_thread():
    """The machine is shared: two OpenMP threads on two busy cores run ~10x slower than one."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


class ChannelWorld:
    """A perfect disentangler for images whose first two channels depend only on
    the state and whose third only on the camera: F keeps channels 0-1, P keeps
    channel 2, R stacks them. The cycle loss must be exactly zero for it."""

    def state(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, :2].flatten(1)

    def perspective(self, x: torch.Tensor) -> torch.Tensor:
        return x[:, 2:].flatten(1)

    def decode(self, f: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
        s = int((g.shape[1]) ** 0.5)
        return torch.cat([f.view(-1, 2, s, s), g.view(-1, 1, s, s)], 1)


def channel_images(states: torch.Tensor, cams: torch.Tensor, size: int = 8) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    state_pat = torch.rand(10, 2, size, size, generator=g)
    cam_pat = torch.rand(4, 1, size, size, generator=g)
    return torch.cat([state_pat[states], cam_pat[cams]], 1)


def test_cycle_loss_is_zero_for_a_perfect_reconstruction_and_positive_otherwise() -> None:
    i, j = torch.tensor([0, 1, 2]), torch.tensor([3, 4, 5])
    p, q = torch.tensor([0, 1, 2]), torch.tensor([3, 3, 1])
    ip, jq, iq, jp = (channel_images(s, c) for s, c in ((i, p), (j, q), (i, q), (j, p)))
    model = ChannelWorld()
    loss, pred_iq, pred_jp = cycle_loss(model, ip, jq, iq, jp)
    assert loss.item() == 0.0
    torch.testing.assert_close(pred_iq, iq)
    # Targets swapped (I_j^q instead of I_i^q): positive.
    wrong, _, _ = cycle_loss(model, ip, jq, jq, jp)
    assert wrong.item() > 0.05

    # A model whose decoder is off by a little: positive, and proportional.
    class Off(ChannelWorld):
        def decode(self, f: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
            return super().decode(f, g) + 0.1

    off, _, _ = cycle_loss(Off(), ip, jq, iq, jp)
    assert off.item() == pytest.approx(0.2, abs=1e-5)  # 0.1 per term, two terms


def test_triplet_loss_zero_when_separated_margin_when_collapsed() -> None:
    labels = torch.tensor([0, 1, 2, 0, 1, 2])
    anchors, positives = torch.arange(3), torch.arange(3, 6)
    separated = torch.eye(3).repeat(2, 1)  # positives equal anchors, negatives orthogonal
    assert semihard_triplet_loss(separated, labels, anchors, positives, 0.2).item() == 0.0
    collapsed = torch.ones(6, 3) / 3**0.5
    assert semihard_triplet_loss(collapsed, labels, anchors, positives, 0.2).item() == pytest.approx(0.2, abs=1e-5)


def test_semihard_negative_is_the_nearest_one_farther_than_the_positive() -> None:
    # 1-D embeddings: anchor 0 at 0, positive at 1 (d_ap = 1); negatives at 0.5 (harder),
    # 1.1 (semi-hard) and 3 (easy). The semi-hard one must be used: loss = 1 - 1.21 + 2.
    emb = torch.tensor([[0.0], [1.0], [0.5], [1.1], [3.0]])
    labels = torch.tensor([7, 7, 1, 2, 3])
    loss = semihard_triplet_loss(emb, labels, torch.tensor([0]), torch.tensor([1]), margin=2.0)
    assert loss.item() == pytest.approx(1.0 - 1.21 + 2.0, abs=1e-5)
    # Same-state rows are never negatives even when they are the nearest.
    labels = torch.tensor([7, 7, 7, 2, 3])
    loss = semihard_triplet_loss(emb, labels, torch.tensor([0]), torch.tensor([1]), margin=2.0)
    assert loss.item() == pytest.approx(1.0 - 1.21 + 2.0, abs=1e-5)


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_build_with_the_right_shapes(name: str) -> None:
    cfg = PRESETS[name]
    if name == "paper":  # 67 M parameters in the FC alone; check the config, not a forward pass
        assert (cfg.image_size, cfg.ngf, cfg.n_blocks, cfg.feature_dim, cfg.pool) == (128, 64, 6, 256, None)
        return
    model = FDN(cfg)
    x = torch.rand(2, 3, cfg.image_size, cfg.image_size) * 2 - 1
    f, g = model.state(x), model.perspective(x)
    assert f.shape == g.shape == (2, cfg.feature_dim)
    out = model.decode(f, g)
    assert out.shape == x.shape and out.abs().max() <= 1


def test_unpooled_encoder_flattens_the_whole_map_like_the_paper_preset() -> None:
    cfg = FDNConfig(image_size=32, ngf=4, n_blocks=1, feature_dim=16, pool=None)
    model = FDN(cfg)
    assert model.F.fc.in_features == 4 * 4 * 8 * 8  # 4 ngf channels x (32 / 4)^2, no pooling
    x = torch.rand(2, 3, 32, 32) * 2 - 1
    assert model.decode(model.state(x), model.perspective(x)).shape == x.shape


def test_unknown_preset_and_loss_are_errors() -> None:
    with pytest.raises(LegnavError, match="--preset must be one of cpu, paper, tiny"):
        preset("huge")
    with pytest.raises(LegnavError, match="--loss must be one of"):
        preset("tiny", loss="l2")


def test_image_conversion_round_trips() -> None:
    img = torch.randint(0, 256, (2, 4, 8, 8, 3), dtype=torch.uint8)
    x = to_input(img, "cpu")
    assert x.shape == (2, 4, 3, 8, 8) and x.min() >= -1 and x.max() <= 1
    assert torch.equal(to_uint8(x), img)


@pytest.mark.parametrize("kind", ["cycle", "triplet", "cycle+triplet"])
def test_a_few_steps_lower_the_loss_on_a_fixed_batch(kind: str) -> None:
    torch.manual_seed(0)
    cfg = preset("tiny", loss=kind)
    model = FDN(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    g = torch.Generator().manual_seed(1)
    images = torch.rand(8, 4, 3, 32, 32, generator=g) * 2 - 1
    ids = torch.stack([torch.arange(8), torch.arange(8) + 100], 1)
    losses = []
    for _ in range(25):
        out = fdn_loss(model, images, ids, kind=kind)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        losses.append(out.loss.item())
    assert losses[0] > 0
    assert min(losses[-5:]) < 0.8 * losses[0], losses
