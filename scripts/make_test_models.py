"""Writes the small ONNX graphs the ONNX backend's tests and benchmark use
(tests/data/onnx/). Each decoder test model emits known tensors in one
layout, whatever the input; the bad models each break one rule; bench_conv
is a small convolutional net with a YOLOv8-shaped head for timing.

Usage: python3 scripts/make_test_models.py   (needs `pip install onnx numpy`)
ONNX Runtime 1.31 reads IR <= 13, so every model is written as IR 9,
opset 17 (except ir14.onnx, which tests the refusal).
"""

import os

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

OUT = os.path.join(os.path.dirname(__file__), "..", "tests", "data", "onnx")


def save(graph, name, ir=9):
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = ir
    if ir <= 13:
        onnx.checker.check_model(model)
    onnx.save(model, os.path.join(OUT, name))


def images(size, channels=3):
    return helper.make_tensor_value_info("images", TensorProto.FLOAT, ["batch", channels, size, size])


def batch_zeros(nodes, rank):
    """Nodes giving a zero tensor of shape [batch, 1, ...] (rank dims) from
    the input, so constant outputs still follow the batch."""
    nodes += [
        helper.make_node("ReduceMean", ["images"], ["m1"], axes=[2, 3], keepdims=0),
        helper.make_node("ReduceMean", ["m1"], ["m2"], axes=[1], keepdims=1),
        helper.make_node("Mul", ["m2", "zero"], ["z2"]),
    ]
    name = "z2"
    for i in range(2, rank):
        nodes.append(helper.make_node("Unsqueeze", [name, f"ax{i}"], [f"z{i + 1}"]))
        name = f"z{i + 1}"
    inits = [numpy_helper.from_array(np.array(0.0, np.float32), "zero")]
    inits += [numpy_helper.from_array(np.array([i], np.int64), f"ax{i}") for i in range(2, rank)]
    return name, inits


def constant_output(name, value, nodes, inits, zero, dtype=TensorProto.FLOAT):
    inits.append(numpy_helper.from_array(value.astype(np.float32), name + "_const"))
    if dtype == TensorProto.FLOAT:
        nodes.append(helper.make_node("Add", [zero, name + "_const"], [name]))
    else:
        nodes.append(helper.make_node("Add", [zero, name + "_const"], [name + "_f"]))
        nodes.append(helper.make_node("Cast", [name + "_f"], [name], to=dtype))
    shape = ["batch"] + list(value.shape[1:])
    return helper.make_tensor_value_info(name, dtype, shape)


def yolov8():
    # [1, 4 + 3 classes, 6 anchors]: cx, cy, w, h in 448-px input space.
    anchors = [
        (224, 224, 100, 60, 0.1, 0.0, 0.9),
        (230, 226, 104, 62, 0.0, 0.0, 0.8),
        (100, 100, 40, 40, 0.95, 0.0, 0.1),
        (400, 60, 80, 40, 0.0, 0.0, 0.5),
        (50, 400, 30, 30, 0.0, 0.0, 0.15),
        (300, 300, 60, 60, 0.0, 0.7, 0.3),
    ]
    value = np.array(anchors, np.float32).T[None]
    nodes = []
    zero, inits = batch_zeros(nodes, 3)
    out = constant_output("output0", value, nodes, inits, zero)
    save(helper.make_graph(nodes, "yolov8", [images(448)], [out], inits), "yolov8.onnx")


def yolov8_640():
    """An Ultralytics-style export (`imgsz=640`, `batch=1`): a fixed input
    [1, 3, 640, 640], the YOLOv8 head [1, 4 + 3 classes, 4 anchors] in
    640-px input space, and the class names in the model's metadata as
    Ultralytics writes them (a Python dict's repr)."""
    anchors = [
        (320, 320, 160, 100, 0.05, 0.1, 0.9),  # a car
        (100, 120, 40, 80, 0.85, 0.0, 0.05),  # a person
        (500, 500, 60, 40, 0.0, 0.7, 0.1),  # a bicycle
        (330, 322, 150, 96, 0.0, 0.0, 0.6),  # the car again, weaker
    ]
    value = np.array(anchors, np.float32).T[None]
    nodes = []
    zero, inits = batch_zeros(nodes, 3)
    constant_output("output0", value, nodes, inits, zero)
    # Declared with the batch fixed at 1, as such an export is.
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 7, 4])
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 640, 640])
    model = helper.make_model(
        helper.make_graph(nodes, "yolov8_640", [inp], [out], inits),
        opset_imports=[helper.make_opsetid("", 17)],
    )
    model.ir_version = 9
    for k, v in [
        ("description", "Ultralytics YOLOv8n model (a test stand-in)"),
        ("stride", "32"),
        ("task", "detect"),
        ("batch", "1"),
        ("imgsz", "[640, 640]"),
        ("names", "{0: 'person', 1: 'bicycle', 2: 'car'}"),
    ]:
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v
    onnx.checker.check_model(model)
    onnx.save(model, os.path.join(OUT, "yolov8_640.onnx"))


