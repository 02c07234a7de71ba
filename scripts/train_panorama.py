"""Trains saccade's learned panorama detector on tiles of the wide camera's
panorama that the simulator renders, and exports it to ONNX (IR 9, opset
17): input `panorama` [1, 3, H, W] (RGB in [0, 1], any H and W), output
`objects` [1, 5, H/4, W/4], per 4×4-pixel cell the logit that a target's
centre region covers it and the log distances, in cells, from the cell's
centre to the target's left, top, right and bottom edges. The segmenter
`learned` (src/onnx/panorama.rs) decodes it.

    cargo run --release --example panorama_data -- /tmp/pano 120 1000
    python3 -m pip install torch==2.15.0 onnx==1.23.0
    python3 scripts/train_panorama.py /tmp/pano models/panorama.onnx 16

Targets are 7 to 35 wide pixels long, so the net keeps a stride of 4: a
4×4 stride-4 stem, then depthwise-separable 3×3 convolutions dilated 1, 2,
4, 8 for about 130 px of context (a car is told from a container by the
road around it). Each cell is scored by focal loss and its box by GIoU
plus L1 on the log distances. The scores are then calibrated on the
held-out tenth (a logistic fit of hit-or-miss on the logit, folded into the
exported head), so a panorama object's confidence reads as the chance that
it is a target: the search's σ_o, sub-region and first weight come from it.
CPU only and seeded; the last 10 % of the tiles are held out and scored
(AP@0.5, recall) after every epoch.
"""

import math
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import training_common as common
from training_common import ap_recall, conv_bn, giou, iou_np

TILE = 128
STRIDE = 4
GRID = TILE // STRIDE


class Separable(nn.Module):
    def __init__(self, c, dilation):
        super().__init__()
        self.f = nn.Sequential(conv_bn(c, c, 3, 1, groups=c, dilation=dilation), conv_bn(c, c, 1, 1))

    def forward(self, x):
        return x + self.f(x)


class PanoramaNet(nn.Module):
    def __init__(self, c=32):
        super().__init__()
        self.body = nn.Sequential(
            conv_bn(3, c, 4, 4),
            Separable(c, 1),
            Separable(c, 2),
            Separable(c, 4),
            Separable(c, 8),
            Separable(c, 1),
        )
        self.head = nn.Conv2d(c, 5, 1)
        nn.init.constant_(self.head.bias[0], -4.0)

    def forward(self, x):
        return self.head(self.body(x))


def centres(h, w):
    ys, xs = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    return torch.stack([xs, ys], -1).float() * STRIDE + STRIDE / 2  # [h, w, 2]


def decode_boxes(raw):
    """[N, 5, h, w] → logits [N, h, w], boxes [N, h, w, 4] (x1, y1, x2, y2)."""
    c = centres(raw.shape[2], raw.shape[3])
    d = torch.exp(raw[:, 1:5].clamp(-4, 4)).permute(0, 2, 3, 1) * STRIDE
    boxes = torch.stack([c[..., 0] - d[..., 0], c[..., 1] - d[..., 1], c[..., 0] + d[..., 2], c[..., 1] + d[..., 3]], -1)
    return raw[:, 0], boxes


