#!/usr/bin/env python3
"""PyTorch anchor of `glass bench model` (embedded in the binary with include_str!).

Usage: pytorch_matr.py DIR --runs N --threads T [--train]

A transcription, in plain PyTorch, of the 2D3D-MATR forward (minhaolee/2D3DMATR c8ddbb9 with
qinzheng93/vision3d 7c61728: image_backbone.py, point_backbone.py, fusion_module.py, model.py,
vision3d layers and ops), op for op, with the reference's module names so that glass's
weights load with load_state_dict(strict=True). The public code itself needs vision3d's CUDA
extensions for data loading only; its forward uses the torch ops written here.

DIR holds config.json (widths and matching numbers), weights.safetensors, image.npy
(1, C, H, W) and the graph pyramid points_i / neighbors_i / subsampling_i / upsampling_i .npy.
For each stage (image_backbone, point_backbone, transformer, pyramid, matching) and the whole
forward (forward_total) the median wall time of N runs after one warm-up is measured in ms, with
the peak RSS of those runs. Prints one JSON line with the times, "<stage>_peak_mb", and the
match checksums "num_coarse", "coarse_key_sum", "num_fine", "fine_key_sum".

With --train, one training step of the reference instead (`glass bench train`): model.train(),
the features with gradients, loss.py's OverallLoss (coarse circle loss over all nodes with the
code's negative rule, fine circle loss on squared distances of the sampled pairs), backward,
torch.optim.Adam(lr 1e-4, weight_decay 1e-6) step, zero_grad. DIR then also holds the ground
truth: gt_img_nodes, gt_pcd_nodes, gt_img_overlaps, gt_pcd_overlaps (patch pairs),
fine_pixels_hw, fine_pcd_indices (the sampled pixel-point pairs), depth_mm (H, W), intrinsics,
transform; config.json has a "loss" section. The coarse ground truth is given, as the
reference's trainer builds it inside forward with KeOps on a GPU (its CPU stand-in is slow).
Prints the median ms of N steps after one warm-up for "train_forward", "train_loss",
"train_backward", "train_optimizer" and "train_step" (their sum, measured as one), the peak RSS,
and the losses of the first step ("c_loss", "f_loss").
"""

import json
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file


def groups(c):
    g = 32
    while g > 1:
        if c % g == 0 and c // g >= 8:
            return g
        g //= 2
    raise ValueError(c)


def lrelu(x):
    return F.leaky_relu(x, 0.2)


class ConvBlock(nn.Module):
    def __init__(self, cin, cout, k, stride=1, padding=0, dilation=1, norm=True, act=True):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride=stride, padding=padding, dilation=dilation)
        self.norm = nn.GroupNorm(groups(cout), cout) if norm else nn.Identity()
        self.act = act

    def forward(self, x):
        x = self.norm(self.conv(x))
        return lrelu(x) if self.act else x


class BasicBlock(nn.Module):
    def __init__(self, cin, cout, stride=1, dilation=1):
        super().__init__()
        self.conv1 = ConvBlock(cin, cout, 3, stride, 1, dilation)
        self.conv2 = ConvBlock(cout, cout, 3, 1, 1, dilation, act=False)
        self.identity = nn.Identity() if stride == 1 else ConvBlock(cin, cout, 3, stride, 1, dilation, act=False)

    def forward(self, x):
        return lrelu(self.identity(x) + self.conv2(self.conv1(x)))


def conv1x1(cin, cout):
    return ConvBlock(cin, cout, 1, norm=False, act=False)


def refine(cin, cout):
    return nn.Sequential(ConvBlock(cin, cin, 3, 1, 1), ConvBlock(cin, cout, 3, 1, 1, norm=False, act=False))


