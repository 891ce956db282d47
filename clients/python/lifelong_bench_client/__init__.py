"""Client side of the lifelong-bench external-method protocol (docs/external-protocol.md).

Subclass `Method`, implement `describe` (and `train_epoch` etc. if the method learns), and
call `run(MyMethod)` from your script; the harness starts it with
`[methods.mine] kind = "external", command = ["python3", "my_method.py"]`.

Pure Python (standard library only). When numpy is installed, `Frames.numpy()` returns
the frames as an (n, c, h, w) float32 array, and `describe` may return a numpy array.

stdout carries the protocol: print diagnostics to stderr (the harness forwards them).
"""
import array
import json
import struct
import sys

PROTOCOL_VERSION = 1

__all__ = ["Method", "Frames", "Segment", "run", "PROTOCOL_VERSION"]


class Frames:
    """n frames of shape (c, h, w), row-major float32 values in `data` (a float sequence:
    a memoryview of format 'f', or an array('f'))."""

    def __init__(self, shape, data):
        self.n, self.c, self.h, self.w = (int(v) for v in shape)
        self.data = data

    @property
    def frame_len(self):
        return self.c * self.h * self.w

    def frame(self, i):
        """Values of frame i (channel-major: all of channel 0, then channel 1, ...)."""
        k = self.frame_len
        return self.data[i * k:(i + 1) * k]

    def numpy(self):
        import numpy as np

        return np.frombuffer(self.data, dtype=np.float32).reshape(self.n, self.c, self.h, self.w)


class Segment:
    """The segment being trained on: its frames with their metadata (`metas`: one dict per
    frame with id, trajectory, visit, index, position [x, y, z] in metres, yaw, timestamp),
    and the call's context (global_epoch, epoch_in_segment, seed, radii)."""

    def __init__(self, header, frames):
        self.info = header.get("segment", {})
        self.index = self.info.get("index")
        self.domain = self.info.get("domain")
        self.trajectory = self.info.get("trajectory")
        self.metas = header.get("frames", [])
        self.frames = frames
        self.global_epoch = header.get("global_epoch")
        self.epoch_in_segment = header.get("epoch_in_segment")
        self.seed = header.get("seed")
        self.positive_radius_m = header.get("positive_radius_m")
        self.negative_radius_m = header.get("negative_radius_m")


class Method:
    """Base class of a method. Override what the method needs; defaults do nothing."""

    #: Descriptor length (set it, or return it from `hello`).
    descriptor_dim = None

    def hello(self, params, frame_shape, seed):
        """Called once with the protocol's `params` table, the frame shape (c, h, w) and the
        cell's seed. Return None or a dict with `descriptor_dim` (required unless set on
        the class), optionally `parameters` (int) and `keeps_raw_frames` (bool)."""
        return None

    def begin_domain(self, domain, modality, stream_index):
        pass

    def train_epoch(self, segment):
        """One epoch over `segment`. Return None (nothing learned: 0 samples), the mean loss
        (float; samples = the segment's frames), a (loss or None, samples) pair, or a
        (loss or None, samples, terms) triple with terms a dict of the loss's terms (name:
        float, written to losses.csv)."""
        return None

    def end_segment(self, segment):
        pass

    def describe(self, frames):
        """Return one descriptor per frame: a list of sequences of floats, or an (n, D)
        numpy array. Inner-product retrieval: rows must be L2-normalized."""
        raise NotImplementedError

    def memory(self):
        """Optional memory report: None or a dict (store_bytes, static_traces, clusters,
        dynamic_traces, replays, shares = [{kind, group, share, reward_ratio}])."""
        return None

    def save_state(self):
        """Bytes to restore the method with after an interruption, or None (unsupported)."""
        return None

    def load_state(self, data):
        pass


def _read_exact(stream, n):
    """n bytes from the stream (None at its end), read in place without extra copies."""
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = stream.readinto(view[got:])
        if not k:
            return None
        got += k
    return buf


def _read(stream):
    head = _read_exact(stream, 4)
    if head is None:
        return None, None
    (n,) = struct.unpack("<I", head)
    text = _read_exact(stream, n)
    if text is None:
        return None, None
    header = json.loads(text.decode("utf-8"))
    payload = _read_exact(stream, int(header.get("payload_bytes", 0)))
    if payload is None:
        return None, None
    pf = header.get("payload_file")
    if pf:
        # The payload is in a shared-memory file: map it (no copy). The mapping outlives
        # the file, which the harness removes once the reply is in.
        import mmap

        n = int(pf["bytes"])
        with open(pf["path"], "rb") as f:
            mm = mmap.mmap(f.fileno(), n, access=mmap.ACCESS_READ) if n else b""
        payload = memoryview(mm)[:n]
    return header, payload


