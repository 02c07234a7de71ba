"""What saccade's two training scripts share (`train_detector.py`,
`train_panorama.py`): the data split, the training loop, layers, box
overlap, AP@0.5 and the ONNX export (IR 9, opset 17, which ONNX Runtime
1.31 reads)."""

import json
import time

import numpy as np
import torch
import torch.nn as nn


def conv_bn(cin, cout, k, s, groups=1, dilation=1):
    pad = dilation * (k - 1) // 2
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, s, pad, groups=groups, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def iou_union(a, b):
    """Element-wise IoU of boxes (x1, y1, x2, y2) and their union's area."""
    lo = torch.max(a[..., :2], b[..., :2])
    hi = torch.min(a[..., 2:], b[..., 2:])
    inter = (hi - lo).clamp(min=0).prod(-1)
    area = lambda t: (t[..., 2:] - t[..., :2]).clamp(min=0).prod(-1)
    union = area(a) + area(b) - inter
    return inter / union.clamp(min=1e-6), union


def giou(a, b):
    iou, union = iou_union(a, b)
    elo = torch.min(a[..., :2], b[..., :2])
    ehi = torch.max(a[..., 2:], b[..., 2:])
    enclosing = (ehi - elo).prod(-1).clamp(min=1e-6)
    return iou - (enclosing - union) / enclosing


def iou_np(a, b):
    lo = np.maximum(a[:2], b[:2])
    hi = np.minimum(a[2:], b[2:])
    inter = np.prod(np.clip(hi - lo, 0, None))
    area = lambda t: np.prod(np.clip(t[2:] - t[:2], 0, None))
    u = area(a) + area(b) - inter
    return inter / u if u > 0 else 0.0


def ap_recall(found, n_gt):
    """AP@0.5 (101-point) and recall of detections `found` as (score, hit?)
    against `n_gt` labelled targets."""
    found = sorted(found, key=lambda t: -t[0])
    tp = np.cumsum([ok for _, ok in found])
    fp = np.cumsum([not ok for _, ok in found])
    recall = tp / max(n_gt, 1)
    precision = tp / np.maximum(tp + fp, 1)
    ap = 0.0
    for r in np.linspace(0, 1, 101):
        p = precision[recall >= r]
        ap += (p.max() if len(p) else 0) / 101
    return ap, (recall[-1] if len(recall) else 0.0)


def export(model, out, example, inputs, outputs, dynamic_axes):
    import onnx

    model.eval()
    torch.onnx.export(
        model,
        (example,),
        out,
        input_names=inputs,
        output_names=outputs,
        dynamic_axes=dynamic_axes,
        opset_version=17,
        dynamo=False,
    )
    m = onnx.load(out)
    m.ir_version = 9
    onnx.save(m, out)


def load_split(data, size):
    """Seeds torch and numpy, and loads `data`'s images (N × size × size ×
    3) and labels: (training images, held-out images, training labels,
    held-out labels), the last 10 % held out."""
    torch.manual_seed(0)
    np.random.seed(0)
    torch.set_num_threads(2)
    labels = json.load(open(f"{data}/labels.json"))
    images = np.fromfile(f"{data}/images.u8", np.uint8).reshape(len(labels), size, size, 3)
    n_val = len(labels) // 10
    return images[:-n_val], images[-n_val:], labels[:-n_val], labels[-n_val:]


def jitter(x):
    """Brightness and contrast jitter per image."""
    contrast = 0.8 + 0.4 * torch.rand(x.shape[0], 1, 1, 1)
    return ((x - 0.5) * contrast + 0.5 + 0.1 * (torch.rand(x.shape[0], 1, 1, 1) - 0.5)).clamp(0, 1)


def fit(model, loss_fn, images, pos_all, tgt_all, epochs, mirror, evaluate, what, sort_batches=False):
    """AdamW with a one-cycle rate over batches of 32, each mirrored
    left-right (`mirror(x, pos, tgt)`) half the time and jittered;
    `evaluate(model)` gives the held-out (AP, recall) printed per epoch."""
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-4)
    steps = epochs * (len(images) // 32)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=3e-3, total_steps=steps, pct_start=0.15)
    t0 = time.time()
    for epoch in range(epochs):
        order = np.random.permutation(len(images))
        totals = np.zeros(3)
        for start in range(0, len(order) - 31, 32):
            idx = order[start : start + 32]
            if sort_batches:
                idx = np.sort(idx)
            x = torch.from_numpy(images[idx]).permute(0, 3, 1, 2).float() / 255
            pos = torch.from_numpy(pos_all[idx])
            tgt = torch.from_numpy(tgt_all[idx])
            if np.random.rand() < 0.5:
                x, pos, tgt = mirror(x, pos, tgt)
            loss, cls, box = loss_fn(model, jitter(x), pos, tgt)
            opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            sched.step()
            totals += [loss.item(), cls.item(), box.item()]
        n = len(order) // 32
        ap, rec = evaluate(model)
        print(
            f"epoch {epoch}: loss {totals[0] / n:.3f} (focal {totals[1] / n:.3f}, 1-GIoU {totals[2] / n:.3f}), "
            f"held-out {what} AP@0.5 {ap:.3f}, recall {rec:.3f}, {time.time() - t0:.0f} s",
            flush=True,
        )
