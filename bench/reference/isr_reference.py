# PyTorch eager reference of hire-isr's default-size ISR (docs/architecture.md#default-sizes), for the speed ratio
# in docs/architecture.md#performance. Same architecture, sizes and ops as crates/hire-isr (model.rs, encoder.rs,
# backbone.rs, expert.rs), timed as follows:
#   - decision at batch 1: Force Perceiver + backbone prefix (once) + prefix K/V (once) + 10 Euler
#     steps of the action expert, no grad;
#   - train step at batch 32: flow loss + 0.1 * forecast loss, backward, AdamW.
# Inputs are given as tensors (the Rust side's resampling and tokenization take < 0.1 ms).
# Run: python3 bench/reference/isr_reference.py [decision_threads] [train_threads] [decisions (0 = skip)]
import sys, time, math, torch, torch.nn as nn

T, K, D_P, HEADS_P, L_P, FFN = 500, 8, 64, 4, 2, 4
FREQS, CONV_K, CONV_C = 8, 5, 64
W, L_B, HEADS = 128, 4, 4
NP, PD, NW, VOCAB, SD = 32, 12 * 12 * 2, 8, 1024, 13
H, A, L_E, STEPS, TF = 10, 7, 2, 10, 16
HF, HID_F, LAMBDA_F = 10, 256, 0.1


def gelu(x):  # same approximation as hire_isr::nn::gelu
    return x * torch.sigmoid(1.702 * x)


def sinus(x, n, pmin, pmax):
    p = pmin * (pmax / pmin) ** (torch.arange(n, dtype=torch.float32) / max(n - 1, 1))
    a = x.unsqueeze(-1) * (2 * math.pi / p)
    return torch.cat([a.sin(), a.cos()], -1)


def attention(q, k, v, mask):  # q [B,H,N,dh], k,v [B,H,M,dh], mask [B,M] or None
    s = q @ k.transpose(-1, -2) / math.sqrt(q.shape[-1])
    if mask is None:
        return s.softmax(-1) @ v
    m = mask[:, None, None, :]
    w = (s + (m - 1.0) * 1e9).softmax(-1) * m
    return w @ v


