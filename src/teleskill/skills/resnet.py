"""ResNet18 image encoder in plain torch, with torchvision's parameter names (no ``fc``).

A torchvision ``resnet18`` state dict (``conv1.weight``, ``bn1.*``, ``layer1.0.conv1.weight``, ...,
``layer2.0.downsample.0.weight``, ...) loads into :class:`ResNet18` unchanged; its ``fc.*`` entries are
dropped. Nothing is downloaded: pretrained weights come only from a local file.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from teleskill.errors import CheckpointError

#: ImageNet RGB mean and standard deviation (images in [0, 1]).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection (torchvision's ``BasicBlock`` names)."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample: nn.Module | None = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), nn.BatchNorm2d(out_ch)
            )

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet18(nn.Module):
    """ResNet18 trunk with global average pooling: (B, 3, h, w) ImageNet-normalised -> (B, 512)."""

    out_dim = 512

    def __init__(self) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = nn.Sequential(BasicBlock(64, 64), BasicBlock(64, 64))
        self.layer2 = nn.Sequential(BasicBlock(64, 128, 2), BasicBlock(128, 128))
        self.layer3 = nn.Sequential(BasicBlock(128, 256, 2), BasicBlock(256, 256))
        self.layer4 = nn.Sequential(BasicBlock(256, 512, 2), BasicBlock(512, 512))
        self.avgpool = nn.AdaptiveAvgPool2d(1)
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")

    def forward(self, x: Tensor) -> Tensor:
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        x = self.layer4(self.layer3(self.layer2(self.layer1(x))))
        return torch.flatten(self.avgpool(x), 1)

    def load_torchvision_state_dict(self, state: dict[str, Tensor]) -> None:
        """Load a torchvision ``resnet18`` state dict (``fc.*`` ignored); CheckpointError on a mismatch."""
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}
        own = self.state_dict()
        missing = sorted(set(own) - set(state))
        unexpected = sorted(set(state) - set(own))
        bad = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
        if missing or unexpected or bad:
            raise CheckpointError(
                "not a torchvision ResNet18 state dict: "
                f"missing {missing[:5]}, unexpected {unexpected[:5]}, wrong shape {bad[:5]}; "
                "export it with torch.save(torchvision.models.resnet18(...).state_dict()) converted to safetensors"
            )
        self.load_state_dict(state)


def load_pretrained(model: ResNet18, path: str | Path) -> None:
    """Load local ResNet18 weights (safetensors file of a torchvision state dict) into ``model``."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"pretrained ResNet18 weights {p} not found; give a local safetensors file or ''")
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        state = load_file(str(p))
    except (SafetensorError, OSError) as e:
        raise CheckpointError(f"{p} is not a readable safetensors file ({e}); convert the weights to safetensors") from e
    model.load_torchvision_state_dict(state)