def _write(stream, header, payload=b""):
    header = dict(header)
    header["payload_bytes"] = len(payload)
    text = json.dumps(header).encode("utf-8")
    stream.write(struct.pack("<I", len(text)))
    stream.write(text)
    stream.write(payload)
    stream.flush()


def _floats(payload):
    """The payload's little-endian f32 values: a zero-copy view on little-endian machines."""
    if sys.byteorder == "little":
        return memoryview(payload).cast("f")
    a = array.array("f")
    a.frombytes(payload)
    a.byteswap()
    return a


try:  # looked up once: a failed import is retried (and costs a path scan) on every call
    import numpy as _np
except ImportError:
    _np = None


def _encode_descriptors(rows, n, dim):
    if _np is not None and isinstance(rows, _np.ndarray):
        arr = _np.ascontiguousarray(rows, dtype="<f4")
        return list(arr.shape), arr.tobytes()
    flat = array.array("f")
    count = 0
    width = None
    for r in rows:
        r = list(r)
        width = len(r) if width is None else width
        if len(r) != width:
            raise ValueError("describe returned rows of different lengths")
        flat.extend(r)
        count += 1
    if sys.byteorder == "big":
        flat.byteswap()
    return [count, width if width is not None else dim], flat.tobytes()


def run(factory):
    """Serves the protocol on stdin/stdout until `shutdown`: `factory()` builds the method."""
    inp, out = sys.stdin.buffer, sys.stdout.buffer
    # Nothing else may write to the protocol stream.
    sys.stdout = sys.stderr
    method = factory()
    while True:
        header, payload = _read(inp)
        if header is None:
            return
        kind = header.get("type")
        try:
            if kind == "hello":
                if header.get("version") != PROTOCOL_VERSION:
                    raise ValueError(f"harness speaks protocol {header.get('version')}, client {PROTOCOL_VERSION}")
                info = method.hello(header.get("params", {}), tuple(header["frame_shape"]), header.get("seed")) or {}
                dim = info.get("descriptor_dim", method.descriptor_dim)
                method.descriptor_dim = dim
                reply = {"type": "hello", "version": PROTOCOL_VERSION, "descriptor_dim": dim, "payload_file": True}
                for k in ("parameters", "keeps_raw_frames"):
                    if k in info:
                        reply[k] = info[k]
                _write(out, reply)
            elif kind == "begin_domain":
                method.begin_domain(header.get("domain"), header.get("modality"), header.get("stream_index"))
                _write(out, {"type": "ok"})
            elif kind in ("train_epoch", "end_segment"):
                seg = Segment(header, Frames(header["shape"], _floats(payload)))
                if kind == "train_epoch":
                    r = method.train_epoch(seg)
                    terms = None
                    if r is None:
                        loss, samples = None, 0
                    elif isinstance(r, tuple) and len(r) == 3:
                        loss, samples, terms = r
                    elif isinstance(r, tuple):
                        loss, samples = r
                    else:
                        loss, samples = r, len(seg.metas)
                    reply = {"type": "epoch", "loss": None if loss is None else float(loss), "samples": int(samples)}
                    if terms:
                        reply["terms"] = {str(k): float(v) for k, v in terms.items()}
                    _write(out, reply)
                else:
                    method.end_segment(seg)
                    _write(out, {"type": "ok"})
            elif kind == "describe":
                frames = Frames(header["shape"], _floats(payload))
                shape, data = _encode_descriptors(method.describe(frames), frames.n, method.descriptor_dim)
                _write(out, {"type": "descriptors", "shape": shape}, data)
            elif kind == "memory":
                m = method.memory()
                _write(out, {"type": "memory", "activity": m} if m is not None else {"type": "memory"})
            elif kind == "save_state":
                s = method.save_state()
                _write(out, {"type": "unsupported"} if s is None else {"type": "state"}, s or b"")
            elif kind == "load_state":
                method.load_state(payload)
                _write(out, {"type": "ok"})
            elif kind == "shutdown":
                _write(out, {"type": "ok"})
                return
            else:
                _write(out, {"type": "error", "message": f"unknown request `{kind}`"})
        except Exception as e:  # reported to the harness, which stops the run with it
            import traceback

            traceback.print_exc(file=sys.stderr)
            _write(out, {"type": "error", "message": f"{type(e).__name__}: {e}"})