class ImageBackbone(nn.Module):
    def __init__(self, cin, cout, c, d=1):
        super().__init__()
        self.encoder1 = ConvBlock(cin, c, 7, 2, 3)
        self.encoder2 = nn.Sequential(BasicBlock(c, c, 1, d), BasicBlock(c, c, 1, d))
        self.encoder3 = nn.Sequential(BasicBlock(c, 2 * c, 2, d), BasicBlock(2 * c, 2 * c, 1, d))
        self.encoder4 = nn.Sequential(BasicBlock(2 * c, 4 * c, 2, d), BasicBlock(4 * c, 4 * c, 1, d))
        self.decoder4_1 = conv1x1(4 * c, 4 * c)
        self.decoder3_1 = conv1x1(2 * c, 4 * c)
        self.decoder3_2 = refine(4 * c, 2 * c)
        self.decoder2_1 = conv1x1(c, 2 * c)
        self.decoder2_2 = refine(2 * c, c)
        self.decoder1_1 = conv1x1(c, c)
        self.decoder1_2 = refine(c, c)
        self.out_proj = conv1x1(c, cout)

    def forward(self, x):
        s1 = self.encoder1(x)
        s2 = self.encoder2(s1)
        s3 = self.encoder3(s2)
        s4 = self.encoder4(s3)
        l4 = self.decoder4_1(s4)
        l3 = self.decoder3_2(self.decoder3_1(s3) + F.interpolate(l4, size=s3.shape[2:], mode="bilinear", align_corners=True))
        l2 = self.decoder2_2(self.decoder2_1(s2) + F.interpolate(l3, size=s2.shape[2:], mode="bilinear", align_corners=True))
        l1 = self.decoder1_1(s1) + l2
        l1 = self.out_proj(self.decoder1_2(F.interpolate(l1, size=x.shape[2:], mode="bilinear", align_corners=True)))
        return l4, l1


