"""The engines that run the SSDLite network's cut graph (`model.SsdNetwork`).

Both take the frozen graph's bytes between the preprocessor and the postprocessor
(`tfgraph.subgraph`) and give, for an NCHW float blob of 300 x 300 images, the twelve
box-predictor outputs in NHWC order (image, row, column, values), the TensorFlow
graph's own layout:

* ``openvino``: OpenVINO's TensorFlow front end reads the frozen graph file, cut to the same
  inputs and outputs (its own place overrides; the unused ``image_tensor`` parameter is
  dropped), and its CPU plugin runs it (``INFERENCE_NUM_THREADS`` = ``threads``, latency
  hint), one image per request; the compiled model is kept per process (conversion
  takes 1-3 s), each network gets its own request. About half the CPU time of
  ``cv2.dnn`` per tile on this machine (docs/frontend.md).
* ``opencv``: ``cv2.dnn`` (its own backend), the engine the network was first run with.
  Its threads are OpenCV's (``cv2.setNumThreads``), which ``threads`` does not change.

`convert` gives the cut graph as an OpenVINO model (what `int8.quantize` starts
from); `load_ir` reads a saved one (the quantised network: ``SsdConfig.model``) and
checks that it is this network, by its inputs and outputs.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

BACKENDS = ("openvino", "opencv")
_COMPILED: dict[tuple[bytes, int, int], object] = {}


def make_engine(backend: str, network: bytes, outputs: list[str], input_node: str,
                size: int, threads: int, path: Path, model: Path | None = None):
    """The engine named ``backend`` for the cut graph ``network`` (`tfgraph.subgraph` of
    the frozen graph file ``path``, from ``input_node`` to ``outputs``); with ``model``
    (``openvino`` only), that saved OpenVINO model of the network instead (`load_ir`)."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 0:
        raise ValueError(f"the SSD engine's threads must be an integer >= 0 (0: all cores), "
                         f"got {threads!r}")
    if model is not None and backend != "openvino":
        raise ValueError(f"a saved OpenVINO model ({model}) runs on the openvino backend, "
                         f"not {backend!r}")
    if backend == "openvino":
        return _OpenVino(network, outputs, input_node, size, threads, path, model)
    if backend == "opencv":
        return _OpenCv(network, outputs, path)
    raise ValueError(f"unknown SSD backend {backend!r}: one of {', '.join(BACKENDS)}")


class _OpenCv:
    def __init__(self, network: bytes, outputs: list[str], path: Path) -> None:
        try:
            self._net = cv2.dnn.readNetFromTensorflow(np.frombuffer(network, np.uint8))
        except cv2.error as error:
            raise ValueError(f"{path}: not the SSDLite pedestrian graph ({error})") from error
        self._net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
        # OpenCV names a convolution with its bias by the Conv2D node
        self._layers = [o.replace("BiasAdd", "Conv2D") for o in outputs]

    def run(self, blob: np.ndarray) -> list[np.ndarray]:
        self._net.setInput(blob)
        return [r.transpose(0, 2, 3, 1) for r in self._net.forward(self._layers)]


def _openvino():
    try:
        import openvino as ov
        from openvino.frontend import FrontEndManager
    except ImportError as error:
        raise ImportError(f"the SSD backend 'openvino' needs the openvino package "
                          f"(pip install openvino), or use backend 'opencv' ({error})") \
            from error
    return ov, FrontEndManager


def convert(path: Path, outputs: list[str], input_node: str, size: int):
    """The frozen graph file ``path`` cut from ``input_node`` (one ``size`` x ``size``
    NHWC image) to ``outputs``, as an OpenVINO model; ValueError if it is not this graph."""
    ov, FrontEndManager = _openvino()
    try:
        front = FrontEndManager().load_by_framework("tf")
        graph = front.load(str(path))
        start = graph.get_place_by_tensor_name(input_node)
        graph.override_all_inputs([start])
        graph.override_all_outputs([graph.get_place_by_tensor_name(o) for o in outputs])
        graph.set_partial_shape(start, ov.PartialShape([1, size, size, 3]))
        model = front.convert(graph)
        return ov.Model(model.get_results(), [p for p in model.get_parameters()
                                              if p.get_friendly_name() == input_node])
    except Exception as error:  # OpenVINO raises its own exception types
        raise ValueError(f"{path}: not the SSDLite pedestrian graph "
                         f"({type(error).__name__}: {error})") from error


def load_ir(model: Path, outputs: list[str], size: int):
    """The saved OpenVINO model ``model`` (``.xml``, its weights in the ``.bin`` beside
    it); FileNotFoundError if absent, ValueError if it is not a model of this network
    (one ``size`` x ``size`` image in, ``outputs`` out)."""
    ov, _ = _openvino()
    if not Path(model).is_file():
        raise FileNotFoundError(f"{model}: no such OpenVINO model (build one with "
                                f"`stare quantize-detector --out {model} VIDEO`)")
    try:
        read = ov.Core().read_model(str(model))
    except Exception as error:  # OpenVINO raises its own exception types
        raise ValueError(f"{model}: not an OpenVINO model ({type(error).__name__}: "
                         f"{' '.join(str(error).split())[:200]})") from error
    names = {name for port in read.outputs for name in port.get_names()}
    missing = [o for o in outputs if o not in names and f"{o}:0" not in names]
    shape = [list(p.get_partial_shape().to_shape()) if p.get_partial_shape().is_static
             else None for p in read.inputs]
    if missing or shape != [[1, size, size, 3]]:
        raise ValueError(f"{model}: not a model of the SSDLite pedestrian network (inputs "
                         f"{shape}, {len(missing)} of its {len(outputs)} outputs missing)")
    return read


class _OpenVino:
    def __init__(self, network: bytes, outputs: list[str], input_node: str, size: int,
                 threads: int, path: Path, model: Path | None = None) -> None:
        ov, _ = _openvino()
        # the cut graph (or the saved model's file) identifies the network; OpenVINO
        # reads the frozen graph itself (its front end takes a path) and is told the cut
        source = str(Path(model).resolve()).encode() if model is not None else network
        key = (hashlib.blake2b(source, digest_size=16).digest(), size, threads)
        if key not in _COMPILED:
            read = load_ir(model, outputs, size) if model is not None \
                else convert(path, outputs, input_node, size)
            settings = {"PERFORMANCE_HINT": "LATENCY"}
            if threads:
                settings["INFERENCE_NUM_THREADS"] = threads
            _COMPILED[key] = ov.Core().compile_model(read, "CPU", settings)
        compiled = _COMPILED[key]
        names = {name: port for port in compiled.outputs for name in port.get_names()}
        self._ports = [names[o] if o in names else names[f"{o}:0"] for o in outputs]
        self._request = compiled.create_infer_request()

    def run(self, blob: np.ndarray) -> list[np.ndarray]:
        rows: list[list[np.ndarray]] = []
        for image in blob:
            got = self._request.infer(np.ascontiguousarray(image.transpose(1, 2, 0)[None]))
            # copies: the request's output tensors are overwritten by its next run
            rows.append([np.array(got[port]) for port in self._ports])
        return [np.concatenate(parts) for parts in zip(*rows, strict=True)]
