"""Trains saccade's learned detector with an uncertainty head on frames the
simulator renders, and exports it to ONNX (IR 9, opset 17) in the
`gaussian` layout the ONNX backend reads: boxes [N, A, 4] (x1, y1, x2, y2,
input pixels), scores [N, A], log_var [N, A, 4] (log σ² of each edge, px²).

    cargo run --release --example training_data -- /tmp/train 240 1000
    python3 -m pip install torch==2.15.0 onnx==1.23.0
    python3 scripts/train_detector.py /tmp/train models/detector.onnx 16

The net: a 4×4 stride-4 stem, then stride-2 and depthwise-separable 3×3
convolutions down to a 14×14 grid (16 px cells), where dilated ones
(dilation 2, then 4) let a cell see the whole frame: both sides of the
pole or trunk that splits a half-hidden car. Each cell predicts how
well its own box fits a target whose centre region covers it (quality
focal loss: the score learns that box's IoU with the label, 0 elsewhere)
and the distances from the cell centre to the four edges with a
log-variance each; the edges are learnt by Gaussian negative
log-likelihood (Gaussian YOLOv3) plus a GIoU term, so σ is large where an
edge is hard to place: cut by the frame, behind an occluder, faint. Labels
are the visible extent of each target, not clipped to the frame. CPU only
and seeded (two threads may still reorder float sums), about 48 minutes on
two cores for the 58 756 frames of 240 scenes (twice the 120 scenes of the
model before, which had 0.026 less AP in the search: docs/RESULTS.md,
"Twice the training scenes"); the last 10 % of the frames are held out
and scored (AP@0.5, recall) after every epoch.
"""

import math
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import training_common as common
from training_common import ap_recall, conv_bn, giou, iou_np

SIZE = 224
STRIDE = 16
GRID = SIZE // STRIDE


def separable(c, dilation=1):
    return nn.Sequential(conv_bn(c, c, 3, 1, groups=c, dilation=dilation), conv_bn(c, c, 1, 1))


class Detector(nn.Module):
    def __init__(self):
        super().__init__()
        self.body = nn.Sequential(
            conv_bn(3, 24, 4, 4),  # 56
            conv_bn(24, 48, 3, 2),  # 28
            separable(48),
            separable(48),
            conv_bn(48, 64, 3, 2),  # 14
            separable(64, dilation=2),
            separable(64, dilation=2),
            separable(64, dilation=4),
            separable(64, dilation=4),
            separable(64),
        )
        self.head = nn.Conv2d(64, 9, 1)
        ys, xs = torch.meshgrid(torch.arange(GRID), torch.arange(GRID), indexing="ij")
        centres = torch.stack([xs, ys], -1).reshape(-1, 2).float() * STRIDE + STRIDE / 2
        self.register_buffer("centres", centres)

    def raw(self, x):
        # [N, 9, 14, 14] → [N, A, 9]
        y = self.head(self.body(x))
        return y.flatten(2).transpose(1, 2)

    def forward(self, x):
        r = self.raw(x)
        dist = torch.exp(r[..., 1:5].clamp(-6, 4)) * STRIDE
        c = self.centres
        boxes = torch.stack(
            [c[:, 0] - dist[..., 0], c[:, 1] - dist[..., 1], c[:, 0] + dist[..., 2], c[:, 1] + dist[..., 3]],
            -1,
        )
        scores = torch.sigmoid(r[..., 0])
        log_var = r[..., 5:9].clamp(-7, 7) + 2 * math.log(STRIDE)
        return boxes, scores, log_var