class FeaturePyramid(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.latent_1 = nn.Conv2d(d, d, 1)
        self.latent_2 = nn.Conv2d(d, d, 1)
        self.latent_3 = nn.Conv2d(d, d, 1)
        self.downsample1 = BasicBlock(d, d, 2)
        self.downsample2 = BasicBlock(d, d, 2)

    def forward(self, x):
        s2 = self.downsample1(x)
        s3 = self.downsample2(s2)
        return self.latent_1(x), self.latent_2(s2), self.latent_3(s3)


class GroupNormPack(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.norm = nn.GroupNorm(groups(c), c)

    def forward(self, x):
        return self.norm(x.transpose(0, 1).unsqueeze(0)).squeeze(0).transpose(0, 1)


class Unary(nn.Module):
    def __init__(self, cin, cout, act=True):
        super().__init__()
        self.mlp = nn.Linear(cin, cout)
        self.norm = GroupNormPack(cout)
        self.act = act

    def forward(self, x):
        x = self.norm(self.mlp(x))
        return lrelu(x) if self.act else x


def gather(x, idx):
    return x.index_select(0, idx.view(-1)).view(*idx.shape, *x.shape[1:])


class KPConv(nn.Module):
    def __init__(self, cin, cout, k, sigma):
        super().__init__()
        self.weights = nn.Parameter(torch.zeros(k, cin, cout))
        self.bias = nn.Parameter(torch.zeros(cout))
        self.register_buffer("kernel_points", torch.zeros(k, 3))
        self.sigma = sigma

    def forward(self, q, s, f, idx):
        ps = torch.cat([s, torch.zeros_like(s[:1, :]) + 1e6], 0)
        nb = gather(ps, idx) - q.unsqueeze(1)
        d = nb.unsqueeze(2) - self.kernel_points
        w = torch.clamp(1 - torch.sqrt(torch.sum(d ** 2, dim=3)) / self.sigma, min=0.0).transpose(1, 2)
        nf = gather(torch.cat([f, torch.zeros_like(f[:1, :])], 0), idx)
        out = torch.einsum("mkc,kcd->md", torch.matmul(w, nf), self.weights)
        n = torch.sum(torch.gt(torch.sum(nf, dim=-1), 0.0), dim=-1)
        n = torch.max(n, torch.ones_like(n))
        return out / n.unsqueeze(1) + self.bias


class KPConvBlock(nn.Module):
    def __init__(self, cin, cout, k, sigma):
        super().__init__()
        self.conv = KPConv(cin, cout, k, sigma)
        self.norm = GroupNormPack(cout)

    def forward(self, q, s, f, idx):
        return lrelu(self.norm(self.conv(q, s, f, idx)))


def maxpool(f, idx):
    return gather(torch.cat([f, torch.zeros_like(f[:1, :])], 0), idx).max(1)[0]


class KPRes(nn.Module):
    def __init__(self, cin, cout, k, sigma, strided=False):
        super().__init__()
        mid = cout // 4
        self.unary1 = Unary(cin, mid)
        self.conv = KPConvBlock(mid, mid, k, sigma)
        self.unary2 = Unary(mid, cout, act=False)
        self.unary_shortcut = Unary(cin, cout, act=False) if cin != cout else nn.Identity()
        self.strided = strided

    def forward(self, q, s, f, idx):
        r = self.unary2(self.conv(q, s, self.unary1(f), idx))
        sc = maxpool(f, idx) if self.strided else f
        return lrelu(r + self.unary_shortcut(sc))


def knn_interp(q, s, f, idx):
    s = torch.cat((s, torch.zeros_like(s[:1, :])), 0)
    f = torch.cat((f, torch.zeros_like(f[:1, :])), 0)
    kp, kf = gather(s, idx), gather(f, idx)
    sq = (q.unsqueeze(1) - kp).pow(2).sum(dim=-1)
    w = torch.ne(idx, s.shape[0] - 1).float() / (sq + 1e-8)
    w = w / (w.sum(dim=1, keepdim=True) + 1e-8)
    return (kf * w.unsqueeze(-1)).sum(dim=1)


class PointBackbone(nn.Module):
    def __init__(self, cin, cout, c, k, sigma):
        super().__init__()
        s = [sigma * 2 ** i for i in range(4)]
        self.encoder1_1 = KPConvBlock(cin, c, k, s[0])
        self.encoder1_2 = KPRes(c, 2 * c, k, s[0])
        self.encoder2_1 = KPRes(2 * c, 2 * c, k, s[0], True)
        self.encoder2_2 = KPRes(2 * c, 4 * c, k, s[1])
        self.encoder2_3 = KPRes(4 * c, 4 * c, k, s[1])
        self.encoder3_1 = KPRes(4 * c, 4 * c, k, s[1], True)
        self.encoder3_2 = KPRes(4 * c, 8 * c, k, s[2])
        self.encoder3_3 = KPRes(8 * c, 8 * c, k, s[2])
        self.encoder4_1 = KPRes(8 * c, 8 * c, k, s[2], True)
        self.encoder4_2 = KPRes(8 * c, 16 * c, k, s[3])
        self.encoder4_3 = KPRes(16 * c, 16 * c, k, s[3])
        self.decoder3 = Unary(24 * c, 8 * c)
        self.decoder2 = Unary(12 * c, 4 * c)
        self.decoder1 = Unary(6 * c, 2 * c)
        self.out_proj = nn.Linear(2 * c, cout)

    def forward(self, f, p, nb, sub, up):
        f1 = self.encoder1_2(p[0], p[0], self.encoder1_1(p[0], p[0], f, nb[0]), nb[0])
        f2 = self.encoder2_1(p[1], p[0], f1, sub[0])
        f2 = self.encoder2_3(p[1], p[1], self.encoder2_2(p[1], p[1], f2, nb[1]), nb[1])
        f3 = self.encoder3_1(p[2], p[1], f2, sub[1])
        f3 = self.encoder3_3(p[2], p[2], self.encoder3_2(p[2], p[2], f3, nb[2]), nb[2])
        f4 = self.encoder4_1(p[3], p[2], f3, sub[2])
        f4 = self.encoder4_3(p[3], p[3], self.encoder4_2(p[3], p[3], f4, nb[3]), nb[3])
        l3 = self.decoder3(torch.cat([knn_interp(p[2], p[3], f4, up[2]), f3], 1))
        l2 = self.decoder2(torch.cat([knn_interp(p[1], p[2], l3, up[1]), f2], 1))
        l1 = self.decoder1(torch.cat([knn_interp(p[0], p[1], l2, up[0]), f1], 1))
        return f4, self.out_proj(l1)


def fourier(x, length=10):
    bs, n = x.shape[:-1], x.shape[-1]
    v = x.view(-1, 1, n)
    th = (2.0 ** torch.arange(0, length).float()).view(1, -1, 1) * v
    e = torch.cat([torch.sin(th), torch.cos(th)], dim=-1).view(*bs, 2 * length * n)
    return torch.cat([x, e], dim=-1)


class MHA(nn.Module):
    def __init__(self, d, h):
        super().__init__()
        self.h = h
        self.q_token_layer = nn.Linear(d, d)
        self.k_token_layer = nn.Linear(d, d)
        self.v_token_layer = nn.Linear(d, d)

    def forward(self, q, k, v):
        b, n, d = q.shape
        m = k.shape[1]
        c = d // self.h
        q = self.q_token_layer(q).view(b, n, self.h, c).permute(0, 2, 1, 3)
        k = self.k_token_layer(k).view(b, m, self.h, c).permute(0, 2, 1, 3)
        a = F.softmax(torch.einsum("bhnc,bhmc->bhnm", q, k) / c ** 0.5, dim=-1)
        v = self.v_token_layer(v).view(b, m, self.h, c).permute(0, 2, 1, 3)
        return torch.matmul(a, v).permute(0, 2, 1, 3).reshape(b, n, d)


class AttentionLayer(nn.Module):
    def __init__(self, d, h):
        super().__init__()
        self.attention = MHA(d, h)
        self.linear = nn.Linear(d, d)
        self.norm = nn.LayerNorm(d)

    def forward(self, q, k):
        return self.norm(self.linear(self.attention(q, k, k)) + q)


class AttentionOutput(nn.Module):
    def __init__(self, d):
        super().__init__()
        self.expand = nn.Linear(d, 2 * d)
        self.squeeze = nn.Linear(2 * d, d)
        self.norm = nn.LayerNorm(d)

    def forward(self, x):
        return self.norm(x + self.squeeze(F.relu(self.expand(x))))


class TransformerLayer(nn.Module):
    def __init__(self, d, h):
        super().__init__()
        self.attention = AttentionLayer(d, h)
        self.output = AttentionOutput(d)

    def forward(self, q, k):
        return self.output(self.attention(q, k))


class Fusion(nn.Module):
    def __init__(self, ci, cp, cout, d, h, blocks, length):
        super().__init__()
        self.img_emb_proj = nn.Linear(4 * length + 2, d)
        self.pcd_emb_proj = nn.Linear(6 * length + 3, d)
        self.img_in_proj = nn.Linear(ci, d)
        self.pcd_in_proj = nn.Linear(cp, d)
        self.out_proj = nn.Linear(d, cout)
        self.blocks = blocks
        self.length = length
        self.transformer = nn.ModuleList([TransformerLayer(d, h) for _ in blocks])

    def forward(self, fi, pi, fp, pp):
        ti = self.img_in_proj(fi) + self.img_emb_proj(fourier(pi, self.length))
        tp = self.pcd_in_proj(fp) + self.pcd_emb_proj(fourier(pp - pp.mean(dim=1), self.length))
        for layer, block in zip(self.transformer, self.blocks):
            if block == "self":
                ti, tp = layer(ti, ti), layer(tp, tp)
            else:
                ti = layer(ti, tp)
                tp = layer(tp, ti)
        return self.out_proj(ti), self.out_proj(tp)


class Model(nn.Module):
    def __init__(self, cfg):
        super().__init__()
        ib, pb, tr = cfg["image_backbone"], cfg["point_backbone"], cfg["transformer"]
        self.img_backbone = ImageBackbone(ib["in"], ib["out"], ib["init"], ib["dilation"])
        self.pcd_backbone = PointBackbone(pb["in"], pb["out"], pb["init"], pb["kernel"], pb["sigma"])
        self.transformer = Fusion(4 * ib["init"], 16 * pb["init"], tr["out"], tr["hidden"], tr["heads"], tr["blocks"], tr["length"])
        self.img_pyramid = FeaturePyramid(tr["out"])


def sqdist(x, y):
    return (torch.sum(x ** 2, -1).unsqueeze(-1) - 2 * torch.matmul(x, y.transpose(-1, -2)) + torch.sum(y ** 2, -1).unsqueeze(-2)).clamp(min=0.0)


def partition(points, nodes, limit):
    d = sqdist(nodes, points)
    p2n = d.min(dim=0)[1]
    sizes = torch.zeros(nodes.shape[0], dtype=torch.long)
    u, c = torch.unique(p2n, return_counts=True)
    sizes[u] = c
    masks = torch.zeros_like(d, dtype=torch.bool)
    masks[p2n, torch.arange(points.shape[0])] = True
    d.masked_fill_(~masks, 1e12)
    k = min(int(masks.sum(1).max()), limit)
    knn = d.topk(k=k, dim=1, largest=False)[1]
    km = torch.eq(p2n[knn], torch.arange(nodes.shape[0]).unsqueeze(1))
    knn.masked_fill_(~km, points.shape[0])
    return sizes, knn, km


def patch_indices(h, w, hc, wc, stride):
    idx = torch.arange(h * w).view(hc, h // hc, wc, w // wc).permute(0, 2, 1, 3)
    return idx[..., ::stride, ::stride].contiguous().view(hc * wc, -1)


def mutual_topk(s, k, largest):
    n, m = s.shape
    r = torch.zeros_like(s, dtype=torch.bool)
    r[torch.arange(n).view(n, 1).expand(-1, k), s.topk(k=k, largest=largest, dim=1)[1]] = True
    c = torch.zeros_like(s, dtype=torch.bool)
    c[s.topk(k=k, largest=largest, dim=0)[1], torch.arange(m).view(1, m).expand(k, -1)] = True
    return torch.logical_and(r, c)


def batch_mutual_topk(s, k, col_masks, threshold):
    b, n, m = s.shape
    bi = torch.arange(b)
    r = torch.zeros_like(s, dtype=torch.bool)
    r[bi.view(b, 1, 1).expand(-1, n, k), torch.arange(n).view(1, n, 1).expand(b, -1, k), s.topk(k=k, dim=2)[1]] = True
    c = torch.zeros_like(s, dtype=torch.bool)
    c[bi.view(b, 1, 1).expand(-1, k, m), s.topk(k=k, dim=1)[1], torch.arange(m).view(1, 1, m).expand(b, k, -1)] = True
    corr = torch.logical_and(torch.logical_and(r, c), torch.gt(s, threshold))
    corr = torch.logical_and(corr, col_masks.unsqueeze(1).expand_as(s))
    return torch.nonzero(corr, as_tuple=True)


def matching(cfg, feats, points_f, points_c):
    img_c, pcd_c, img_f, pcd_f = feats
    pt = cfg["patches"]
    mt = cfg["matching"]
    sizes, knn, km = partition(points_f, points_c, pt["points_in_patch"])
    pcd_masks = torch.logical_and(sizes > 0, sizes > pt["min_node_size"])
    hc, wc = pt["grid"]
    levels, offsets, idx = [], [], []
    off = 0
    for lv in range(pt["levels"]):
        idx.append(patch_indices(pt["height"], pt["width"], hc, wc, pt["stride"]))
        levels.append(torch.full((hc * wc,), lv, dtype=torch.long))
        offsets.append(off)
        off += hc * wc
        hc, wc = hc // 2, wc // 2
    img_levels = torch.cat(levels)
    valid_p = torch.nonzero(pcd_masks, as_tuple=True)[0]
    score = torch.sqrt(sqdist_unit(img_c, pcd_c[pcd_masks]) + 1e-8)
    rows, cols = torch.nonzero(mutual_topk(score, mt["coarse_topk"], False), as_tuple=True)
    sc = score[rows, cols]
    num = min(mt["coarse_num"], sc.numel())
    keep = torch.le(sc, mt["coarse_threshold"])
    if keep.sum().item() < num:
        sc, order = sc.topk(k=num, largest=False)
        rows, cols = rows[order], cols[order]
    else:
        rows, cols = rows[keep], cols[keep]
    img_nodes, pcd_nodes = rows, valid_p[cols]
    node_levels = img_levels[img_nodes]
    padded = torch.cat([pcd_f, torch.zeros_like(pcd_f[:1])], 0)
    all_i, all_p = [], []
    for lv in range(pt["levels"]):
        m = torch.eq(node_levels, lv)
        if m.sum().item() == 0:
            continue
        ii = idx[lv][img_nodes[m] - offsets[lv]]
        pi = knn[pcd_nodes[m]]
        s = 0.5 * (torch.matmul(gather(img_f, ii), gather(padded, pi).transpose(-1, -2)) + 1.0)
        b, r, c = batch_mutual_topk(s, mt["fine_topk"], km[pcd_nodes[m]], mt["fine_threshold"])
        all_i.append(ii[b, r])
        all_p.append(pi[b, c])
    n0 = points_f.shape[0]
    keys = torch.unique(torch.cat(all_i) * n0 + torch.cat(all_p)) if all_i else torch.zeros(0, dtype=torch.long)
    return img_nodes * 100000 + pcd_nodes, keys


def sqdist_unit(x, y):
    return (2.0 - 2.0 * torch.matmul(x, y.transpose(-1, -2))).clamp(min=0.0)


def peak_mb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return None


def reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def measure(runs, fn):
    fn()
    reset_peak()
    times = []
    for _ in range(max(1, runs)):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times)), peak_mb()


def circle_loss(pos, neg, d, scales, lc):
    row_m = torch.logical_and(pos.sum(-1) > 0, neg.sum(-1) > 0)
    col_m = torch.logical_and(pos.sum(-2) > 0, neg.sum(-2) > 0)
    pos_w = d - 1e5 * (~pos).float()
    pos_w = torch.clamp(pos_w - lc["pos_optimal"], min=0.0)
    if scales is not None:
        pos_w = pos_w * scales
    pos_w = pos_w.detach()
    neg_w = d + 1e5 * (~neg).float()
    neg_w = torch.clamp(lc["neg_optimal"] - neg_w, min=0.0).detach()
    g = lc["log_scale"]
    pl = g * pos_w * (d - lc["pos_margin"])
    nl = g * neg_w * (lc["neg_margin"] - d)
    lr = F.softplus(torch.logsumexp(pl, dim=-1) + torch.logsumexp(nl, dim=-1)) / g
    lcol = F.softplus(torch.logsumexp(pl, dim=-2) + torch.logsumexp(nl, dim=-2)) / g
    return (lr[row_m].mean() + lcol[col_m].mean()) / 2


def apply_transform(points, t):
    return points @ t[:3, :3].T + t[:3, 3]


def train_step_fns(cfg, model, d, image, ones, p, nb, sub, up):
    load = lambda n: torch.from_numpy(np.load(f"{d}/{n}.npy"))
    gi, gp = load("gt_img_nodes"), load("gt_pcd_nodes")
    go = torch.minimum(load("gt_img_overlaps"), load("gt_pcd_overlaps"))
    fine_hw, fine_pcd = load("fine_pixels_hw"), load("fine_pcd_indices")
    depth, k, t = load("depth_mm"), load("intrinsics"), load("transform")
    lc, lf = cfg["loss"]["coarse"], cfg["loss"]["fine"]
    hc, wc = cfg["patches"]["grid"]
    h, w = depth.shape
    # Pixel geometry of the fine loss (inputs of the loss, no gradient).
    z = depth / 1000.0
    z = torch.where(z > 6.0, torch.zeros_like(z), z)
    vv, uu = torch.meshgrid(torch.arange(h).float(), torch.arange(w).float(), indexing="ij")
    img_pts = torch.stack([(uu - k[0, 2]) * z / k[0, 0], (vv - k[1, 2]) * z / k[1, 1], z], -1).view(-1, 3)
    cam = apply_transform(p[0], t)
    pcd_px = torch.stack([k[1, 1] * cam[:, 1] / cam[:, 2].clamp(min=1e-8) + k[1, 2],
                          k[0, 0] * cam[:, 0] / cam[:, 2].clamp(min=1e-8) + k[0, 2]], -1)
    flat = fine_hw[:, 0] * w + fine_hw[:, 1]
    d3 = torch.cdist(img_pts[flat], cam[fine_pcd])
    d2 = torch.cdist(fine_hw.float(), pcd_px[fine_pcd])
    f_pos = torch.logical_and(d3 < lf["pos_radius_3d"], d2 < lf["pos_radius_2d"])
    f_neg = torch.logical_or(d3 > lf["neg_radius_3d"], d2 > lf["neg_radius_2d"])
    opt = torch.optim.Adam(model.parameters(), lr=1e-4, weight_decay=1e-6)

    def forward():
        l4, l1 = model.img_backbone(image)
        f4, pf = model.pcd_backbone(ones, p, nb, sub, up)
        fi = F.interpolate(l4, size=(hc, wc), mode="bilinear", align_corners=True)
        fi = fi.squeeze(0).view(-1, hc * wc).transpose(0, 1).unsqueeze(0)
        grid = torch.cartesian_prod(torch.linspace(0.0, 1.0, hc), torch.linspace(0.0, 1.0, wc)).unsqueeze(0)
        ti, tp = model.transformer(fi, grid, f4.unsqueeze(0), p[3].unsqueeze(0))
        x = ti.transpose(1, 2).contiguous().view(1, -1, hc, wc)
        lv = [y.squeeze(0).view(y.shape[1], -1).transpose(0, 1).contiguous() for y in model.img_pyramid(x)]
        img_c = F.normalize(torch.cat(lv, 0), p=2, dim=1)
        pcd_c = F.normalize(tp.squeeze(0), p=2, dim=1)
        c = l1.shape[1]
        img_f = F.normalize(l1.squeeze(0).view(c, -1).transpose(0, 1).contiguous(), p=2, dim=1)
        pcd_f = F.normalize(pf, p=2, dim=1)
        return img_c, pcd_c, img_f, pcd_f

    def loss(feats):
        img_c, pcd_c, img_f, pcd_f = feats
        dc = torch.sqrt(sqdist_unit(img_c, pcd_c) + 1e-8)
        ov = torch.zeros_like(dc)
        ov[gi, gp] = go
        pos = ov > lc["pos_overlap"]
        neg = ov < lc["neg_overlap"]
        c_loss = circle_loss(pos, neg, dc, torch.sqrt(ov * pos.float()), lc)
        df = sqdist(img_f[flat], pcd_f[fine_pcd])
        f_loss = circle_loss(f_pos, f_neg, df, None, lf)
        return c_loss, f_loss

    return forward, loss, opt


def train_main(cfg, model, d, image, ones, p, nb, sub, up, runs):
    model.train()
    forward, loss, opt = train_step_fns(cfg, model, d, image, ones, p, nb, sub, up)
    parts = {k: [] for k in ["train_forward", "train_loss", "train_backward", "train_optimizer", "train_step"]}
    first = None
    for i in range(max(1, runs) + 1):
        t0 = time.perf_counter()
        feats = forward()
        t1 = time.perf_counter()
        c_loss, f_loss = loss(feats)
        total = c_loss + f_loss
        t2 = time.perf_counter()
        total.backward()
        t3 = time.perf_counter()
        opt.step()
        opt.zero_grad()
        t4 = time.perf_counter()
        if first is None:
            first = (float(c_loss), float(f_loss))
            reset_peak()
            continue
        for key, dt in zip(parts, [t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0]):
            parts[key].append(dt * 1e3)
    out = {"torch": torch.__version__}
    for key, v in parts.items():
        out[key] = float(np.median(v))
    out["train_step_peak_mb"] = peak_mb()
    out["c_loss"], out["f_loss"] = first
    return out


def main():
    d = sys.argv[1]
    runs = int(sys.argv[sys.argv.index("--runs") + 1])
    torch.set_num_threads(int(sys.argv[sys.argv.index("--threads") + 1]))
    cfg = json.load(open(f"{d}/config.json"))
    model = Model(cfg).eval()
    model.load_state_dict(load_file(f"{d}/weights.safetensors"), strict=True)
    load = lambda n: torch.from_numpy(np.load(f"{d}/{n}.npy"))
    image = load("image")
    p = [load(f"points_{i}") for i in range(4)]
    nb = [load(f"neighbors_{i}") for i in range(4)]
    sub = [load(f"subsampling_{i}") for i in range(3)]
    up = [load(f"upsampling_{i}") for i in range(3)]
    ones = torch.ones(p[0].shape[0], cfg["point_backbone"]["in"])
    if "--train" in sys.argv:
        print(json.dumps(train_main(cfg, model, d, image, ones, p, nb, sub, up, runs)))
        return
    hc, wc = cfg["patches"]["grid"]
    out = {"torch": torch.__version__}

    def img_stage():
        return model.img_backbone(image)

    def pcd_stage():
        return model.pcd_backbone(ones, p, nb, sub, up)

    def tr_stage(img, pcd):
        fi = F.interpolate(img[0], size=(hc, wc), mode="bilinear", align_corners=True)
        fi = fi.squeeze(0).view(-1, hc * wc).transpose(0, 1).unsqueeze(0)
        grid = torch.cartesian_prod(torch.linspace(0.0, 1.0, hc), torch.linspace(0.0, 1.0, wc)).unsqueeze(0)
        return model.transformer(fi, grid, pcd[0].unsqueeze(0), p[3].unsqueeze(0))

    def pyr_stage(tokens):
        x = tokens[0].transpose(1, 2).contiguous().view(1, -1, hc, wc)
        lv = [y.squeeze(0).view(y.shape[1], -1).transpose(0, 1).contiguous() for y in model.img_pyramid(x)]
        return F.normalize(torch.cat(lv, 0), p=2, dim=1), F.normalize(tokens[1].squeeze(0), p=2, dim=1)

    def features():
        img, pcd = img_stage(), pcd_stage()
        c, n = pyr_stage(tr_stage(img, pcd))
        f = img[1].shape[1]
        fi = F.normalize(img[1].squeeze(0).view(f, -1).transpose(0, 1).contiguous(), p=2, dim=1)
        return c, n, fi, F.normalize(pcd[1], p=2, dim=1)

    with torch.no_grad():
        img = img_stage()
        out["image_backbone"], out["image_backbone_peak_mb"] = measure(runs, img_stage)
        pcd = pcd_stage()
        out["point_backbone"], out["point_backbone_peak_mb"] = measure(runs, pcd_stage)
        tokens = tr_stage(img, pcd)
        out["transformer"], out["transformer_peak_mb"] = measure(runs, lambda: tr_stage(img, pcd))
        out["pyramid"], out["pyramid_peak_mb"] = measure(runs, lambda: pyr_stage(tokens))
        del img, pcd, tokens
        feats = features()
        out["matching"], out["matching_peak_mb"] = measure(runs, lambda: matching(cfg, feats, p[0], p[3]))
        coarse, fine = matching(cfg, feats, p[0], p[3])
        del feats
        out["forward_total"], out["forward_total_peak_mb"] = measure(runs, lambda: matching(cfg, features(), p[0], p[3]))
    out["num_coarse"] = int(coarse.numel())
    out["coarse_key_sum"] = int(coarse.sum())
    out["num_fine"] = int(fine.numel())
    out["fine_key_sum"] = int(fine.sum())
    print(json.dumps(out))


if __name__ == "__main__":
    main()