def unsupported_op():
    """A YOLOv8-layout model (yolov8.onnx's head) with one operator the
    built-in engine does not implement (Det, on a 2×2 corner of the first
    channel, times zero): ONNX Runtime runs it, tract refuses it."""
    anchors = [(224, 224, 100, 60, 0.1, 0.0, 0.9)]
    value = np.array(anchors, np.float32).T[None]
    nodes = []
    zero, inits = batch_zeros(nodes, 3)
    inits += [
        numpy_helper.from_array(np.array([0, 0, 0], np.int64), "starts"),
        numpy_helper.from_array(np.array([1, 2, 2], np.int64), "ends"),
        numpy_helper.from_array(np.array([1, 2, 3], np.int64), "axes"),
        numpy_helper.from_array(np.array([1, 2], np.int64), "det_axes"),
    ]
    nodes += [
        helper.make_node("Slice", ["images", "starts", "ends", "axes"], ["corner4"]),
        helper.make_node("Squeeze", ["corner4", "ax2_1"], ["corner"]),
        helper.make_node("Det", ["corner"], ["det"]),
        helper.make_node("Mul", ["det", "zero"], ["det0"]),
        helper.make_node("Unsqueeze", ["det0", "det_axes"], ["det3"]),
        helper.make_node("Add", [zero, "det3"], ["zero_det"]),
    ]
    inits.append(numpy_helper.from_array(np.array([1], np.int64), "ax2_1"))
    out = constant_output("output0", value, nodes, inits, "zero_det")
    save(helper.make_graph(nodes, "unsupported_op", [images(224)], [out], inits), "unsupported_op.onnx")


def yolo_nas_batch():
    boxes = np.array([[[174, 194, 274, 254], [10, 10, 50, 50], [360, 40, 440, 80], [0, 0, 0, 0]]], np.float32)
    scores = np.array([[0.9, 0.8, 0.6, 0.0]], np.float32)
    classes = np.array([[2, 0, 2, 0]], np.float32)
    count = np.array([[3]], np.float32)
    nodes = []
    z2, inits = batch_zeros(nodes, 2)
    nodes.append(helper.make_node("Unsqueeze", [z2, "ax2"], ["z3"]))
    inits.append(numpy_helper.from_array(np.array([2], np.int64), "ax2"))
    outs = [
        constant_output("num_predictions", count, nodes, inits, z2, TensorProto.INT64),
        constant_output("pred_boxes", boxes, nodes, inits, "z3"),
        constant_output("pred_scores", scores, nodes, inits, z2),
        constant_output("pred_classes", classes, nodes, inits, z2, TensorProto.INT64),
    ]
    save(helper.make_graph(nodes, "yolo_nas_batch", [images(448)], outs, inits), "yolo_nas_batch.onnx")


def yolo_nas_flat():
    # [M, 7]: batch index, x1, y1, x2, y2, score, class.
    rows = np.array(
        [
            [0, 174, 194, 274, 254, 0.9, 2],
            [1, 360, 40, 440, 80, 0.6, 2],
            [1, 10, 10, 50, 50, 0.8, 0],
        ],
        np.float32,
    )
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Add", ["z", "rows"], ["detections"]),
    ]
    inits = [numpy_helper.from_array(np.array(0.0, np.float32), "zero"), numpy_helper.from_array(rows, "rows")]
    out = helper.make_tensor_value_info("detections", TensorProto.FLOAT, [3, 7])
    save(helper.make_graph(nodes, "yolo_nas_flat", [images(448)], [out], inits), "yolo_nas_flat.onnx")


def gaussian():
    # saccade's own layout: boxes [N, A, 4] x1 y1 x2 y2, scores [N, A],
    # log_var [N, A, 4] (log σ² of each edge, input px), input 224.
    boxes = np.array([[[80, 90, 140, 130], [10, 10, 30, 30]]], np.float32)
    scores = np.array([[0.85, 0.1]], np.float32)
    log_var = np.array([[[np.log(4.0), np.log(9.0), np.log(1.0), np.log(16.0)], [0, 0, 0, 0]]], np.float32)
    nodes = []
    z2, inits = batch_zeros(nodes, 2)
    nodes.append(helper.make_node("Unsqueeze", [z2, "ax2"], ["z3"]))
    inits.append(numpy_helper.from_array(np.array([2], np.int64), "ax2"))
    outs = [
        constant_output("boxes", boxes, nodes, inits, "z3"),
        constant_output("scores", scores, nodes, inits, z2),
        constant_output("log_var", log_var, nodes, inits, "z3"),
    ]
    save(helper.make_graph(nodes, "gaussian", [images(224)], outs, inits), "gaussian.onnx")


