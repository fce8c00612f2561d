"""Anchored-ensemble throughput vs a per-member Python loop and a bare batched-matmul loop.

Side by side in one process, interleaved repetitions (median reported), one torch thread
(``--threads`` for more), K = 5, Hopper's second-order model shapes (in 28 = 2 x (11 state
inputs + 3 actions), out 12), minibatch 256 per member, fused Adam everywhere:

* ours: ``AnchoredEnsemble.fit`` / ``.predict`` (eq. 13 loss with the anchor term, per-member
  shuffles, eq. 14-15 predictive mean and variance);
* per-member loop: K separate ``nn.Sequential`` models, each with its own Adam, looped in Python
  (anchored loss too);
* bare: hand-written ``baddbmm`` loop on stacked weights, plain MSE, no anchors, indices drawn up
  front: the practical limit of the batched formulation.

Training: member-rows/s (rows x members per second). Prediction: states/s through all K members
(mean and variance), batch 4096. Every implementation also runs under bf16 autocast (AMX), each
compared with the per-member loop and bare loop of its own precision and with the fp32 loop.

GFLOP/s is counted from the layer shapes (forward 2*sum(fan_in*fan_out) per row and member,
training ~3x that less the unneeded input gradient of the first layer) and set against the
throughput of one large GEMM (same thread count) measured in the same run: the ceiling of any
implementation at these shapes.

Run: python benchmarks/ensemble_speed.py [--reps 3] [--steps 30] [--threads 1] [--out PATH]
Writes results/speed/ensemble_speed/ensemble_speed.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import torch
from torch import nn

from benchlib import measured_on, write_report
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


def autocast(bf16: bool):
    return torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)


def train_loop(models, anchors, opts, X, Y, steps, g, bf16=False):
    N = X.shape[0]
    for _ in range(steps):
        for m, anc, opt in zip(models, anchors, opts, strict=True):
            idx = torch.randint(0, N, (BATCH,), generator=g)
            with autocast(bf16):
                pred = m(X[idx]).float()
            loss = (pred - Y[idx]).pow(2).sum(-1).mean()
            loss = (
                loss
                + 1e-5
                * sum(((p - a) ** 2).sum() for p, a in zip(m.parameters(), anc, strict=True))
                / N
            )
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()


def predict_loop(models, x, bf16=False):
    with torch.no_grad(), autocast(bf16):
        f = torch.stack([m(x).float() for m in models])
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


def train_bare(ws, bs, opt, X, Y, steps, g, bf16=False):
    idx_all = torch.randint(0, X.shape[0], (steps, K, BATCH), generator=g)
    for s in range(steps):
        idx = idx_all[s]
        with autocast(bf16):
            pred = bare_forward(ws, bs, X[idx]).float()
        loss = (pred - Y[idx]).pow(2).sum(-1).mean(-1).sum()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()


def predict_bare(ws, bs, x, bf16=False):
    with torch.no_grad(), autocast(bf16):
        f = bare_forward(ws, bs, x).float()
        return f.mean(0), 1e-5 + f.var(0, unbiased=False)


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def flops(hidden) -> tuple[float, float]:
    """(training FLOPs per member-row, prediction FLOPs per state through all K members)."""
    dims = (IN, *hidden, OUT)
    fwd = [2 * a * b for a, b in zip(dims[:-1], dims[1:], strict=True)]
    # forward + weight gradients + input gradients (not needed for the first layer)
    return 3 * sum(fwd) - fwd[0], K * sum(fwd)


GEMM_N = 1024
GEMM_FLOP = 2 * 4 * GEMM_N**3  # [4n, n] x [n, n]


def gemm_runner(bf16: bool):
    """One large GEMM at this precision: its GFLOP/s is the ceiling at these thread counts."""
    a, b = torch.randn(4 * GEMM_N, GEMM_N), torch.randn(GEMM_N, GEMM_N)
    if bf16:
        a, b = a.bfloat16(), b.bfloat16()
    return lambda: torch.mm(a, b)


def bench(preset: str, steps: int, reps: int, g) -> dict[str, tuple[float, float]]:
    hidden = PRESETS[preset]
    N = steps * BATCH
    X, Y = torch.randn(N, IN, generator=g), torch.randn(N, OUT, generator=g)
    xp = torch.randn(PRED_BATCH, IN, generator=g)
    runners = {}
    for bf16 in (False, True):
        tag = " bf16" if bf16 else ""
        ours = AnchoredEnsemble(IN, OUT, hidden, K, generator=g, bf16=bf16)
        opt = ours.make_optimizer(1e-3)
        loop = per_member_models(hidden, g)
        ws, bs, bopt = bare_params(hidden, g)
        runners["ours" + tag] = (
            lambda ours=ours, opt=opt: ours.fit(
                X, Y, epochs=1, batch_size=BATCH, generator=g, optimizer=opt
            ),
            lambda ours=ours: ours.predict(xp),
        )
        runners["per-member loop" + tag] = (
            lambda loop=loop, bf16=bf16: train_loop(*loop, X, Y, steps, g, bf16),
            lambda loop=loop, bf16=bf16: predict_loop(loop[0], xp, bf16),
        )
        runners["bare batched" + tag] = (
            lambda ws=ws, bs=bs, bopt=bopt, bf16=bf16: train_bare(
                ws, bs, bopt, X, Y, steps, g, bf16
            ),
            lambda ws=ws, bs=bs, bf16=bf16: predict_bare(ws, bs, xp, bf16),
        )
    gemms = {bf16: gemm_runner(bf16) for bf16 in (False, True)}
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in runners}
    gemm_times: dict[bool, list[float]] = {False: [], True: []}
    for tr, pr in runners.values():  # warm-up
        tr(), pr()
    for _ in range(reps):  # the ceiling is timed in the same interleaved loop, median as well
        for name, (tr, pr) in runners.items():
            times[name].append((timed(tr), timed(pr)))
        for bf16, mm in gemms.items():
            gemm_times[bf16].append(min(timed(mm) for _ in range(3)))
    out = {}
    for name, ts in times.items():
        t_train = statistics.median(t for t, _ in ts)
        t_pred = statistics.median(p for _, p in ts)
        out[name] = (steps * BATCH * K / t_train, PRED_BATCH / t_pred)
    for bf16, ts in gemm_times.items():
        out["ceiling bf16" if bf16 else "ceiling"] = (GEMM_FLOP / statistics.median(ts) / 1e9, 0.0)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--steps", type=int, default=30, help="minibatch steps per timed training run")
    p.add_argument(
        "--out", type=Path, default=Path("results/speed/ensemble_speed/ensemble_speed.md")
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads for every implementation")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    stamp = measured_on()  # before any work: the load average is that of other processes
    g = torch.Generator().manual_seed(0)
    lines = [
        f"# Anchored ensemble speed (K = 5, in 28, out 12, batch 256/member, "
        f"{args.threads} thread{'s' if args.threads > 1 else ''})",
        "",
        f"Command: `python benchmarks/ensemble_speed.py --reps {args.reps} --steps {args.steps}"
        f"{f' --threads {args.threads}' if args.threads != 1 else ''}`  ",
        stamp,
        "",
        "Ceiling: one large GEMM ([4096, 1024] x [1024, 1024]) at the same precision and "
        "thread count, timed in the same interleaved loop (median), GFLOP/s given per preset.",
        "",
        "Ratios: *vs bare* and *vs loop* compare with the bare batched loop and the per-member "
        "loop "
        "of the same precision; *vs fp32 loop* with the fp32 per-member loop. "
        "*% ceiling*: GFLOP/s over the GEMM ceiling of that precision.",
        "",
        "| preset | implementation | train member-rows/s | train GFLOP/s (% ceiling) "
        "| train vs bare | train vs loop | train vs fp32 loop "
        "| predict states/s (4096) | predict GFLOP/s | predict vs bare | predict vs loop "
        "| predict vs fp32 loop |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    ceilings: list[str] = []
    for preset in ("fast", "paper"):
        res = bench(
            preset, args.steps if preset == "fast" else max(args.steps // 3, 5), args.reps, g
        )
        f_train, f_pred = flops(PRESETS[preset])
        peak = {False: res.pop("ceiling")[0], True: res.pop("ceiling bf16")[0]}
        ceilings.append(f"{preset}: fp32 {peak[False]:.0f}, bf16 {peak[True]:.0f} GFLOP/s")
        loop32 = res["per-member loop"]
        for name, (tr, pr) in res.items():
            tag = " bf16" if name.endswith("bf16") else ""
            bare, loop = res["bare batched" + tag], res["per-member loop" + tag]
            gf_tr, gf_pr = tr * f_train / 1e9, pr * f_pred / 1e9
            ceil = peak[bool(tag)]
            lines.append(
                f"| {preset} {PRESETS[preset]} | {name} | {tr:,.0f} | {gf_tr:.0f} "
                f"({100 * gf_tr / ceil:.0f}%) | {tr / bare[0]:.2f}x | {tr / loop[0]:.2f}x "
                f"| {tr / loop32[0]:.2f}x | {pr:,.0f} | {gf_pr:.0f} | {pr / bare[1]:.2f}x "
                f"| {pr / loop[1]:.2f}x | {pr / loop32[1]:.2f}x |"
            )
            print(lines[-1], flush=True)
    lines += ["", "GEMM ceilings measured: " + "; ".join(ceilings) + "."]
    write_report(lines, args.out)


if __name__ == "__main__":
    main()
