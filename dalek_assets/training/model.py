"""The default detector: a small YOLO-style network for 1-6 px warm objects, exported to ONNX in
YOLOv5's output layout so that it and real YOLOv5 weights are interchangeable at run time.

Paper, "Reconstruction of Aerial Objects Using YOLOv5 and SORT": YOLOv5 trained on synthetic
images only. YOLOv5's smallest model spends most of its compute on large objects at strides 16
and 32; a Boson airliner at 10 km is 3 px, so this network keeps a single stride-8 head (YOLOv5's
box decoding lets a cell place a centre anywhere in [-0.5, 1.5] cells, i.e. to sub-pixel
precision) fed by a stride-16 context path, at the native 512x640 input (no letterbox padding).

Output [B, N, 5 + nc]: (cx, cy, w, h) in input pixels, objectness and class scores, sigmoid and
grid decoding inside the graph, exactly what :mod:`dalek_assets.reconstruction.detector` reads.
torch is only needed to train and export (the ``train`` extra); inference uses onnxruntime.
"""

from __future__ import annotations

import torch
from torch import nn

STRIDE = 8
ANCHORS = ((3.0, 3.0), (10.0, 10.0))  # px: YOLOv5 decoding gives w in (0, 4) x anchor


class ConvBNAct(nn.Sequential):
    def __init__(self, c_in: int, c_out: int, k: int = 3, s: int = 1):
        super().__init__(
            nn.Conv2d(c_in, c_out, k, s, (k - s + 1) // 2 if s == k else k // 2, bias=False),
            nn.BatchNorm2d(c_out),
            nn.SiLU(inplace=True),
        )


class Residual(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.block = nn.Sequential(ConvBNAct(c, c, 1), ConvBNAct(c, c, 3))

    def forward(self, x):
        return x + self.block(x)


class DalekNet(nn.Module):
    """Backbone (strides 2-16) + stride-8 head; ``forward`` returns raw head maps."""

    def __init__(self, nc: int, width: int = 8, anchors=ANCHORS):
        super().__init__()
        w = width
        self.nc, self.na = nc, len(anchors)
        self.register_buffer("anchors", torch.tensor(anchors, dtype=torch.float32))
        # Patchify stem: one 4x4 stride-4 convolution, a quarter of the cost of two stride-2
        # 3x3 layers at full resolution, which is where a small net spends its time.
        self.s4 = ConvBNAct(3, 2 * w, 4, 4)
        self.s8 = nn.Sequential(ConvBNAct(2 * w, 4 * w, 3, 2), Residual(4 * w))
        self.s16 = nn.Sequential(ConvBNAct(4 * w, 8 * w, 3, 2), Residual(8 * w))
        self.up = nn.Upsample(scale_factor=2, mode="nearest")
        self.fuse = nn.Sequential(ConvBNAct(12 * w, 4 * w, 1), ConvBNAct(4 * w, 4 * w, 3))
        self.head = nn.Conv2d(4 * w, self.na * (5 + nc), 1)
        # Start with a low objectness prior (few objects per frame), as YOLOv5 does.
        with torch.no_grad():
            b = self.head.bias.view(self.na, 5 + nc)
            b[:, 4] = -6.0
            b[:, 5:] = -2.0

    def forward(self, x):
        p8 = self.s8(self.s4(x))
        p16 = self.s16(p8)
        return self.head(self.fuse(torch.cat([p8, self.up(p16)], dim=1)))

    def grid(self, h: int, w: int, device=None):
        ys, xs = torch.meshgrid(torch.arange(h, device=device), torch.arange(w, device=device),
                                indexing="ij")
        return torch.stack([xs, ys], dim=-1).float()  # (h, w, 2)

    def split(self, raw):
        """(B, A*(5+nc), H, W) -> (B, A, H, W, 5+nc)."""
        b, _, h, w = raw.shape
        return raw.view(b, self.na, 5 + self.nc, h, w).permute(0, 1, 3, 4, 2)

    def decode(self, raw):
        """YOLOv5 decoding: centre = (2 sigma(t) - 0.5 + cell) * stride, size =
        (2 sigma(t))^2 * anchor, scores = sigma(t). Returns (B, N, 5+nc)."""
        y = self.split(raw).sigmoid()
        _, _, h, w, _ = y.shape
        g = self.grid(h, w, raw.device)
        xy = (y[..., :2] * 2.0 - 0.5 + g) * STRIDE
        wh = (y[..., 2:4] * 2.0) ** 2 * self.anchors.view(1, self.na, 1, 1, 2)
        out = torch.cat([xy, wh, y[..., 4:]], dim=-1)
        return out.reshape(out.shape[0], -1, 5 + self.nc)


class Exported(nn.Module):
    """What goes into the ONNX file: network + decoding."""

    def __init__(self, net: DalekNet):
        super().__init__()
        self.net = net

    def forward(self, images):
        return self.net.decode(self.net(images))