def targets_for(boxes):
    """Per cell: positive?, the box it is to predict (the smallest that
    claims it)."""
    pos = np.zeros((GRID, GRID), np.float32)
    tgt = np.zeros((GRID, GRID, 4), np.float32)
    area = np.full((GRID, GRID), np.inf, np.float32)
    g = (np.arange(GRID) + 0.5) * STRIDE
    for b in boxes:
        x1, y1, x2, y2 = b
        w, h = x2 - x1, y2 - y1
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        rx, ry = max(STRIDE * 0.6, 0.3 * w), max(STRIDE * 0.6, 0.3 * h)
        mx = (np.abs(g - cx) <= rx) & (g > x1) & (g < x2)
        my = (np.abs(g - cy) <= ry) & (g > y1) & (g < y2)
        m = my[:, None] & mx[None, :]
        if not m.any():
            gx = min(GRID - 1, max(0, int(cx // STRIDE)))
            gy = min(GRID - 1, max(0, int(cy // STRIDE)))
            m = np.zeros((GRID, GRID), bool)
            m[gy, gx] = True
        m &= w * h < area
        pos[m], area[m] = 1, w * h
        tgt[m] = b
    return pos, tgt


def loss_fn(model, x, pos, tgt):
    raw = model(x)
    logit, boxes = decode_boxes(raw)
    p = torch.sigmoid(logit)
    ce = F.binary_cross_entropy_with_logits(logit, pos, reduction="none")
    pt = p * pos + (1 - p) * (1 - pos)
    alpha = 0.25 * pos + 0.75 * (1 - pos)
    n_pos = pos.sum().clamp(min=1)
    cls = (alpha * (1 - pt) ** 2 * ce).sum() / n_pos
    m = pos > 0
    if not m.any():
        return cls, cls.detach(), torch.zeros(())
    c = centres(GRID, GRID).expand(x.shape[0], -1, -1, -1)[m]
    gt = tgt[m]
    want = torch.log(torch.stack([c[:, 0] - gt[:, 0], c[:, 1] - gt[:, 1], gt[:, 2] - c[:, 0], gt[:, 3] - c[:, 1]], -1).clamp(min=0.25) / STRIDE)
    l1 = (raw[:, 1:5].permute(0, 2, 3, 1)[m] - want).abs().sum(-1).mean()
    box = (1 - giou(boxes[m], gt)).mean()
    return cls + 2 * box + 0.5 * l1, cls.detach(), box.detach()


def nms(boxes, logits, thr, iou_thr=0.3):
    """What the segmenter keeps: cells above `thr` (a logit), best first,
    none overlapping a kept one by more than `iou_thr` (of the best 64, as
    no tile holds nearly so many targets)."""
    keep = []
    for i in np.argsort(-logits)[:64]:
        if logits[i] < thr:
            break
        if all(iou_np(boxes[i], boxes[j]) <= iou_thr for j in keep):
            keep.append(i)
    return keep


def held_out_matches(model, images, labels, a=1.0, b=0.0):
    """Every kept object of the held-out tiles as (logit, hit?), and the
    number of labelled targets."""
    model.eval()
    found, n_gt = [], 0
    with torch.no_grad():
        for start in range(0, len(images), 128):
            x = torch.from_numpy(np.array(images[start : start + 128])).permute(0, 3, 1, 2).float() / 255
            logit, boxes = decode_boxes(model(x))
            for k in range(x.shape[0]):
                lg = (a * logit[k] + b).flatten().numpy()
                bx = boxes[k].reshape(-1, 4).numpy()
                gts = [np.array(g, np.float32) for g in labels[start + k]]
                n_gt += len(gts)
                used = set()
                for i in nms(bx, lg, thr=-3.0):
                    best, bj = 0.0, -1
                    for j, g in enumerate(gts):
                        v = iou_np(bx[i], g)
                        if j not in used and v > best:
                            best, bj = v, j
                    # Objects cut by the tile edge are scored against the
                    # part inside only loosely; count a centre hit there.
                    ok = best >= 0.5
                    if ok:
                        used.add(bj)
                    found.append((float(lg[i]), ok))
    model.train()
    return found, n_gt


def calibrate(found):
    """Logistic fit of hit-or-miss on the logit: p = σ(a·logit + b)."""
    z = torch.tensor([l for l, _ in found], dtype=torch.float64)
    y = torch.tensor([float(ok) for _, ok in found], dtype=torch.float64)
    ab = torch.tensor([1.0, 0.0], dtype=torch.float64, requires_grad=True)
    opt = torch.optim.LBFGS([ab], max_iter=200)

    def closure():
        opt.zero_grad()
        loss = F.binary_cross_entropy_with_logits(ab[0] * z + ab[1], y)
        loss.backward()
        return loss

    opt.step(closure)
    a, b = ab.detach().tolist()
    return a, b


def mirror(x, pos, tgt):
    """Left-right: the image flips and the boxes' x edges swap."""
    flipped = tgt.flip(2)
    t = flipped.clone()
    t[..., 0], t[..., 2] = TILE - flipped[..., 2], TILE - flipped[..., 0]
    return x.flip(3), pos.flip(2), t


def main(data, out, epochs=16):
    tr_img, va_img, tr_lab, va_lab = common.load_split(data, TILE)
    n_val = len(va_lab)
    pos_all, tgt_all = zip(*(targets_for(b) for b in tr_lab))
    pos_all, tgt_all = np.stack(pos_all), np.stack(tgt_all)
    model = PanoramaNet()
    evaluate = lambda m: ap_recall(*held_out_matches(m, va_img, va_lab))
    common.fit(model, loss_fn, tr_img, pos_all, tgt_all, epochs, mirror, evaluate, "tiles", sort_batches=True)
    found, n_gt = held_out_matches(model, va_img, va_lab)
    a, b = calibrate(found)
    with torch.no_grad():
        model.head.weight[0] *= a
        model.head.bias[0] = a * model.head.bias[0] + b
    export(model, out)
    found, n_gt = held_out_matches(model, va_img, va_lab)
    ap, rec = ap_recall(found, n_gt)
    for lo, hi in [(0.0, 0.2), (0.2, 0.5), (0.5, 0.8), (0.8, 1.01)]:
        sel = [ok for l, ok in found if lo <= 1 / (1 + math.exp(-l)) < hi]
        if sel:
            print(f"  confidence {lo:.1f}–{min(hi, 1):.1f}: {len(sel)} objects, {np.mean(sel):.2f} of them targets")
    print(f"final: held-out tiles ({n_val}) AP@0.5 {ap:.3f}, recall {rec:.3f}; calibration a {a:.3f}, b {b:.3f}; wrote {out}")


def export(model, out):
    axes = {"panorama": {2: "height", 3: "width"}, "objects": {2: "rows", 3: "cols"}}
    common.export(model, out, torch.zeros(1, 3, TILE, TILE), ["panorama"], ["objects"], axes)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 16)
