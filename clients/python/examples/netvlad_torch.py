"""A PyTorch NetVLAD method as an external client (needs torch and numpy; not run in CI).

Encoder 3→16→32→64 (3×3 convolutions, strides 1, 2, 2, circular padding along the width
because panoramas wrap, zero padding along the height, ReLU), NetVLAD pooling (K clusters,
soft assignment, intra- and L2 normalization), trained per segment with a triplet loss on
tuples mined from the frames' positions (positives within positive_radius_m of an anchor
from another visit, negatives beyond negative_radius_m), Adam. Plain fine-tuning: no
memory of earlier segments (add yours here).

    [methods.netvlad-torch]
    kind = "external"
    command = ["python3", "clients/python/examples/netvlad_torch.py"]
    params = { clusters = 16, lr = 0.001, batch = 16, margin = 0.5 }
"""
import io
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from lifelong_bench_client import Method, run  # noqa: E402


class Encoder(nn.Module):
    def __init__(self, c_in):
        super().__init__()
        self.convs = nn.ModuleList(
            [nn.Conv2d(c_in, 16, 3, 1), nn.Conv2d(16, 32, 3, 2), nn.Conv2d(32, 64, 3, 2)]
        )

    def forward(self, x):
        for conv in self.convs:
            x = F.pad(x, (1, 1, 0, 0), mode="circular")  # width wraps around
            x = F.pad(x, (0, 0, 1, 1))  # height: zeros
            x = F.relu(conv(x))
        return x


class NetVLAD(nn.Module):
    def __init__(self, k, d):
        super().__init__()
        self.assign = nn.Conv2d(d, k, 1)
        self.centroids = nn.Parameter(torch.randn(k, d) * 0.1)

    def forward(self, x):
        n, d = x.shape[:2]
        x = F.normalize(x, dim=1)
        a = F.softmax(self.assign(x).flatten(2), dim=1)  # n × K × HW
        xf = x.flatten(2)  # n × D × HW
        vlad = torch.einsum("nkp,ndp->nkd", a, xf) - a.sum(2).unsqueeze(2) * self.centroids.unsqueeze(0)
        vlad = F.normalize(vlad, dim=2)
        return F.normalize(vlad.flatten(1), dim=1)


class NetVladTorch(Method):
    def hello(self, params, frame_shape, seed):
        torch.manual_seed(int(seed))
        torch.set_num_threads(int(params.get("threads", 2)))
        self.rng = np.random.default_rng(int(seed))
        self.k = int(params.get("clusters", 16))
        self.batch = int(params.get("batch", 16))
        self.margin = float(params.get("margin", 0.5))
        self.net = nn.Sequential(Encoder(frame_shape[0]), NetVLAD(self.k, 64))
        self.opt = torch.optim.Adam(self.net.parameters(), lr=float(params.get("lr", 1e-3)))
        return {"descriptor_dim": self.k * 64, "parameters": sum(p.numel() for p in self.net.parameters())}

    def train_epoch(self, segment):
        x = torch.from_numpy(segment.frames.numpy().copy())
        pos = np.array([m["position"][:2] for m in segment.metas])
        visit = np.array([m["visit"] for m in segment.metas])
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        anchors = [i for i in range(len(pos)) if ((d[i] <= segment.positive_radius_m) & (visit != visit[i])).any()]
        if not anchors:
            return None
        self.net.train()
        losses = []
        order = self.rng.permutation(anchors)
        for start in range(0, len(order), self.batch):
            a = order[start:start + self.batch]
            p = [self.rng.choice(np.flatnonzero((d[i] <= segment.positive_radius_m) & (visit != visit[i]))) for i in a]
            n = [self.rng.choice(np.flatnonzero(d[i] > segment.negative_radius_m)) for i in a]
            fa, fp, fn = (self.net(x[torch.as_tensor(np.asarray(idx))]) for idx in (a, p, n))
            loss = F.relu((fa - fp).norm(dim=1) - (fa - fn).norm(dim=1) + self.margin).mean()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            losses.append(float(loss.detach()))
        return float(np.mean(losses)), len(anchors)

    def describe(self, frames):
        self.net.eval()
        with torch.no_grad():
            return self.net(torch.from_numpy(frames.numpy().copy())).numpy()

    def save_state(self):
        buf = io.BytesIO()
        torch.save({"net": self.net.state_dict(), "opt": self.opt.state_dict(), "rng": self.rng.bit_generator.state}, buf)
        return buf.getvalue()

    def load_state(self, data):
        s = torch.load(io.BytesIO(bytes(data)), weights_only=False)
        self.net.load_state_dict(s["net"])
        self.opt.load_state_dict(s["opt"])
        self.rng.bit_generator.state = s["rng"]


if __name__ == "__main__":
    run(NetVladTorch)
