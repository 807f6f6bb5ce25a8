# PyTorch eager reference of hire-ime's default-size IME network (crates/hire-ime/src/network/model.rs,
# config.rs defaults: small CNN on a 2 x 48 x 48 wrist view, GRU over a 25-step 12-feature history, FiLM
# on a 128-wide CCE, heads for rho, delta_perp (2), W_ref (6) and S (6)), for the speed ratio. Timed as
# the Rust side (crates/hire-ime/examples/ime_train_perf.rs): train step at batch 32 = forward + loss
# (loss.rs weights: SmoothL1 rho + SmoothL1 delta_perp + 0.5 MSE W + 0.2 BCE S) + backward + global-norm
# clip + AdamW; inputs given as tensors.
# Run: python3 bench/reference/ime_reference.py [threads] [steps]
import sys, time, torch, torch.nn as nn
import torch.nn.functional as F

B, C, S, T, PHYS = 32, 2, 48, 25, 12
CH, VIS, GRU_H, CCE, HID, DP = (16, 32, 64), 64, 64, 128, 128, 2


class ImeNet(nn.Module):
    def __init__(s):
        super().__init__()
        s.convs = nn.ModuleList([nn.Conv2d(i, o, 3, stride=2, padding=1) for i, o in zip((C,) + CH[:2], CH)])
        s.proj = nn.Linear(CH[2], VIS)
        s.gru = nn.GRU(PHYS, GRU_H, batch_first=True)
        s.fuse, s.film, s.hidden = nn.Linear(VIS + GRU_H, HID), nn.Linear(CCE, 2 * HID), nn.Linear(HID, HID)
        s.rho, s.dp, s.w, s.s = nn.Linear(HID, 1), nn.Linear(HID, DP), nn.Linear(HID, 6), nn.Linear(HID, 6)

    def forward(s, img, hist, cce):
        x = img
        for c in s.convs:
            x = F.relu(c(x))
        v = F.relu(s.proj(x.mean((2, 3))))
        _, h = s.gru(hist)
        x = s.fuse(torch.cat([v, h[0]], 1))
        gamma, beta = s.film(cce).chunk(2, 1)
        x = F.relu(x * (gamma + 1) + beta)
        x = F.relu(s.hidden(x))
        return s.rho(x), s.dp(x), s.w(x), s.s(x)


def loss(out, tgt):
    rho, dp, w, sl = out
    return (F.smooth_l1_loss(rho, tgt[0]) + F.smooth_l1_loss(dp, tgt[1]) + 0.5 * F.mse_loss(w, tgt[2])
            + 0.2 * F.binary_cross_entropy_with_logits(sl, tgt[3]))


def stats(ts):
    ts = sorted(ts)
    return ts[len(ts) // 2] * 1e3, ts[min(len(ts) - 1, int(len(ts) * 0.99))] * 1e3


if __name__ == "__main__":
    threads = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    torch.manual_seed(0)
    torch.set_num_threads(threads)
    m = ImeNet()
    img, hist, cce = torch.rand(B, C, S, S), torch.randn(B, T, PHYS), torch.randn(B, CCE)
    tgt = (torch.randn(B, 1), torch.randn(B, DP), torch.randn(B, 6), (torch.rand(B, 6) > 0.5).float())
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3, weight_decay=1e-4)
    ts = []
    for i in range(steps + 5):
        t0 = time.perf_counter()
        l = loss(m(img, hist, cce), tgt); opt.zero_grad(); l.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0); opt.step(); l.item()
        if i >= 5:
            ts.append(time.perf_counter() - t0)
    print("torch ime train step B=32 threads=%d: median=%.2fms p99=%.2fms" % ((threads,) + stats(ts)))
