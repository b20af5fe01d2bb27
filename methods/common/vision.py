"""The observation encoder every method uses when observations include images (matched protocol:
"identical vision and text encoders", paper Sec. V).

``obs.mode = "state"`` (the default) keeps each method's own state network (a small MLP); with
``"image"`` or ``"image+state"`` every method builds the same ``ObsEncoder`` (its own copy, trained
end to end with it): one image trunk shared across the cameras (a learned camera embedding tells them
apart), its spatial feature map average-pooled to a √T × √T grid of T tokens per camera, projected to
the method's width, plus (with "+state") state tokens from an MLP.

Trunks (``obs.encoder``):
- ``resnet18``: ResNet-18 (He et al. 2016) as torchvision defines it, with GroupNorm (16 channels per
  group, as Diffusion Policy) in place of BatchNorm (no running statistics: a batch never changes the
  model at evaluation) and without its classifier; the full classifier network has 11,689,512
  parameters, timm's / torchvision's count (tested).
- ``conv``: a 4-layer stride-2 CNN (32-64-128-128 channels, GroupNorm, SiLU) for the cpu preset.

Images come in as uint8 (B, C, H, W, 3) (C cameras) and are scaled to [-1, 1] here.
"""
from __future__ import annotations

import math

import torch
import torch.nn as nn


def _gn(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(max(1, c // 16), c)


class BasicBlock(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, stride, 1, bias=False)
        self.bn1 = _gn(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, 1, 1, bias=False)
        self.bn2 = _gn(cout)
        self.down = None
        if stride != 1 or cin != cout:
            self.down = nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _gn(cout))

    def forward(self, x):
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + (x if self.down is None else self.down(x)))


class ResNet18(nn.Module):
    """ResNet-18 (torchvision layout, GroupNorm). ``classifier=True`` adds the 1000-way head (only to
    check the parameter count); the trunk's output is the (B, 512, H/32, W/32) feature map."""

    out_channels = 512

    def __init__(self, classifier: bool = False):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = _gn(64)
        self.pool = nn.MaxPool2d(3, 2, 1)
        layers, cin = [], 64
        for cout, stride in ((64, 1), (128, 2), (256, 2), (512, 2)):
            layers.append(nn.Sequential(BasicBlock(cin, cout, stride), BasicBlock(cout, cout, 1)))
            cin = cout
        self.layers = nn.Sequential(*layers)
        self.fc = nn.Linear(512, 1000) if classifier else None

    def forward(self, x):
        x = self.layers(self.pool(torch.relu(self.bn1(self.conv1(x)))))
        if self.fc is not None:
            return self.fc(x.mean((2, 3)))
        return x


class ConvTrunk(nn.Module):
    """The cpu preset's small CNN: (B, 3, H, W) → (B, 128, H/16, W/16)."""

    out_channels = 128

    def __init__(self):
        super().__init__()
        chans, layers, cin = (32, 64, 128, 128), [], 3
        for c in chans:
            layers += [nn.Conv2d(cin, c, 3, 2, 1), _gn(c), nn.SiLU()]
            cin = c
        self.net = nn.Sequential(*layers)

    def forward(self, x):
        return self.net(x)


TRUNKS = {"resnet18": ResNet18, "conv": ConvTrunk}


class ObsEncoder(nn.Module):
    """{"state": (B, D), "images": (B, C, H, W, 3) uint8} → (B, n_tokens, d) context tokens.

    cameras: the number of cameras C; tokens: T image tokens per camera (a square number); state_tokens:
    tokens from the state MLP (0: images only)."""

    def __init__(self, state_dim: int, cameras: int, d: int, trunk: str = "conv", tokens: int = 4,
                 state_tokens: int = 0):
        super().__init__()
        side = int(round(math.sqrt(tokens)))
        if side * side != tokens:
            raise ValueError(f"obs.tokens={tokens} must be a square number (a {side}x{side} grid)")
        self.trunk = TRUNKS[trunk]()
        self.grid = side
        self.proj = nn.Linear(self.trunk.out_channels, d)
        self.camera = nn.Parameter(torch.zeros(cameras, 1, d))
        nn.init.normal_(self.camera, std=0.02)
        self.state_tokens = state_tokens
        self.state = nn.Sequential(nn.Linear(state_dim, d), nn.SiLU(), nn.Linear(d, state_tokens * d)) if state_tokens else None
        self.n_tokens = cameras * tokens + state_tokens
        self.d = d

    @property
    def out_features(self) -> int:
        """The size of the flattened output (what a frozen copy in the critic hands on)."""
        return self.n_tokens * self.d

    def forward(self, obs: dict) -> torch.Tensor:
        img = obs["images"]  # (B, C, H, W, 3) uint8
        B, C = img.shape[:2]
        x = img.flatten(0, 1).permute(0, 3, 1, 2).float() / 127.5 - 1.0  # (B C, 3, H, W) in [-1, 1]
        f = nn.functional.adaptive_avg_pool2d(self.trunk(x), self.grid)  # (B C, c, g, g)
        tok = self.proj(f.flatten(2).transpose(1, 2)).view(B, C, self.grid ** 2, -1) + self.camera  # (B, C, T, d)
        tok = tok.flatten(1, 2)  # (B, C T, d)
        if self.state is not None:
            tok = torch.cat([tok, self.state(obs["state"]).view(B, self.state_tokens, -1)], 1)
        return tok


def batch_size(obs) -> int:
    return (obs["state"] if isinstance(obs, dict) else obs).shape[0]


def obs_map(fn, obs):
    """Apply ``fn`` to the tensor(s) of an observation batch (a tensor, or a dict of tensors)."""
    return {k: fn(v) for k, v in obs.items()} if isinstance(obs, dict) else fn(obs)


def make_obs_encoder(spec, cfg, d: int, state_tokens: int) -> ObsEncoder | None:
    """The shared image encoder for a method of width ``d`` (None in "state" mode: the method keeps its
    own state network). ``state_tokens``: how many tokens the state adds in "image+state" mode."""
    if spec.obs_mode == "state":
        return None
    return ObsEncoder(spec.obs_dim, len(spec.cameras), d, cfg.obs.encoder, cfg.obs.tokens,
                      state_tokens if spec.obs_mode == "image+state" else 0)