def targets_for(boxes):
    """Per cell: positive?, the box (x1, y1, x2, y2) it is to predict."""
    pos = np.zeros(GRID * GRID, np.float32)
    tgt = np.zeros((GRID * GRID, 4), np.float32)
    area = np.full(GRID * GRID, np.inf, np.float32)
    for b in boxes:
        x1, y1, x2, y2 = b
        w, h = x2 - x1, y2 - y1
        # The centre of what is in the frame.
        cx = (max(x1, 0) + min(x2, SIZE)) / 2
        cy = (max(y1, 0) + min(y2, SIZE)) / 2
        rx, ry = max(STRIDE * 0.75, 0.25 * w), max(STRIDE * 0.75, 0.25 * h)
        hit = False
        for gy in range(GRID):
            for gx in range(GRID):
                px, py = gx * STRIDE + STRIDE / 2, gy * STRIDE + STRIDE / 2
                if abs(px - cx) <= rx and abs(py - cy) <= ry and x1 < px < x2 and y1 < py < y2:
                    k = gy * GRID + gx
                    if w * h < area[k]:
                        pos[k], tgt[k], area[k], hit = 1, b, w * h, True
        if not hit:
            gx = min(GRID - 1, max(0, int(cx // STRIDE)))
            gy = min(GRID - 1, max(0, int(cy // STRIDE)))
            k = gy * GRID + gx
            if w * h < area[k]:
                pos[k], tgt[k], area[k] = 1, b, w * h
    return pos, tgt


def loss_fn(model, x, pos, tgt):
    r = model.raw(x)
    logit = r[..., 0]
    m = pos > 0
    dist = torch.exp(r[..., 1:5].clamp(-6, 4)) * STRIDE
    c = model.centres.expand(x.shape[0], -1, -1)
    pred = torch.stack(
        [c[..., 0] - dist[..., 0], c[..., 1] - dist[..., 1], c[..., 0] + dist[..., 2], c[..., 1] + dist[..., 3]],
        -1,
    )[m]
    gt = tgt[m]
    # Quality focal loss (GFL, β 2) over every cell, per positive: a
    # positive cell's score learns the IoU of its own box with the label,
    # so a box on a piece of a half-hidden target scores below one on all
    # of what shows, and NMS keeps the latter.
    quality = torch.zeros_like(logit)
    quality[m] = common.iou_union(pred.detach(), gt)[0]
    ce = F.binary_cross_entropy_with_logits(logit, quality, reduction="none")
    n_pos = pos.sum().clamp(min=1)
    cls = ((quality - torch.sigmoid(logit)).abs() ** 2 * ce).sum() / n_pos
    if not m.any():
        return cls, cls.detach(), torch.zeros(())
    s = r[..., 5:9].clamp(-7, 7)[m]
    e = (pred - gt) / STRIDE
    nll = (0.5 * torch.exp(-s) * e.detach() ** 2 + 0.5 * s).sum(-1).mean()
    nll_mean = (0.5 * torch.exp(-s.detach()) * e**2).sum(-1).mean()
    box = (1 - giou(pred, gt)).mean()
    return cls + nll + nll_mean + 2 * box, cls.detach(), box.detach()


def decode(boxes, scores, thr=0.25, iou_thr=0.5):
    keep = []
    order = np.argsort(-scores)
    for i in order:
        if scores[i] < thr:
            break
        b = boxes[i]
        if all(iou_np(b, boxes[j]) <= iou_thr for j in keep):
            keep.append(i)
    return keep


def average_precision(model, images, labels):
    """AP@0.5 of per-frame detections against the labels clipped to the
    frame, as the ONNX backend clips boxes."""
    model.eval()
    found, n_gt = [], 0
    with torch.no_grad():
        for start in range(0, len(images), 64):
            x = torch.from_numpy(images[start : start + 64]).permute(0, 3, 1, 2).float() / 255
            boxes, scores, _ = model(x)
            for k in range(x.shape[0]):
                b, s = boxes[k].numpy().clip(0, SIZE), scores[k].numpy()
                gts = [np.clip(np.array(g, np.float32), 0, SIZE) for g in labels[start + k]]
                n_gt += len(gts)
                used = set()
                for i in decode(b, s, thr=0.05):
                    best, bj = 0.0, -1
                    for j, g in enumerate(gts):
                        v = iou_np(b[i], g)
                        if j not in used and v > best:
                            best, bj = v, j
                    ok = best >= 0.5
                    if ok:
                        used.add(bj)
                    found.append((s[i], ok))
    model.train()
    return ap_recall(found, n_gt)


def mirror(x, pos, tgt):
    """Left-right: the image flips and the boxes' x edges swap."""
    t = tgt.clone()
    t[..., 0], t[..., 2] = SIZE - tgt[..., 2], SIZE - tgt[..., 0]
    tgt = t.reshape(-1, GRID, GRID, 4).flip(2).reshape(-1, GRID * GRID, 4)
    pos = pos.reshape(-1, GRID, GRID).flip(2).reshape(-1, GRID * GRID)
    return x.flip(3), pos, tgt


def main(data, out, epochs=14):
    tr_img, va_img, tr_lab, va_lab = common.load_split(data, SIZE)
    n_val = len(va_lab)
    pos_all, tgt_all = zip(*(targets_for(b) for b in tr_lab))
    pos_all, tgt_all = np.stack(pos_all), np.stack(tgt_all)
    model = Detector()
    evaluate = lambda m: average_precision(m, va_img, va_lab)
    common.fit(model, loss_fn, tr_img, pos_all, tgt_all, epochs, mirror, evaluate, "frames")
    export(model, out)
    ap, rec = average_precision(model, va_img, va_lab)
    print(f"final: held-out frames ({n_val}) AP@0.5 {ap:.3f}, recall {rec:.3f}; wrote {out}")


def export(model, out):
    axes = {"images": {0: "batch"}, "boxes": {0: "batch"}, "scores": {0: "batch"}, "log_var": {0: "batch"}}
    common.export(model, out, torch.zeros(1, 3, SIZE, SIZE), ["images"], ["boxes", "scores", "log_var"], axes)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 14)
