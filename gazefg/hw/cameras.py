"""Camera backends: GenICam through harvesters, OpenCV ``VideoCapture``, and replay of a gazefg log.

All three give one :class:`~gazefg.hw.devices.Frame` per camera per grab, stamped with the host time
of arrival, or ``None`` for a camera whose frame did not come within the timeout — a grab never
waits forever. Frames are grabbed after the pans have settled, so no frame that was already waiting
when the grab was asked for (exposed while the camera swung) is handed out:

- GenICam, software-triggered: the frames waiting are dropped, then the cameras are triggered, so
  the exposure starts after the request; where the camera can latch its clock (``TimestampLatch``)
  a frame stamped before the trigger is dropped too (one owed by an earlier, timed-out trigger).
- GenICam, free-running (newest-only buffers): the frames waiting are dropped and the next to arrive
  is taken — its exposure may have begun up to one frame interval before the request.
- OpenCV devices (V4L2): one driver buffer where the driver allows it, the buffered frames drained,
  then the next frame taken — likewise exposed from at most one frame interval before the request.
- OpenCV files (image sequences, videos) and replay: recorded frames, the next one each grab.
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

__all__ = ["GenicamCameras", "OpenCVCameras", "ReplayCameras", "viky_cti"]

#: Buffers dropped at most before a grab (a producer without newest-only buffering may hold many).
_MAX_STALE = 64
#: How long ``OpenCVCameras.close`` waits for a grab still running before it leaves that camera open, s.
_CLOSE_WAIT_S = 2.0
#: Driver buffers of OpenCV's V4L2 backend when it does not take ``CAP_PROP_BUFFERSIZE``.
_V4L2_BUFFERS = 4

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


def viky_cti() -> str:
    """The simulated GenTL producer shipped with the ``genicam`` wheel (three fake cameras)."""
    import genicam

    return str(Path(genicam.__file__).parent / "viky.cti")


class GenicamCameras:
    """GenICam (USB3 Vision / GigE Vision) cameras through a GenTL producer, with harvesters.

    On the robot the producer is the camera vendor's (FLIR Spinnaker: ``FLIR_GenTL.cti``); tests use
    the ``genicam`` wheel's simulated ``viky.cti``. Where the cameras have a software trigger all three
    are triggered together (synchronised exposures); otherwise they run free with the newest-only
    buffer policy. Either way the frames waiting at a grab are dropped first (see the module notes).
    A device error other than a frame timeout is a DeviceError naming the camera.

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
        triggers = [self._request(k) for k in range(len(self._acquirers))]  # all first: close in time
        return list(self._pool.map(lambda k: self._fetch(k, timeout_s, triggers[k]), range(len(self._acquirers))))

    def _request(self, k: int) -> int | None:
        """Drop camera ``k``'s waiting frames and trigger it if it is triggered; the device clock at the
        trigger where the camera can latch it (else ``None``)."""
        acquirer = self._acquirers[k]
        try:
            for _ in range(_MAX_STALE):
                stale = acquirer.try_fetch(timeout=1e-3)
                if stale is None:
                    break
                stale.queue()
            if not self._software_trigger[k]:
                return None
            nodes, latch = acquirer.remote_device.node_map, None
            if nodes.has_node("TimestampLatch") and nodes.has_node("TimestampLatchValue"):
                nodes.TimestampLatch.execute()
                latch = int(nodes.TimestampLatchValue.value)
            nodes.TriggerSoftware.execute()
            return latch
        except Exception as exc:
            raise self._device_error(k, "requesting a frame", exc) from None

    def _fetch(self, k: int, timeout_s: float, trigger: int | None) -> Frame | None:
        """The first frame of camera ``k`` within ``timeout_s`` that is not older than ``trigger``."""
        deadline = time.monotonic() + timeout_s
        try:
            while (remaining := deadline - time.monotonic()) > 0:
                buffer = self._acquirers[k].try_fetch(timeout=remaining)
                if buffer is None:
                    return None
                with buffer:
                    # Device time in ns (0: the producer gives none); before the trigger: an earlier one's.
                    if trigger is not None and 0 < buffer.timestamp < trigger:
                        continue
                    stamp = time.time()
                    return Frame(k, self._to_image(k, buffer.payload.components[0]), int(buffer.frame_id), stamp)
            return None
        except DeviceError:
            raise
        except Exception as exc:
            raise self._device_error(k, "fetching a frame", exc) from None

    def _device_error(self, k: int, what: str, exc: Exception) -> DeviceError:
        return DeviceError(f"camera {self.names[k]}: {what} failed ({type(exc).__name__}: {exc})")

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
    """Cameras through OpenCV: UVC devices (an index or ``/dev/videoN``) or files (image sequences
    ``frames/left_%04d.png``, videos).

    Each camera has a worker thread; a grab asks all of them at once (frames as close in time as
    OpenCV allows) for a *new* frame: on a device, the driver's buffered frames are drained first
    (one buffer where the driver takes ``CAP_PROP_BUFFERSIZE = 1``, else V4L2's four), then the next
    is grabbed and retrieved. A camera that gives nothing within the timeout gives ``None``; its late
    frame is never handed out at a later grab.

    Args:
        sources: per camera, a device index, a device path, or an image-sequence / video path.
        names: camera names for messages.
        width, height: requested frame size where given (devices only).
        exposure, gain: ``CAP_PROP_EXPOSURE`` / ``CAP_PROP_GAIN`` in the driver's own units, where given.
    """

    def __init__(self, sources: Sequence[str | int], names: Sequence[str], width: int | None = None,
                 height: int | None = None, exposure: float | None = None, gain: float | None = None):
        self.names = tuple(names)
        self._captures: list[cv2.VideoCapture] = []
        self._stale: list[int] = []  # buffered frames drained before each grab
        for name, source in zip(self.names, sources):
            device = isinstance(source, int) or str(source).isdigit() or str(source).startswith("/dev/")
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
            if device:
                buffers = capture.get(cv2.CAP_PROP_BUFFERSIZE) if capture.set(cv2.CAP_PROP_BUFFERSIZE, 1) else 0
                self._stale.append(int(buffers) if buffers >= 1 else _V4L2_BUFFERS)
            else:
                self._stale.append(0)
            self._captures.append(capture)
        self._pools = [futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"opencv-{n}") for n in self.names]
        self._pending: list[futures.Future | None] = [None] * len(self._captures)
        self._sequence = 0

    def grab(self, timeout_s: float) -> list[Frame | None]:
        self._sequence += 1
        for k in range(len(self._captures)):
            if self._pending[k] is not None:
                self._pending[k].cancel()  # a grab left over from a timeout: dropped if it has not started
            self._pending[k] = self._pools[k].submit(self._new_image, k)
        deadline = time.monotonic() + timeout_s
        frames: list[Frame | None] = []
        for k, job in enumerate(self._pending):
            try:
                image = job.result(timeout=max(0.0, deadline - time.monotonic()))
            except futures.TimeoutError:
                frames.append(None)  # still running: the next grab queues a fresh one behind it
                continue
            self._pending[k] = None
            frames.append(None if image is None else Frame(k, image, self._sequence, time.time()))
        return frames

    def _new_image(self, k: int) -> np.ndarray | None:
        """In camera ``k``'s worker: drain the frames the driver holds, grab the next, retrieve it."""
        capture = self._captures[k]
        for _ in range(self._stale[k]):
            capture.grab()
        if not capture.grab():
            return None
        ok, image = capture.retrieve()
        return image if ok else None

    def close(self) -> None:
        """Stop the workers, then release each capture whose grab has finished (one still grabbing
        after :data:`_CLOSE_WAIT_S` is left open: releasing it mid-grab can crash the driver)."""
        for pool in getattr(self, "_pools", []):
            pool.shutdown(wait=False, cancel_futures=True)
        pending = getattr(self, "_pending", [None] * len(self._captures))
        busy = [job for job in pending if job is not None]
        futures.wait(busy, timeout=_CLOSE_WAIT_S)
        stuck = []
        for k, capture in enumerate(self._captures):
            if pending[k] is not None and not pending[k].done():
                stuck.append(self.names[k])
                continue
            capture.release()
        if stuck:
            raise DeviceError(f"cameras {stuck}: a grab was still running after {_CLOSE_WAIT_S:g} s; left open")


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
        row = self._frames[step] if step < len(self._frames) else [None] * len(self.names)
        return [None if entry is None else
                Frame(k, cv2.imdecode(np.frombuffer(entry[2], np.uint8), cv2.IMREAD_UNCHANGED), entry[0], entry[1])
                for k, entry in enumerate(row)]

    def close(self) -> None:
        self._frames = []
