"""YOLOv5-style training targets and loss for :class:`~.model.DalekNet`.

Target assignment as in YOLOv5: a true box goes to every anchor whose width and height ratios
are within 4x of it, in its centre cell and the two neighbouring cells nearest the centre (the
decoded centre can reach half a cell beyond its own), which triples the positives of tiny objects.
Loss = 0.05 (1 - GIoU) on assigned boxes + 2 BCE objectness against the assigned boxes' IoU + 0.5
BCE classes: YOLOv5's weights, its objectness gain for a single 640-px level.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from dalek_assets.training.model import STRIDE, DalekNet

ANCHOR_T = 4.0
BOX_W, OBJ_W, CLS_W = 0.05, 2.0, 0.5


def _giou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """GIoU of (cx, cy, w, h) boxes, row by row."""
    a1, a2 = a[:, :2] - a[:, 2:] / 2, a[:, :2] + a[:, 2:] / 2
    b1, b2 = b[:, :2] - b[:, 2:] / 2, b[:, :2] + b[:, 2:] / 2
    inter = (torch.min(a2, b2) - torch.max(a1, b1)).clamp(min=0).prod(1)
    union = a[:, 2:].prod(1) + b[:, 2:].prod(1) - inter + 1e-9
    iou = inter / union
    hull = (torch.max(a2, b2) - torch.min(a1, b1)).clamp(min=0).prod(1) + 1e-9
    return iou - (hull - union) / hull


def build_targets(targets: torch.Tensor, net: DalekNet, h: int, w: int):
    """``targets`` (n, 6): image index, class, cx, cy, w, h in input pixels ->
    indices (b, a, gy, gx), target boxes in cell units relative to the cell, classes."""
    anchors = net.anchors / STRIDE  # cell units
    if len(targets) == 0:
        empty = torch.zeros(0, dtype=torch.long)
        return (empty, empty, empty, empty), torch.zeros(0, 4), empty
    t = targets.clone()
    t[:, 2:] = t[:, 2:] / STRIDE
    ratio = t[None, :, 4:6] / anchors[:, None, :]  # (A, n, 2)
    ok = torch.max(ratio, 1.0 / ratio).max(2).values < ANCHOR_T  # (A, n)
    a_idx, t_idx = ok.nonzero(as_tuple=True)
    t, a_idx = t[t_idx], a_idx
    gxy = t[:, 2:4]
    frac = gxy % 1.0
    offsets = [torch.zeros_like(gxy)]
    masks = [torch.ones(len(t), dtype=torch.bool)]
    for dim in (0, 1):  # the neighbour on the near side in x, then in y
        for sign, cond in ((-1.0, frac[:, dim] < 0.5), (1.0, frac[:, dim] >= 0.5)):
            off = torch.zeros_like(gxy)
            off[:, dim] = sign
            inside = (gxy[:, dim] + sign >= 0) & (gxy[:, dim] + sign < (w if dim == 0 else h))
            offsets.append(off)
            masks.append(cond & inside)
    t_all = torch.cat([t[m] for m in masks])
    a_all = torch.cat([a_idx[m] for m in masks])
    cells = torch.cat([(gxy[m] + o[m]).floor() for m, o in zip(masks, offsets, strict=True)])
    gx = cells[:, 0].long().clamp(0, w - 1)
    gy = cells[:, 1].long().clamp(0, h - 1)
    tbox = torch.cat([t_all[:, 2:4] - cells, t_all[:, 4:6]], dim=1)
    return (t_all[:, 0].long(), a_all, gy, gx), tbox, t_all[:, 1].long()


def yolo_loss(raw: torch.Tensor, targets: torch.Tensor, net: DalekNet):
    """Total loss and its parts (box, obj, cls) for one batch."""
    p = net.split(raw)  # (B, A, H, W, 5 + nc)
    _, _, h, w, _ = p.shape
    (b, a, gy, gx), tbox, tcls = build_targets(targets, net, h, w)
    tobj = torch.zeros(p.shape[:4], device=p.device)
    lbox = lcls = torch.zeros((), device=p.device)
    if len(b):
        ps = p[b, a, gy, gx]
        pxy = ps[:, :2].sigmoid() * 2.0 - 0.5
        pwh = (ps[:, 2:4].sigmoid() * 2.0) ** 2 * (net.anchors[a] / STRIDE)
        giou = _giou(torch.cat([pxy, pwh], 1), tbox)
        lbox = (1.0 - giou).mean()
        tobj[b, a, gy, gx] = giou.detach().clamp(0).to(tobj.dtype)
        if net.nc > 1:
            t = torch.zeros_like(ps[:, 5:])
            t[torch.arange(len(tcls)), tcls] = 1.0
            lcls = F.binary_cross_entropy_with_logits(ps[:, 5:], t)
    lobj = F.binary_cross_entropy_with_logits(p[..., 4], tobj)
    total = BOX_W * lbox + OBJ_W * lobj + CLS_W * lcls
    return total, {"box": float(lbox.detach()), "obj": float(lobj.detach()),
                   "cls": float(lcls.detach())}
