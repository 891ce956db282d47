"""The built-in `raw` descriptor in pure Python, bit for bit: area-averaged downsampling,
channel mean, L2 normalization, with the same operations in the same order and f32
rounding where the Rust code rounds (the harness's tests compare the two runs' CSVs).

    [methods.raw-py]
    kind = "external"
    command = ["python3", "clients/python/examples/raw.py"]
    params = { height = 16, width = 16 }
"""
import math
import os
import struct
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from lifelong_bench_client import Method, run  # noqa: E402

_F = struct.Struct("f")


def f32(x):
    """Rounds a Python float (f64) to the nearest f32."""
    return _F.unpack(_F.pack(x))[0]


def axis_weights(n, out):
    scale = n / out
    res = []
    for o in range(out):
        a, b = o * scale, (o + 1) * scale
        taps = []
        i = int(math.floor(a))
        while i < b and i < n:
            overlap = max(min(b, i + 1.0) - max(a, float(i)), 0.0)
            if overlap > 0.0:
                taps.append((i, overlap / scale))
            i += 1
        res.append(taps)
    return res


def area_resample(src, h, w, oh, ow):
    rows, cols = axis_weights(h, oh), axis_weights(w, ow)
    tmp = [0.0] * (h * ow)
    for y in range(h):
        for ox, taps in enumerate(cols):
            s = 0.0
            for x, wt in taps:
                s += src[y * w + x] * wt
            tmp[y * ow + ox] = s
    out = [0.0] * (oh * ow)
    for oy, taps in enumerate(rows):
        for ox in range(ow):
            s = 0.0
            for y, wt in taps:
                s += tmp[y * ow + ox] * wt
            out[oy * ow + ox] = f32(s)
    return out


def normalize_l2(v):
    n = 0.0
    for x in v:
        n += x * x
    n = math.sqrt(n)
    if n > 1e-12 and math.isfinite(n):
        return [f32(x / n) for x in v]
    c = f32(1.0 / math.sqrt(f32(len(v))))
    return [c] * len(v)


class Raw(Method):
    def hello(self, params, frame_shape, seed):
        self.c, self.h, self.w = frame_shape
        self.oh = int(params.get("height", 16))
        self.ow = int(params.get("width", 16))
        self.channels = params.get("channels", "mean")
        self.center = bool(params.get("center", False))
        if self.channels not in ("mean", "all"):
            raise ValueError(f"channels must be `mean` or `all`, got {self.channels!r}")
        k = 1 if self.channels == "mean" else self.c
        return {"descriptor_dim": k * self.oh * self.ow}

    def describe_one(self, f):
        plane = self.h * self.w
        if self.channels == "mean":
            acc = [0.0] * plane
            for c in range(self.c):
                acc = [f32(a + v) for a, v in zip(acc, f[c * plane:(c + 1) * plane])]
            inv = f32(1.0 / f32(max(self.c, 1)))
            mean = [f32(a * inv) for a in acc]
            v = area_resample(mean, self.h, self.w, self.oh, self.ow)
        else:
            v = []
            for c in range(self.c):
                v.extend(area_resample(list(f[c * plane:(c + 1) * plane]), self.h, self.w, self.oh, self.ow))
        if self.center:
            m = sum(v) / len(v)
            m32 = f32(m)
            v = [f32(x - m32) for x in v]
        return normalize_l2(v)

    def describe(self, frames):
        return [self.describe_one(frames.frame(i)) for i in range(frames.n)]


if __name__ == "__main__":
    run(Raw)
