"""Camera backends: GenICam through harvesters, OpenCV ``VideoCapture``, and replay of a gazefg log.

All three give one :class:`~gazefg.hw.devices.Frame` per camera per grab, stamped with the host time
of arrival, or ``None`` for a camera whose frame did not come within the timeout — a grab never
waits forever. Frames are grabbed after the pans have settled, so each backend makes sure a frame
is *exposed* after the grab was asked for, not taken from a queue filled while the camera swung.
"""

from __future__ import annotations

import concurrent.futures as futures
import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import ConfigError, DeviceError
from .devices import Frame

__all__ = ["GenicamCameras", "OpenCVCameras", "ReplayCameras", "default_cti"]

# GenICam pixel formats → how to turn the buffer into (H, W) grey or (H, W, 3) BGR.
_PIXEL_FORMATS: dict[str, tuple[int, int | None]] = {
    "Mono8": (1, None),
    "BGR8": (3, None),
    "RGB8": (3, cv2.COLOR_RGB2BGR),
    "RGBa8": (4, cv2.COLOR_RGBA2BGR),
    "BGRa8": (4, cv2.COLOR_BGRA2BGR),
    "BayerRG8": (1, cv2.COLOR_BayerRG2BGR),
    "BayerBG8": (1, cv2.COLOR_BayerBG2BGR),
    "BayerGR8": (1, cv2.COLOR_BayerGR2BGR),
    "BayerGB8": (1, cv2.COLOR_BayerGB2BGR),
}


def default_cti() -> str:
    """The simulated GenTL producer shipped with the ``genicam`` wheel (three fake cameras)."""
    import genicam

    return str(Path(genicam.__file__).parent / "viky.cti")


class GenicamCameras:
    """GenICam (USB3 Vision / GigE Vision) cameras through a GenTL producer, with harvesters.

    On the robot the producer is the camera vendor's (FLIR Spinnaker: ``FLIR_GenTL.cti``); tests use
    the ``genicam`` wheel's simulated ``viky.cti``. Where the cameras have a software trigger all three
    are triggered together (synchronised exposures); otherwise they run free with the newest-only
    buffer policy and the frame pending at the grab is dropped, so each frame is exposed after it.

    Args:
        cti: path of the GenTL producer.
        devices: per camera, its serial number, device id or user-defined name.
        names: camera names for messages (the rig's).
        width, height, pixel_format: set on each camera where given.
        exposure_us, gain_db: fixed exposure time and gain (auto modes off) where given.
        frame_rate_hz: acquisition frame rate where given (free-running cameras).
    """

    def __init__(self, cti: str, devices: Sequence[str], names: Sequence[str], width: int | None = None,
                 height: int | None = None, pixel_format: str | None = None, exposure_us: float | None = None,
                 gain_db: float | None = None, frame_rate_hz: float | None = None):
        from harvesters.core import Harvester

        if not Path(cti).is_file():
            raise ConfigError(f"GenTL producer {cti!r} not found", key="cameras.cti")
        self.names = tuple(names)
        self._harvester = Harvester()
        self._harvester.add_file(str(cti))
        self._harvester.update()
        self._acquirers = []
        self._software_trigger: list[bool] = []
        try:
            available = {self._label(info): k for k, info in enumerate(self._harvester.device_info_list)}
            for name, wanted in zip(self.names, devices):
                index = next((k for labels, k in available.items() if str(wanted) in labels), None)
                if index is None:
                    found = "; ".join("/".join(labels) for labels in available) or "none"
                    raise DeviceError(f"camera {name}: no GenICam device {wanted!r} on {cti} (found: {found})")
                acquirer = self._harvester.create(index)
                self._acquirers.append(acquirer)
                self._software_trigger.append(self._configure(acquirer, name, width, height, pixel_format,
                                                              exposure_us, gain_db, frame_rate_hz))
            for acquirer in self._acquirers:
                acquirer.start()
        except BaseException:
            self.close()
            raise
        self._pool = futures.ThreadPoolExecutor(max_workers=len(self._acquirers), thread_name_prefix="genicam")
        self._sequence = 0

    @staticmethod
    def _label(info) -> tuple[str, ...]:
        # property_dict, not the attributes: a producer raises for fields it does not support.
        props = info.property_dict
        return tuple(str(props[k]) for k in ("serial_number", "id_", "user_defined_name") if props.get(k))

    @staticmethod
    def _configure(acquirer, name, width, height, pixel_format, exposure_us, gain_db, frame_rate_hz) -> bool:
        nodes = acquirer.remote_device.node_map

        def set_node(node: str, value) -> None:
            if not nodes.has_node(node):
                raise DeviceError(f"camera {name}: the device has no {node} node; remove that setting")
            try:
                getattr(nodes, node).value = value
            except Exception as exc:
                raise DeviceError(f"camera {name}: cannot set {node} to {value!r} ({exc})") from None

        for node, value in (("Width", width), ("Height", height), ("PixelFormat", pixel_format)):
            if value is not None:
                set_node(node, value)
        if exposure_us is not None:
            if nodes.has_node("ExposureAuto"):
                set_node("ExposureAuto", "Off")
            set_node("ExposureTime", float(exposure_us))
        if gain_db is not None:
            if nodes.has_node("GainAuto"):
                set_node("GainAuto", "Off")
            set_node("Gain", float(gain_db))
        if frame_rate_hz is not None:
            set_node("AcquisitionFrameRate", float(frame_rate_hz))
        stream = acquirer.data_streams[0].node_map
        if stream.has_node("StreamBufferHandlingMode"):
            stream.StreamBufferHandlingMode.value = "NewestOnly"
        if nodes.has_node("TriggerSoftware") and nodes.has_node("TriggerMode"):
            set_node("TriggerMode", "On")
            if nodes.has_node("TriggerSource"):
                set_node("TriggerSource", "Software")
            return True
        return False

    def grab(self, timeout_s: float) -> list[Frame | None]:
        from genicam.gentl import TimeoutException

        for acquirer, triggered in zip(self._acquirers, self._software_trigger):
            if triggered:
                acquirer.remote_device.node_map.TriggerSoftware.execute()
            else:
                try:  # drop the frame already waiting: it may have been exposed while the pan moved
                    acquirer.fetch(timeout=1e-3).queue()
                except TimeoutException:
                    pass

        def fetch(k: int) -> Frame | None:
            try:
                with self._acquirers[k].fetch(timeout=timeout_s) as buffer:
                    stamp = time.time()
                    component = buffer.payload.components[0]
                    image = self._to_image(k, component)
                    return Frame(k, image, int(buffer.frame_id), stamp)
            except TimeoutException:
                return None

        return list(self._pool.map(fetch, range(len(self._acquirers))))

    def _to_image(self, k: int, component) -> np.ndarray:
        fmt = str(component.data_format)
        if fmt not in _PIXEL_FORMATS:
            raise DeviceError(f"camera {self.names[k]}: unsupported pixel format {fmt}; "
                              f"use one of {', '.join(_PIXEL_FORMATS)}")
        channels, conversion = _PIXEL_FORMATS[fmt]
        shape = (component.height, component.width) + ((channels,) if channels > 1 else ())
        image = np.array(component.data, dtype=np.uint8).reshape(shape)  # a copy: the buffer goes back
        return cv2.cvtColor(image, conversion) if conversion is not None else image

    def close(self) -> None:
        if hasattr(self, "_pool"):
            self._pool.shutdown(wait=True)
        for acquirer in self._acquirers:
            try:
                acquirer.stop()
            finally:
                acquirer.destroy()
        self._acquirers = []
        self._harvester.reset()


