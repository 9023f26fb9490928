"""The baselines' pixel encoder — one LVSPC ensemble member's convolutional trunk — and its mirror decoder.

The paper gives CURL and PlaNet "encoders with the same architecture as our CNN", so the trunk is built by
the ensemble's own conv-stack builder (4 layers, 3×3, stride 2, ReLU, the member's channel widths), not a
copy of it. The frames an agent stacks are its input channels. The member's separate RGB and depth trunks
are not split out here: an agent is given only the channel count of a frame, so all channels (and all
stacked frames) enter one trunk. CURL's own encoder (:func:`curl_conv_stack`) is here too, for checking CURL
at its published setting (the ``dmc`` preset).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor, nn

from lvspc_core.config import PerceptionConfig
from lvspc_core.perception.ensemble import conv_stack

#: The ensemble member's conv widths (the lvspc default the paper's CNN uses).
CONV_CHANNELS: tuple[int, ...] = tuple(PerceptionConfig().conv_channels)


#: CURL's released encoder (``encoder.py``, ``PixelEncoder``): 4 layers of 32 filters.
CURL_CONV_CHANNELS: tuple[int, ...] = (32, 32, 32, 32)


def curl_conv_stack(in_channels: int, channels: Sequence[int]) -> nn.Sequential:
    """CURL's released conv stack: 3×3 convolutions without padding, the first of stride 2, the others of
    stride 1, ReLU after each (84×84 → 41 → 39 → 37 → 35)."""
    layers: list[nn.Module] = []
    for i, c in enumerate(channels):
        layers += [nn.Conv2d(in_channels, c, 3, stride=2 if i == 0 else 1), nn.ReLU()]
        in_channels = c
    return nn.Sequential(*layers)


#: The encoders an agent may choose by name: the LVSPC member's (the paper's comparison) or CURL's own.
ENCODERS: dict[str, tuple[Callable[[int, Sequence[int]], nn.Sequential], tuple[int, ...]]] = {
    "lvspc": (conv_stack, CONV_CHANNELS),
    "curl": (curl_conv_stack, CURL_CONV_CHANNELS),
}


class ConvTrunk(nn.Module):
    """Images ``float [B, C, H, W]`` → flat conv features ``[B, out_features]``; ``stack`` builds the
    convolutions (the LVSPC member's by default)."""

    def __init__(
        self,
        in_channels: int,
        height: int,
        width: int,
        channels: Sequence[int] = CONV_CHANNELS,
        stack: Callable[[int, Sequence[int]], nn.Sequential] = conv_stack,
    ) -> None:
        super().__init__()
        self.convs = stack(in_channels, channels)
        with torch.no_grad():
            sizes = [(height, width)]
            x = torch.zeros(1, in_channels, height, width)
            for layer in self.convs:
                x = layer(x)
                if isinstance(layer, nn.Conv2d):
                    sizes.append((x.shape[2], x.shape[3]))
        #: Spatial size of the input and of every conv layer's output (the decoder retraces them).
        self.sizes: tuple[tuple[int, int], ...] = tuple(sizes)
        self.channels = (in_channels, *channels)
        self.out_features = int(x.numel())

    def forward(self, images: Tensor) -> Tensor:
        return self.convs(images).flatten(1)


class MirrorDecoder(nn.Module):
    """Features ``[B, F]`` → images ``[B, C, H, W]``: a linear layer to the trunk's last feature map, then
    transposed 3×3 stride-2 convolutions retracing the trunk's sizes (ReLU between, none at the output).

    PlaNet's decoder (deconvolutions 5, 5, 6, 6 from a 1×1 map) fits only 64×64 frames; retracing the
    trunk fits any frame size the trunk accepts.
    """

    def __init__(self, in_features: int, trunk: ConvTrunk) -> None:
        super().__init__()
        self._last = (trunk.channels[-1], *trunk.sizes[-1])
        self.fc = nn.Linear(in_features, trunk.out_features)
        layers: list[nn.Module] = []
        steps = len(trunk.sizes) - 1
        for i in range(steps, 0, -1):
            (h_in, w_in), (h_out, w_out) = trunk.sizes[i], trunk.sizes[i - 1]
            padding = (h_out - (2 * h_in - 1), w_out - (2 * w_in - 1))
            layers.append(
                nn.ConvTranspose2d(
                    trunk.channels[i], trunk.channels[i - 1], 3, stride=2, padding=1, output_padding=padding
                )
            )
            if i > 1:
                layers.append(nn.ReLU())
        self.deconvs = nn.Sequential(*layers)

    def forward(self, features: Tensor) -> Tensor:
        return self.deconvs(self.fc(features).view(-1, *self._last))
