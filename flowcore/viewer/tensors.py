"""The tensor track: a Tensor sample is an Image when it is a picture, else a Tensor, logged one by one."""

from __future__ import annotations

import numpy as np
import rerun as rr

from flowcore.viewer.track import SEQUENCE, TIME, Track


def _is_image(array: np.ndarray) -> bool:
    """Whether a Tensor is a picture: uint8, height x width, grey or with 1, 3 (RGB) or 4 (RGBA) channels."""
    return array.dtype == np.uint8 and (array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (1, 3, 4)))


class TensorTrack(Track):
    """A Tensor key: each sample an Image when it is a picture, else a Tensor; the key's view follows its first."""

    def __init__(self, key, type_name, config, extent):
        super().__init__(key, type_name, config, extent)
        self._rows: list[tuple[int, int, np.ndarray]] = []
        self._pictures: bool | None = None

    def add(self, datas, times, sequences):
        if any(data.dtype.kind == "c" for data in datas):
            raise ValueError("Rerun shows no complex numbers; send the magnitude, or the real and imaginary parts")
        datas = [data.astype(np.uint8) * 255 if data.dtype == bool else data for data in datas]  # a mask: white
        if self._pictures is None:
            self._pictures = _is_image(datas[0])
        self._rows.extend(zip(times, sequences, datas))

    def send(self, stream):
        for time_ns, sequence, array in self._rows:
            stream.set_time(TIME, timestamp=np.datetime64(time_ns, "ns"))
            stream.set_time(SEQUENCE, sequence=sequence)
            stream.log(self.root, rr.Image(array) if _is_image(array) else rr.Tensor(array))
        self._rows = []

    def tensors(self):
        return [self.root] if self._pictures is False else []

    def images(self):
        return [self.root] if self._pictures else []