def segmenter():
    # Logits [1, 3, 6, 6] (road, tree, car) for a [1, 3, 60, 72] input: a
    # 1440 x 1200 panorama fits exactly at scale 0.05. Top half road, bottom
    # half tree, car wins at output pixel (x 4, y 1).
    logits = np.zeros((1, 3, 6, 6), np.float32)
    logits[0, 0, :3, :] = 2.0
    logits[0, 1, 3:, :] = 2.0
    logits[0, 2, 1, 4] = 5.0
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node("Mul", ["m", "zero"], ["z"]),
        helper.make_node("Add", ["z", "logits_const"], ["logits"]),
    ]
    inits = [numpy_helper.from_array(np.array(0.0, np.float32), "zero"), numpy_helper.from_array(logits, "logits_const")]
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 60, 72])
    out = helper.make_tensor_value_info("logits", TensorProto.FLOAT, [1, 3, 6, 6])
    save(helper.make_graph(nodes, "segmenter", [inp], [out], inits), "segmenter.onnx")


def bad_models():
    # One channel, 64 px: not what a detector of RGB frames takes.
    nodes = [helper.make_node("Identity", ["images"], ["output0"])]
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, ["batch", 1, 64, 64])
    save(helper.make_graph(nodes, "bad_input", [images(64, channels=1)], [out]), "bad_input.onnx")
    # An output no decoder knows: [batch, 5].
    nodes = [helper.make_node("ReduceMean", ["images"], ["output0"], axes=[2], keepdims=0)]
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, ["batch", 3, 224])
    save(helper.make_graph(nodes, "unknown_layout", [images(224)], [out]), "unknown_layout.onnx")
    # IR 14, newer than ONNX Runtime 1.31 reads.
    nodes = [helper.make_node("Identity", ["images"], ["output0"])]
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, ["batch", 3, 224, 224])
    save(helper.make_graph(nodes, "ir14", [images(224)], [out]), "ir14.onnx", ir=14)
    # A YOLOv8-shaped output that first builds a 256 GiB constant
    # (ConstantOfShape [65536, 65536, 16]) and sums it: a few hundred bytes
    # that would exhaust memory while an engine folds constants.
    shape = numpy_helper.from_array(np.array([65536, 65536, 16], np.int64), "shape")
    c = numpy_helper.from_array(np.zeros((1, 7, 6), np.float32), "c")
    one = numpy_helper.from_array(np.array([1.0], np.float32))
    nodes = [
        helper.make_node("ConstantOfShape", ["shape"], ["big"], value=one),
        helper.make_node("ReduceSum", ["big"], ["s"], keepdims=0),
        helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
        helper.make_node("Add", ["s", "m"], ["sm"]),
        helper.make_node("Add", ["c", "sm"], ["output0"]),
    ]
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, [1, 7, 6])
    inp = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 224, 224])
    save(helper.make_graph(nodes, "huge_constant", [inp], [out], [shape, c]), "huge_constant.onnx")
    with open(os.path.join(OUT, "not_onnx.onnx"), "wb") as f:
        f.write(b"this is not a model\n")


def bench_conv():
    """Three stride-2 3x3 convolutions and a 1x1 head: [N, 5, 784], a YOLOv8
    layout with one class, for timing (random weights, seeded)."""
    rng = np.random.default_rng(7)
    chans = [3, 16, 32, 32]
    nodes, inits = [], []
    x = "images"
    for i in range(3):
        w = rng.normal(0, 0.2, (chans[i + 1], chans[i], 3, 3)).astype(np.float32)
        b = np.zeros(chans[i + 1], np.float32)
        inits += [numpy_helper.from_array(w, f"w{i}"), numpy_helper.from_array(b, f"b{i}")]
        nodes.append(helper.make_node("Conv", [x, f"w{i}", f"b{i}"], [f"c{i}"], strides=[2, 2], pads=[1, 1, 1, 1]))
        nodes.append(helper.make_node("Relu", [f"c{i}"], [f"r{i}"]))
        x = f"r{i}"
    w = rng.normal(0, 0.2, (5, 32, 1, 1)).astype(np.float32)
    inits += [numpy_helper.from_array(w, "wh"), numpy_helper.from_array(np.zeros(5, np.float32), "bh")]
    nodes.append(helper.make_node("Conv", [x, "wh", "bh"], ["head"]))
    inits.append(numpy_helper.from_array(np.array([0, 5, -1], np.int64), "shape"))
    nodes.append(helper.make_node("Reshape", ["head", "shape"], ["flat"]))
    nodes.append(helper.make_node("Sigmoid", ["flat"], ["output0"]))
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, ["batch", 5, 784])
    save(helper.make_graph(nodes, "bench_conv", [images(224)], [out], inits), "bench_conv.onnx")


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    yolov8()
    yolo_nas_batch()
    yolo_nas_flat()
    gaussian()
    segmenter()
    bad_models()
    bench_conv()
    yolov8_640()
    unsupported_op()
    for name in sorted(os.listdir(OUT)):
        print(name, os.path.getsize(os.path.join(OUT, name)))
