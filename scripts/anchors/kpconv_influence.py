"""The KPConv influence step of glass-model (crates/glass-model/src/layers/kpconv.rs, KpConv::influence)
on the same libtorch, 1 thread, 25k points, 16 neighbours, 15 kernel points: the former
(M, H, K, 3) difference tensor against the expanded |o|^2 - 2 o.k + |k|^2 form computed in place.
Prints the best-of-3 milliseconds of both and their max abs difference.
    ~/.cache/glass/torch-2.13.0/bin/python scripts/anchors/kpconv_influence.py
"""
import time

import torch

torch.set_num_threads(1)
torch.manual_seed(0)
M = N = 25000
H, K, SIGMA = 16, 15, 0.05
pts = torch.rand(N, 3) * 2
nb = torch.randint(0, N, (M, H))
kp = torch.randn(K, 3) * 0.03


def best_ms(f, n=3):
    best, out = 1e9, None
    for _ in range(n):
        s = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - s)
    return best * 1000, out


def offsets():
    padded = torch.cat([pts, torch.zeros(1, 3) + 1e6], 0)
    return padded[nb] - pts.unsqueeze(1)  # (M, H, 3)


def influence_difference_tensor():
    d = offsets().unsqueeze(2) - kp  # (M, H, K, 3)
    return (1 - d.pow(2).sum(3).sqrt() / SIGMA).clamp_min(0).transpose(1, 2)


def influence_expanded():
    o = offsets()
    sq = (o.view(-1, 3) @ kp.T).view(M, H, K).mul_(-2)
    sq.add_((o * o).sum(-1, keepdim=True)).add_((kp * kp).sum(-1))
    sq.clamp_min_(0).sqrt_().mul_(-1 / SIGMA).add_(1).clamp_min_(0)
    return sq.transpose(1, 2)


ms_old, old = best_ms(influence_difference_tensor)
ms_new, new = best_ms(influence_expanded)
print(f"difference tensor {ms_old:.1f} ms, expanded in place {ms_new:.1f} ms "
      f"({ms_old / ms_new:.1f}x), max abs difference {(old - new).abs().max().item():.2e}")
