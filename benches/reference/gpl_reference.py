"""PyTorch reference of the GPL network, for the side-by-side training benchmark.

Same network, shapes, batch, tuples, optimizer and thread count as `bench bench-train`
(src/gpl/bench.rs): encoder 3→16→32→64 (3×3, strides 1,2,2, circular padding along the
width, zero along the height, ReLU), spherical convolution on the 16×16 map (bandwidth 8,
Driscoll–Healy analysis/synthesis as fixed matrices, per-degree channel mix, bias, ReLU),
NetVLAD (K=16, L2-normalized local features, intra + L2 normalization), hardest-pair
triplet loss on squared distances (margin 0.5), Adam lr 1e-3. Prints the same lines.
"""
import argparse
import math
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F


def dh_weights(b):
    j = np.arange(2 * b)
    k = np.arange(b)
    s = np.sin(np.outer(2 * j + 1, 2 * k + 1) * np.pi / (4 * b)) / (2 * k + 1)
    return (2.0 / b) * np.sin(np.pi * (2 * j + 1) / (4 * b)) * s.sum(axis=1)


def legendre(lmax, x):
    p = {}
    s = math.sqrt(max(0.0, 1 - x * x))
    pmm = math.sqrt(1 / (4 * math.pi))
    for m in range(lmax):
        if m > 0:
            pmm *= -math.sqrt((2 * m + 1) / (2 * m)) * s
        p[(m, m)] = pmm
        if m + 1 < lmax:
            p[(m + 1, m)] = x * math.sqrt(2 * m + 3) * pmm
        for l in range(m + 2, lmax):
            a = math.sqrt((4 * l * l - 1) / (l * l - m * m))
            bb = math.sqrt(((l - 1) ** 2 - m * m) / (4 * (l - 1) ** 2 - 1))
            p[(l, m)] = a * (x * p[(l - 1, m)] - bb * p[(l - 2, m)])
    return p


def sht_matrices(b):
    n = 2 * b
    w = dh_weights(b)
    A = np.zeros((n * n, b * b))
    S = np.zeros((b * b, n * n))
    for j in range(n):
        beta = np.pi * (2 * j + 1) / (4 * b)
        lam = legendre(b, math.cos(beta))
        for k in range(n):
            alpha = 2 * np.pi * k / n
            g = j * n + k
            for l in range(b):
                for m in range(l + 1):
                    v = lam[(l, m)]
                    if m == 0:
                        ys = [(l * l + l, v)]
                    else:
                        r = math.sqrt(2) * v
                        ys = [(l * l + l + m, r * math.cos(m * alpha)), (l * l + l - m, r * math.sin(m * alpha))]
                    for c, y in ys:
                        A[g, c] = (2 * np.pi / n) * w[j] * y
                        S[c, g] = y
    return torch.tensor(A, dtype=torch.float32), torch.tensor(S, dtype=torch.float32)


class PanoConv(nn.Module):
    def __init__(self, cin, cout, stride):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, stride=stride, padding=0)

    def forward(self, x):
        x = F.pad(x, (1, 1, 0, 0), mode="circular")
        x = F.pad(x, (0, 0, 1, 1))
        return self.conv(x)


class SphericalConv(nn.Module):
    def __init__(self, b, c):
        super().__init__()
        A, S = sht_matrices(b)
        self.register_buffer("A", A)
        self.register_buffer("S", S)
        deg = torch.tensor([l for l in range(b) for _ in range(2 * l + 1)])
        self.register_buffer("deg", deg)
        self.w = nn.Parameter(torch.eye(c).repeat(b, 1, 1) + 0.01 * torch.randn(b, c, c))
        self.bias = nn.Parameter(torch.zeros(c))
        self.b = b

    def forward(self, x):
        n, c, h, w = x.shape
        f = x.reshape(n, c, h * w) @ self.A  # [n, c, nc]
        wf = self.w[self.deg]  # [nc, o, c]
        y = torch.einsum("ncj,joc->noj", f, wf)
        g = (y @ self.S).reshape(n, -1, h, w) + self.bias.view(1, -1, 1, 1)
        return F.relu(g)


class NetVLAD(nn.Module):
    def __init__(self, k, d):
        super().__init__()
        self.assign = nn.Linear(d, k)
        self.centroids = nn.Parameter(torch.rand(k, d))

    def forward(self, x):
        n, d, h, w = x.shape
        x = F.normalize(x.reshape(n, d, h * w).transpose(1, 2), dim=2)  # [n, p, d]
        a = F.softmax(self.assign(x), dim=2)  # [n, p, k]
        v = a.transpose(1, 2) @ x - a.sum(1).unsqueeze(2) * self.centroids.unsqueeze(0)
        v = F.normalize(v, dim=2).reshape(n, -1)
        return F.normalize(v, dim=1)


class Gpl(nn.Module):
    def __init__(self, spherical=True):
        super().__init__()
        self.enc = nn.ModuleList([PanoConv(3, 16, 1), PanoConv(16, 32, 2), PanoConv(32, 64, 2)])
        self.sph = SphericalConv(8, 64) if spherical else None
        self.vlad = NetVLAD(16, 64)

    def forward(self, x):
        for c in self.enc:
            x = F.relu(c(x))
        if self.sph is not None:
            x = self.sph(x)
        return self.vlad(x)


def triplet(f, pos_mask, neg_mask, margin):
    d = torch.cdist(f, f) ** 2
    dp = torch.where(pos_mask, d, torch.full_like(d, -1e9)).max(1).values
    dn = torch.where(neg_mask, d, torch.full_like(d, 1e9)).min(1).values
    return F.relu(dp + margin - dn).mean()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=30)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-spherical", action="store_true")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = Gpl(spherical=not a.no_spherical)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    frames = torch.rand(200, 3, 64, 64)
    x = frames[: a.batch]
    idx = torch.arange(a.batch)
    pos = (idx.view(-1, 1) ^ 1) == idx.view(1, -1)
    neg = (idx.view(-1, 1) // 2) != (idx.view(1, -1) // 2)
    times = []
    for i in range(a.steps + 2):
        t = time.perf_counter()
        opt.zero_grad()
        loss = triplet(net(x), pos, neg, 0.5)
        loss.backward()
        opt.step()
        if i >= 2:
            times.append((time.perf_counter() - t) * 1e3)
    inf = []
    with torch.no_grad():
        for _ in range(5):
            t = time.perf_counter()
            for c in range(0, 200, 64):
                net(frames[c : c + 64])
            inf.append((time.perf_counter() - t) * 1e3)
    params = sum(p.numel() for p in net.parameters())
    name = "E + NetVLAD" if a.no_spherical else "gpl (E + spherical conv + NetVLAD)"
    print(f"network {name} ({params} parameters), batch {a.batch}, {a.threads} threads (PyTorch {torch.__version__})")
    print(f"train_step_ms median {np.median(times):.1f} (min {min(times):.1f}, {len(times)} steps)")
    print(f"infer_200_ms median {np.median(inf):.1f} (min {min(inf):.1f}, 5 runs)")


if __name__ == "__main__":
    main()
