"""Anchored-ensemble throughput vs a per-member Python loop and a bare batched-matmul loop.

Side by side in one process, interleaved repetitions (median reported), one torch thread, K = 5,
Hopper's second-order model shapes (in 28 = 2 x (11 state inputs + 3 actions), out 12),
minibatch 256 per member, fused Adam everywhere:

* ours: ``AnchoredEnsemble.fit`` / ``.predict`` (eq. 13 loss with the anchor term, per-member
  shuffles, eq. 14-15 predictive mean and variance);
* per-member loop: K separate ``nn.Sequential`` models, each with its own Adam, looped in Python
  (anchored loss too);
* bare: hand-written ``baddbmm`` loop on stacked weights, plain MSE, no anchors, indices drawn up
  front: the practical limit of the batched formulation.

Training: member-rows/s (rows x members per second). Prediction: states/s through all K members
(mean and variance), batch 4096. Also times ours under bf16 autocast.

Run: python benchmarks/ensemble_speed.py [--reps 3] [--steps 30]
Writes results/ensemble_speed.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from torch import nn

from mbpge.models import PRESETS, AnchoredEnsemble

IN, OUT, K, BATCH, PRED_BATCH = 28, 12, 5, 256, 4096


def per_member_models(hidden, g):
    models = []
    for _ in range(K):
        dims, layers = (IN, *hidden, OUT), []
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            layers += [nn.Linear(a, b), nn.ReLU()]
        models.append(nn.Sequential(*layers[:-1]))
    anchors = [[p.detach().clone() for p in m.parameters()] for m in models]
    opts = [torch.optim.Adam(m.parameters(), lr=1e-3, fused=True) for m in models]
    return models, anchors, opts


def train_loop(models, anchors, opts, X, Y, steps, g):
    N = X.shape[0]
    for _ in range(steps):
        for m, anc, opt in zip(models, anchors, opts, strict=True):
            idx = torch.randint(0, N, (BATCH,), generator=g)
            loss = (m(X[idx]) - Y[idx]).pow(2).sum(-1).mean()
            loss = (
                loss
                + 1e-5
                * sum(((p - a) ** 2).sum() for p, a in zip(m.parameters(), anc, strict=True))
                / N
            )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()


def predict_loop(models, x):
    with torch.no_grad():
        f = torch.stack([m(x) for m in models])
        return f.mean(0), 1e-5 + f.var(0, unbiased=False)


def bare_params(hidden, g):
    dims = (IN, *hidden, OUT)
    ws = [
        torch.randn(K, a, b, generator=g).mul_((2 / (a + b)) ** 0.5).requires_grad_()
        for a, b in zip(dims[:-1], dims[1:], strict=True)
    ]
    bs = [torch.zeros(K, 1, b, requires_grad=True) for b in dims[1:]]
    return ws, bs, torch.optim.Adam(ws + bs, lr=1e-3, fused=True)


def bare_forward(ws, bs, h):
    for i, (w, b) in enumerate(zip(ws, bs, strict=True)):
        h = torch.baddbmm(b, h, w) if h.dim() == 3 else torch.matmul(h, w) + b
        if i < len(ws) - 1:
            h = torch.relu(h)
    return h


def train_bare(ws, bs, opt, X, Y, steps, g):
    idx_all = torch.randint(0, X.shape[0], (steps, K, BATCH), generator=g)
    for s in range(steps):
        idx = idx_all[s]
        loss = (bare_forward(ws, bs, X[idx]) - Y[idx]).pow(2).sum(-1).mean(-1).sum()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()


def predict_bare(ws, bs, x):
    with torch.no_grad():
        f = bare_forward(ws, bs, x)
        return f.mean(0), 1e-5 + f.var(0, unbiased=False)


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def bench(preset: str, steps: int, reps: int, g) -> dict[str, tuple[float, float]]:
    hidden = PRESETS[preset]
    N = steps * BATCH
    X, Y = torch.randn(N, IN, generator=g), torch.randn(N, OUT, generator=g)
    xp = torch.randn(PRED_BATCH, IN, generator=g)
    ours = AnchoredEnsemble(IN, OUT, hidden, K, generator=g)
    ours16 = AnchoredEnsemble(IN, OUT, hidden, K, generator=g, bf16=True)
    opt, opt16 = ours.make_optimizer(1e-3), ours16.make_optimizer(1e-3)
    loop = per_member_models(hidden, g)
    ws, bs, bopt = bare_params(hidden, g)
    runners = {
        "ours": (
            lambda: ours.fit(X, Y, epochs=1, batch_size=BATCH, generator=g, optimizer=opt),
            lambda: ours.predict(xp),
        ),
        "ours bf16": (
            lambda: ours16.fit(X, Y, epochs=1, batch_size=BATCH, generator=g, optimizer=opt16),
            lambda: ours16.predict(xp),
        ),
        "per-member loop": (
            lambda: train_loop(*loop, X, Y, steps, g),
            lambda: predict_loop(loop[0], xp),
        ),
        "bare batched": (
            lambda: train_bare(ws, bs, bopt, X, Y, steps, g),
            lambda: predict_bare(ws, bs, xp),
        ),
    }
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in runners}
    for tr, pr in runners.values():  # warm-up
        tr(), pr()
    for _ in range(reps):
        for name, (tr, pr) in runners.items():
            times[name].append((timed(tr), timed(pr)))
    out = {}
    for name, ts in times.items():
        t_train = statistics.median(t for t, _ in ts)
        t_pred = statistics.median(p for _, p in ts)
        out[name] = (steps * BATCH * K / t_train, PRED_BATCH / t_pred)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--steps", type=int, default=30, help="minibatch steps per timed training run")
    p.add_argument("--out", type=Path, default=Path("results/ensemble_speed.md"))
    args = p.parse_args()
    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    lines = [
        "# Anchored ensemble speed (K = 5, in 28, out 12, batch 256/member, 1 thread)",
        "",
        f"Command: `python benchmarks/ensemble_speed.py --reps {args.reps} --steps {args.steps}`",
        "",
        "| preset | implementation | train member-rows/s | predict states/s (4096) "
        "| train vs bare | train vs loop | predict vs bare | predict vs loop |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for preset in ("fast", "paper"):
        res = bench(
            preset, args.steps if preset == "fast" else max(args.steps // 3, 5), args.reps, g
        )
        bare, loop = res["bare batched"], res["per-member loop"]
        for name, (tr, pr) in res.items():
            lines.append(
                f"| {preset} {PRESETS[preset]} | {name} | {tr:,.0f} | {pr:,.0f} | "
                f"{tr / bare[0]:.2f}x | {tr / loop[0]:.2f}x | {pr / bare[1]:.2f}x | "
                f"{pr / loop[1]:.2f}x |"
            )
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


if __name__ == "__main__":
    main()
