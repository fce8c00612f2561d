"""What bounds MBPGE's iteration and PPO's update on this CPU, as numbers.

1. **The model refit is arithmetic.** One gradient step of the main ensemble (Hopper's shapes:
   K = 5 members, minibatches of 256, 28 inputs, 4 x 200 ReLU, 12 outputs) is counted in
   floating-point operations from the layer shapes (forward; backward: every weight gradient and
   every input gradient but the first layer's). Measured side by side: the trainer's time per
   step (``AnchoredEnsemble.fit``: gather, forward, backward, anchor term, fused Adam), the
   same matmuls alone, and the CPU's plain one-thread sgemm rate (``mm`` of the same FLOPs).
   A refit's lower bound is its 100 steps' FLOPs at the sgemm rate: no reordering of the same
   work can beat it on this CPU.
2. **The PPO update is per-operator overhead.** One PPO iteration on Hopper (a policy trained
   for ``--ppo-steps``): collection and update, and one minibatch step taken apart: the whole
   ``PPOLearner._minibatch_step``, gradient clipping alone, the fused Adam step alone, and what
   is left (forward, loss, backward, statistics). Their matmul FLOPs at the sgemm rate give the
   arithmetic floor of a minibatch.

One torch thread. Random inputs for part 1 (the time of a dense step does not depend on the
values). Medians of ``--reps`` repetitions, parts interleaved.

Run: python benchmarks/speed_bounds.py [--reps 5] [--ppo-steps 20000]
Writes results/speed/speed_bounds/speed_bounds_<cpu>.md (``--out`` to choose) and prints it.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from pathlib import Path

import torch

import mbpge
from benchlib import measured_on, write_report
from mbpge.collect import collect_real
from mbpge.hardware import cpu_name
from mbpge.models import AnchoredEnsemble

warnings.filterwarnings("ignore")

K, B, N_TRAIN = 5, 256, 18_000
DIMS = (28, 200, 200, 200, 200, 12)  # Hopper's main ensemble: 2 x (11 states + 3 actions) in
REFIT_STEPS = 100  # model.max_steps, the default cap of a warm refit


def timed(fn, reps: int, inner: int = 1) -> float:
    """Median seconds of one call of ``fn`` over ``reps`` repetitions of ``inner`` calls."""
    fn()  # warm-up
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        out.append((time.perf_counter() - t) / inner)
    return statistics.median(out)


def step_flops(dims: tuple[int, ...], rows: int, members: int = 1) -> float:
    """FLOPs of one forward + backward of an MLP: forward 2 rows a b per layer; backward the
    weight gradient of every layer and the input gradient of all but the first."""
    layers = list(zip(dims[:-1], dims[1:], strict=True))
    fwd = sum(2 * rows * a * b for a, b in layers)
    return members * (3 * fwd - 2 * rows * layers[0][0] * layers[0][1])


def model_part(reps: int) -> dict[str, float]:
    g = torch.Generator().manual_seed(0)
    ens = AnchoredEnsemble(DIMS[0], DIMS[-1], DIMS[1:-1], K, generator=g)
    X, Y = torch.randn(N_TRAIN, DIMS[0], generator=g), torch.randn(N_TRAIN, DIMS[-1], generator=g)
    opt = ens.make_optimizer(1e-3)

    def refit() -> None:
        ens.fit(X, Y, epochs=100, batch_size=B, generator=g, optimizer=opt, max_steps=REFIT_STEPS)

    # the same matmuls alone: forward baddbmm, backward input and weight gradients (bmm)
    ws = [torch.randn(K, a, b) for a, b in zip(DIMS[:-1], DIMS[1:], strict=True)]
    hs = [torch.randn(K, B, a) for a in DIMS[:-1]]
    gs = [torch.randn(K, B, b) for b in DIMS[1:]]
    bs = [torch.randn(K, 1, b) for b in DIMS[1:]]

    def matmuls() -> None:
        for i, (w, h, gr, b) in enumerate(zip(ws, hs, gs, bs, strict=True)):
            torch.baddbmm(b, h, w)
            torch.bmm(h.transpose(1, 2), gr)
            if i > 0:
                torch.bmm(gr, w.transpose(1, 2))

    a, w = torch.randn(K * B, 200), torch.randn(200, 200)
    sgemm = 2 * K * B * 200 * 200 / timed(lambda: torch.mm(a, w), reps, 50)
    flops = step_flops(DIMS, B, K)
    step = timed(refit, reps) / REFIT_STEPS
    mm = timed(matmuls, reps, 10)
    return {"flops": flops, "step": step, "matmuls": mm, "sgemm": sgemm}


def ppo_part(reps: int, ppo_steps: int) -> dict[str, float]:
    agent = mbpge.PPO("Hopper", seed=0).learn(ppo_steps)
    learner, cfg = agent.learner, agent.config

    def collect():
        return collect_real(agent.env, agent.policy, agent.np_rng, min_steps=cfg.t_min)

    flat = learner.flatten(collect())[:5]  # no value weights
    n = flat[0].shape[0]
    minibatches = cfg.n_epochs * -(-n // cfg.minibatch_size)
    mb = [x[: cfg.minibatch_size] for x in flat]
    stats: dict[str, list] = {"pg": [], "vf": [], "kl": [], "clip": []}

    def minibatch() -> None:
        learner._minibatch_step(*mb, stats=stats)
        for v in stats.values():
            v.clear()

    params = learner.params
    minibatch()  # leaves gradients in place for the parts below
    clip = timed(lambda: torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm), reps, 100)
    adam = timed(learner.optimizer.step, reps, 100)
    whole = timed(minibatch, reps, 100)
    update = timed(lambda: learner.update_flat(*flat), reps)
    compile_s, eager_fb, compiled_fb = compiled_loss(learner, mb, reps)
    collect_s = timed(collect, reps)
    obs, act = agent.task.obs_dim, agent.task.act_dim
    hidden = tuple(cfg.hidden)
    # both nets forward and backward; the value net's input gradient is not needed either
    nets = step_flops((obs, *hidden, act), cfg.minibatch_size) + step_flops(
        (obs, *hidden, 1), cfg.minibatch_size
    )
    a, w = torch.randn(cfg.minibatch_size, hidden[0]), torch.randn(hidden[0], hidden[1])
    sgemm = 2 * a.shape[0] * w.shape[0] * w.shape[1] / timed(lambda: torch.mm(a, w), reps, 200)
    return {
        "collect": collect_s,
        "update": update,
        "samples": n,
        "minibatches": minibatches,
        "whole": whole,
        "clip": clip,
        "adam": adam,
        "nets_flops": nets,
        "sgemm_small": sgemm,
        "compile_s": compile_s,
        "eager_fb": eager_fb,
        "compiled_fb": compiled_fb,
    }


def compiled_loss(learner, mb, reps: int) -> tuple[float, float, float]:
    """``torch.compile`` of the minibatch loss (forward and backward; the optimizer step and
    clipping stay eager): compile seconds, then the loss + backward per minibatch, eager and
    compiled. (Compiling all of ``_minibatch_step`` recompiles at every call, since its
    statistics lists grow.)"""

    def loss_backward(fn) -> None:
        loss = fn(*mb)[0]
        learner.optimizer.zero_grad(set_to_none=True)
        loss.backward()

    t = time.perf_counter()
    compiled = torch.compile(learner.minibatch_loss)
    loss_backward(compiled)
    compile_s = time.perf_counter() - t
    eager = timed(lambda: loss_backward(learner.minibatch_loss), reps, 100)
    return compile_s, eager, timed(lambda: loss_backward(compiled), reps, 100)


def report(model: dict[str, float], ppo: dict[str, float], args, stamp: str) -> list[str]:
    refit = model["step"] * REFIT_STEPS
    floor = model["flops"] * REFIT_STEPS / model["sgemm"]
    ppo_iter = ppo["collect"] + ppo["update"]
    rest = ppo["whole"] - ppo["clip"] - ppo["adam"]
    floor_mb = ppo["nets_flops"] / ppo["sgemm_small"]
    ms = 1e3
    return [
        "# What bounds MBPGE's iteration and PPO's update (Hopper)",
        "",
        stamp,
        "",
        f"Command: `python benchmarks/speed_bounds.py --reps {args.reps} --ppo-steps "
        f"{args.ppo_steps}`. Medians of {args.reps} repetitions.",
        "",
        "## 1. The main ensemble's refit",
        "",
        f"K = {K}, minibatch {B} per member, layers {' x '.join(map(str, DIMS))}, "
        f"{REFIT_STEPS} gradient steps per refit (the default cap).",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| FLOPs of one gradient step (counted from the shapes) | {model['flops'] / 1e9:.3f} G |",
        f"| one step of the trainer | {model['step'] * ms:.2f} ms = "
        f"{model['flops'] / model['step'] / 1e9:.1f} GFLOP/s |",
        f"| its matmuls alone (baddbmm forward, bmm backward) | {model['matmuls'] * ms:.2f} ms "
        f"({model['matmuls'] / model['step']:.0%} of the step) |",
        f"| plain sgemm on this CPU, one thread ({K * B} x 200 x 200) | "
        f"{model['sgemm'] / 1e9:.1f} GFLOP/s |",
        f"| one refit's {REFIT_STEPS} steps | {refit:.2f} s = {refit / ppo_iter:.2f} PPO "
        "iterations |",
        f"| the same FLOPs at the sgemm rate (the floor) | {floor:.2f} s = "
        f"{floor / ppo_iter:.2f} PPO iterations |",
        "",
        "## 2. PPO",
        "",
        f"One iteration: collect {ppo['collect']:.3f} s (the simulator) + update "
        f"{ppo['update']:.3f} s = {ppo_iter:.3f} s; {ppo['samples']} samples, "
        f"{ppo['minibatches']} minibatches of 64.",
        "",
        "| one minibatch step | ms | share |",
        "|---|---|---|",
        f"| whole (`PPOLearner._minibatch_step`) | {ppo['whole'] * ms:.3f} | 100% |",
        f"| gradient clipping (`clip_grad_norm_`, 14 tensors) | {ppo['clip'] * ms:.3f} | "
        f"{ppo['clip'] / ppo['whole']:.0%} |",
        f"| fused Adam step | {ppo['adam'] * ms:.3f} | {ppo['adam'] / ppo['whole']:.0%} |",
        f"| the rest: forward, loss, backward, statistics | {rest * ms:.3f} | "
        f"{rest / ppo['whole']:.0%} |",
        f"| the nets' matmul FLOPs at the sgemm rate (the floor) | {floor_mb * ms:.3f} | "
        f"{floor_mb / ppo['whole']:.0%} |",
        "",
        f"`torch.compile` of the minibatch loss (forward and backward): {ppo['compile_s']:.0f} s "
        f"to compile, then loss + backward {ppo['eager_fb'] * ms:.3f} ms eager, "
        f"{ppo['compiled_fb'] * ms:.3f} ms compiled per minibatch"
        + (
            f"; it pays back after {ppo['compile_s'] / saved:,.0f} minibatches "
            f"({ppo['compile_s'] / saved / ppo['minibatches']:,.0f} updates)."
            if (saved := ppo["eager_fb"] - ppo["compiled_fb"]) > 0
            else "; no saving."
        ),
    ]


def cpu_tag() -> str:
    """A short file-name tag for this CPU's vendor: results from different CPUs are kept apart."""
    name = cpu_name()
    return "amd" if "AMD" in name else "intel" if "Intel" in name else "cpu"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--ppo-steps", type=int, default=20_000)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    stamp = measured_on("cpu")
    print(stamp)
    model = model_part(args.reps)
    ppo = ppo_part(args.reps, args.ppo_steps)
    out = args.out or Path(f"results/speed/speed_bounds/speed_bounds_{cpu_tag()}.md")
    write_report(report(model, ppo, args, stamp), out)


if __name__ == "__main__":
    main()