def heads(x, h):
    b, n, d = x.shape
    return x.view(b, n, h, d // h).transpose(1, 2)


def merge(x):
    b, h, n, dh = x.shape
    return x.transpose(1, 2).reshape(b, n, h * dh)


class LN(nn.Module):  # primitive-op LayerNorm, as in hire-isr
    def __init__(s, d):
        super().__init__(); s.g = nn.Parameter(torch.ones(d)); s.b = nn.Parameter(torch.zeros(d))
    def forward(s, x):
        m = x.mean(-1, keepdim=True); c = x - m
        return c / ((c * c).mean(-1, keepdim=True) + 1e-5).sqrt() * s.g + s.b


class Mlp(nn.Module):
    def __init__(s, i, h, o):
        super().__init__(); s.fc1, s.fc2 = nn.Linear(i, h), nn.Linear(h, o)
    def forward(s, x):
        return s.fc2(gelu(s.fc1(x)))


class MHA(nn.Module):
    def __init__(s, d, h):
        super().__init__(); s.h = h; s.q, s.k, s.v, s.o = (nn.Linear(d, d) for _ in range(4))
    def kv(s, mem):
        return heads(s.k(mem), s.h), heads(s.v(mem), s.h)
    def forward_kv(s, x, kv, mask):
        return s.o(merge(attention(heads(s.q(x), s.h), kv[0], kv[1], mask)))
    def forward(s, x, mem, mask):
        return s.forward_kv(x, s.kv(mem), mask)


class Block(nn.Module):
    def __init__(s, d, h, f):
        super().__init__(); s.ln1, s.attn, s.ln2, s.ffn = LN(d), MHA(d, h), LN(d), Mlp(d, d * f, d)
    def forward(s, x, mask):
        a = s.ln1(x); x = x + s.attn(a, a, mask)
        return x + s.ffn(s.ln2(x))


class ResampleLayer(nn.Module):
    def __init__(s):
        super().__init__()
        s.wq, s.wk, s.wv = nn.Linear(D_P, D_P), nn.Linear(CONV_C, D_P), nn.Linear(CONV_C, D_P)
        s.ln, s.ffn = LN(D_P), Mlp(D_P, D_P * FFN, D_P)
    def forward(s, q, x, mask):
        qt = q + merge(attention(heads(s.wq(q), HEADS_P), heads(s.wk(x), HEADS_P), heads(s.wv(x), HEADS_P), mask))
        return qt + s.ffn(s.ln(qt))


class ForcePerceiver(nn.Module):
    def __init__(s):
        super().__init__()
        feat = 6 + 2 * FREQS
        s.convs = nn.ModuleList([nn.Linear(feat * CONV_K, CONV_C), nn.Linear(CONV_C * CONV_K, CONV_C)])
        s.queries = nn.Parameter(torch.randn(K, D_P) * 0.5)
        s.layers = nn.ModuleList([ResampleLayer() for _ in range(L_P)])
        s.w_o = nn.Linear(D_P, W)
        s.register_buffer("scale", torch.tensor([0.1] * 3 + [1.0] * 3))
    def forward(s, wrench, t_rel, mask):
        m = mask.unsqueeze(-1)
        x = torch.cat([wrench * s.scale, sinus(t_rel, FREQS, 0.2, 40.0)], -1) * m
        for c in s.convs:  # causal conv: left padding, kernel taps concatenated, as in Rust
            xp = nn.functional.pad(x, (0, 0, CONV_K - 1, 0))
            x = gelu(c(torch.cat([xp[:, j:j + x.shape[1]] for j in range(CONV_K)], -1))) * m
        q = s.queries.unsqueeze(0).expand(x.shape[0], K, D_P)
        for l in s.layers:
            q = l(q, x, mask)
        return s.w_o(q)


class Backbone(nn.Module):
    def __init__(s):
        super().__init__()
        s.patch_embed = nn.Linear(PD, W); s.patch_pos = nn.Parameter(torch.randn(NP, W) * 0.02)
        s.word_table = nn.Embedding(VOCAB, W); s.word_pos = nn.Parameter(torch.randn(NW, W) * 0.02)
        s.state_embed = nn.Linear(SD, W); s.force_type = nn.Parameter(torch.randn(1, W) * 0.02)
        s.blocks = nn.ModuleList([Block(W, HEADS, FFN) for _ in range(L_B)]); s.ln_f = LN(W)
    def forward(s, patches, pmask, words, wmask, state, force):
        b = patches.shape[0]
        x = torch.cat([s.patch_embed(patches) + s.patch_pos, s.word_table(words) + s.word_pos,
                       s.state_embed(state).unsqueeze(1), force + s.force_type], 1)
        mask = torch.cat([pmask, wmask, torch.ones(b, 1), torch.ones(b, force.shape[1])], 1)
        for blk in s.blocks:
            x = blk(x, mask)
        return s.ln_f(x), mask


class ExpertLayer(nn.Module):
    def __init__(s):
        super().__init__()
        s.ln1, s.self_attn, s.ln2, s.cross, s.ln3 = LN(W), MHA(W, HEADS), LN(W), MHA(W, HEADS), LN(W)
        s.ffn = Mlp(W, W * FFN, W)


class Expert(nn.Module):
    def __init__(s):
        super().__init__()
        s.in_proj = nn.Linear(A, W); s.time_mlp = Mlp(2 * TF, W, W)
        s.pos = nn.Parameter(torch.randn(H, W) * 0.02)
        s.layers = nn.ModuleList([ExpertLayer() for _ in range(L_E)]); s.ln_out = LN(W); s.out = nn.Linear(W, A)
    def prefix_kv(s, feats):
        return [l.cross.kv(feats) for l in s.layers]
    def velocity(s, x, tau, kv, mask):
        h = s.in_proj(x) + s.pos + s.time_mlp(sinus(tau * 100.0, TF, 1.0, 1000.0)).unsqueeze(1)
        for l, kvl in zip(s.layers, kv):
            a = l.ln1(h); h = h + l.self_attn(a, a, None)
            h = h + l.cross.forward_kv(l.ln2(h), kvl, mask)
            h = h + l.ffn(l.ln3(h))
        return s.out(s.ln_out(h))


class Isr(nn.Module):
    def __init__(s):
        super().__init__()
        s.enc, s.bb, s.ex = ForcePerceiver(), Backbone(), Expert()
        s.forecast = Mlp(K * W, HID_F, HF * 6)
    def decide(s, hist, obs, eps):
        tok = s.enc(*hist)
        feats, mask = s.bb(*obs, tok)
        kv = s.ex.prefix_kv(feats)
        x = eps
        for i in range(STEPS):
            tau = torch.full((x.shape[0],), 1.0 - i / STEPS)
            x = x - s.ex.velocity(x, tau, kv, mask) / STEPS
        cce = (feats * mask.unsqueeze(-1)).sum(1) / (mask.sum(1, keepdim=True) + 1e-6)
        return x, cce
    def loss(s, hist, obs, act, eps, tau, fut, fmask):
        tok = s.enc(*hist)
        feats, mask = s.bb(*obs, tok)
        t3 = tau[:, None, None]
        v = s.ex.velocity(t3 * eps + (1 - t3) * act, tau, s.ex.prefix_kv(feats), mask)
        flow = ((v - (eps - act)) ** 2).mean()
        pred = s.forecast(tok.flatten(1)).view(-1, HF, 6)
        fc = (((pred - fut) ** 2).sum(-1) * fmask).sum() / (6 * fmask.sum() + 1e-6)
        return flow + LAMBDA_F * fc


def inputs(b):
    hist = (torch.randn(b, T, 6), -torch.arange(T - 1, -1, -1).float().expand(b, T) * 0.04, torch.ones(b, T))
    obs = (torch.rand(b, NP, PD), torch.ones(b, NP), torch.randint(0, VOCAB, (b, NW)), torch.ones(b, NW), torch.randn(b, SD))
    return hist, obs


def stats(ts):
    ts = sorted(ts); return ts[len(ts) // 2] * 1e3, ts[min(len(ts) - 1, int(len(ts) * 0.99))] * 1e3


if __name__ == "__main__":
    torch.manual_seed(0)
    m = Isr()
    print("params", sum(p.numel() for p in m.parameters()))
    t1 = int(sys.argv[1]) if len(sys.argv) > 1 else 1
    t2 = int(sys.argv[2]) if len(sys.argv) > 2 else 2
    n_dec = int(sys.argv[3]) if len(sys.argv) > 3 else 200
    torch.set_num_threads(t1)
    hist, obs = inputs(1)
    eps = torch.randn(1, H, A)
    if n_dec > 0:
        with torch.no_grad():
            ts = []
            for i in range(n_dec + 20):
                t0 = time.perf_counter(); a, c = m.decide(hist, obs, eps); a.numpy(); c.numpy()
                if i >= 20: ts.append(time.perf_counter() - t0)
        print("torch decision B=1 threads=%d: median=%.2fms p99=%.2fms" % ((t1,) + stats(ts)))
    torch.set_num_threads(t2)
    hist, obs = inputs(32)
    act, eps, tau = torch.randn(32, H, A), torch.randn(32, H, A), torch.rand(32)
    fut, fmask = torch.randn(32, HF, 6), torch.ones(32, HF)
    opt = torch.optim.AdamW(m.parameters(), lr=3e-4, weight_decay=0.01)
    ts = []
    for i in range(23):
        t0 = time.perf_counter()
        loss = m.loss(hist, obs, act, eps, tau, fut, fmask); opt.zero_grad(); loss.backward()
        torch.nn.utils.clip_grad_norm_(m.parameters(), 1.0); opt.step(); loss.item()
        if i >= 3: ts.append(time.perf_counter() - t0)
    print("torch train step B=32 threads=%d: median=%.1fms p99=%.1fms -> %.0f samples/s" % ((t2,) + stats(ts) + (32 / (stats(ts)[0] * 1e-3),)))