class OpenCVCameras:
    """Cameras through OpenCV: UVC devices (an index or ``/dev/videoN``) or image sequences
    (``frames/left_%04d.png``).

    All cameras are ``grab()``-ed first and then ``retrieve()``-d, OpenCV's way of taking frames from
    several cameras as close in time as it can. A camera whose grab has not returned within the
    timeout gives ``None`` (and is skipped until that grab returns).

    Args:
        sources: per camera, a device index, a device path, or an image-sequence pattern.
        names: camera names for messages.
        width, height: requested frame size where given (devices only).
        exposure, gain: ``CAP_PROP_EXPOSURE`` / ``CAP_PROP_GAIN`` in the driver's own units, where given.
    """

    def __init__(self, sources: Sequence[str | int], names: Sequence[str], width: int | None = None,
                 height: int | None = None, exposure: float | None = None, gain: float | None = None):
        self.names = tuple(names)
        self._captures: list[cv2.VideoCapture] = []
        for name, source in zip(self.names, sources):
            if isinstance(source, str) and "%" in source:
                capture = cv2.VideoCapture(source, cv2.CAP_IMAGES)
            else:
                capture = cv2.VideoCapture(int(source) if str(source).isdigit() else source)
            if not capture.isOpened():
                self.close()
                raise DeviceError(f"camera {name}: OpenCV cannot open {source!r}")
            for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, width), (cv2.CAP_PROP_FRAME_HEIGHT, height),
                                (cv2.CAP_PROP_EXPOSURE, exposure), (cv2.CAP_PROP_GAIN, gain)):
                if value is not None:
                    capture.set(prop, float(value))
            self._captures.append(capture)
        self._pools = [futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"opencv-{n}") for n in self.names]
        self._pending: list[futures.Future | None] = [None] * len(self._captures)
        self._sequence = 0

    def grab(self, timeout_s: float) -> list[Frame | None]:
        for k, capture in enumerate(self._captures):
            if self._pending[k] is None or self._pending[k].done():
                self._pending[k] = self._pools[k].submit(capture.grab)
        deadline = time.monotonic() + timeout_s
        self._sequence += 1
        frames: list[Frame | None] = []
        for k, capture in enumerate(self._captures):
            try:
                grabbed = self._pending[k].result(timeout=max(0.0, deadline - time.monotonic()))
            except futures.TimeoutError:
                frames.append(None)
                continue
            self._pending[k] = None
            ok, image = capture.retrieve() if grabbed else (False, None)
            frames.append(Frame(k, image, self._sequence, time.time()) if ok and image is not None else None)
        return frames

    def close(self) -> None:
        for capture in self._captures:
            capture.release()
        for pool in getattr(self, "_pools", []):
            pool.shutdown(wait=False, cancel_futures=True)


class ReplayCameras:
    """Frames recorded in a gazefg MCAP log, played back one step per grab.

    Args:
        path: the log (``gazefg robot`` writes ``/camera/<name>/image`` CompressedImage channels).
        names: the cameras to play, by the names they were logged under.
    """

    def __init__(self, path: str | Path, names: Sequence[str]):
        from .mcaplog import read_images

        self.names = tuple(names)
        self._frames = read_images(path, self.names)
        self._step = 0

    def grab(self, timeout_s: float) -> list[Frame | None]:
        step, self._step = self._step, self._step + 1
        out: list[Frame | None] = []
        for k, frames in enumerate(self._frames):
            if step < len(frames):
                frame_id, stamp, image = frames[step]
                out.append(Frame(k, image, frame_id, stamp))
            else:
                out.append(None)
        return out

    def close(self) -> None:
        self._frames = []
