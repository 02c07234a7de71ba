"""What saccade's two training scripts share (`train_detector.py`,
`train_panorama.py`): layers, box overlap, AP@0.5 and the ONNX export
(IR 9, opset 17, which ONNX Runtime 1.31 reads)."""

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
