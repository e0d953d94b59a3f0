#!/usr/bin/env python3
"""The learn bench's baseline: the same computations in Python PyTorch 2.13, same libtorch.

benches/learn.rs runs this after its own measurements and prints the ratios. It mirrors
shared/learn (net.rs, policy.rs, selector.rs, gcsl.rs) and benches/learn.rs exactly:

- the network: a trainable Fourier-feature layer sin(pi * (W x + b)) of width 40 * input
  (W ~ N(0, (0.5 / input)^2), b ~ U(-1, 1)), then Linear+ReLU 400, 600, 600, 300 and a linear
  output, orthogonal init with gain 1 and zero biases; input = state (2) + goal (2);
- a GCSL update: 100 hindsight-relabelled rows from 50 trajectories of 70 steps (trajectory k,
  state i = (0.01 i, 0.01 k), action i mod 9; t1 uniform in [0, 70), t2 uniform in (t1, 70]),
  cross-entropy on 9 logits, Adam (lr 5e-4, PyTorch's defaults otherwise, as tch's), gradient
  norm clipped to 5, the loss read back as a float;
- batch-1 greedy action: no_grad forward of one row, argmax;
- goal-selector scoring: 1000 candidate states against one goal, one output, copied out;
- denormals flushed to zero and one inter-op thread, as huge_learn::init_torch does.

Prints one JSON object: {"torch": version, "results": {threads: {name: {median_ns, mad_ns, n}}}}.
If torch cannot be imported it prints {"error": ...} and exits with status 3.

It finds the PyPI torch wheel that ./huge installed (its folder is $LIBTORCH/..) and the
Python packages and CUDA runtime libraries that `import torch` needs (benches/python/setup.sh
puts them in ~/.cache/huge/torch-py), and re-executes itself once with them on the paths.
"""

import argparse
import glob
import json
import math
import os
import statistics
import sys
import time
import warnings


def bootstrap():
    """Re-executes with PYTHONPATH and LD_LIBRARY_PATH set for the cached torch wheel."""
    if os.environ.get("HUGE_TORCH_BOOTSTRAPPED"):
        return
    cache = os.environ.get("HUGE_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "huge"
    )
    libtorch = os.environ.get("LIBTORCH") or os.path.join(cache, "torch-2.13.0-cpu", "torch")
    site = os.path.dirname(os.path.abspath(libtorch))
    deps = os.environ.get("HUGE_TORCH_PY") or os.path.join(cache, "torch-py")
    env = dict(os.environ)
    env["HUGE_TORCH_BOOTSTRAPPED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(
        [site, deps] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])
    )
    # The wheel's libtorch_python links the CUDA libraries even on a CPU-only machine.
    libs = sorted(glob.glob(os.path.join(site, "nvidia", "*", "lib")))
    libs += sorted(glob.glob(os.path.join(deps, "nvidia", "*", "lib")))
    if env.get("LD_LIBRARY_PATH"):
        libs.append(env["LD_LIBRARY_PATH"])
    env["LD_LIBRARY_PATH"] = os.pathsep.join(libs)
    os.execve(sys.executable, [sys.executable] + sys.argv, env)


def timed(fn, warmup_s, seconds):
    """Median and median absolute deviation of fn's wall time, in ns."""
    end = time.perf_counter() + warmup_s
    while time.perf_counter() < end:
        fn()
    samples = []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(samples) < 10:
        t0 = time.perf_counter_ns()
        fn()
        samples.append(time.perf_counter_ns() - t0)
    median = statistics.median(samples)
    mad = statistics.median(abs(s - median) for s in samples)
    return {"median_ns": median, "mad_ns": mad, "n": len(samples)}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", default="1", help="comma-separated intra-op thread counts")
    parser.add_argument("--warmup", type=float, default=1.0)
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    bootstrap()
    # The baseline needs no NumPy; torch warns at import when it is absent.
    warnings.filterwarnings("ignore", message="Failed to initialize NumPy")
    try:
        import torch
        from torch import nn
    except Exception as e:  # noqa: BLE001 - any import failure means "no baseline"
        print(json.dumps({"error": f"import torch failed: {type(e).__name__}: {e}"}))
        sys.exit(3)

    torch.set_num_interop_threads(1)
    torch.set_flush_denormal(True)
    torch.manual_seed(0)

    class Fourier(nn.Module):
        def __init__(self, inp):
            super().__init__()
            self.weight = nn.Parameter(torch.randn(40 * inp, inp) * (0.5 / inp))
            self.bias = nn.Parameter(torch.empty(40 * inp).uniform_(-1.0, 1.0))

        def forward(self, x):
            return torch.sin(torch.nn.functional.linear(x, self.weight, self.bias) * math.pi)

    def mlp(inp, out, hidden=(400, 600, 600, 300)):
        layers = [Fourier(inp)]
        width = 40 * inp
        for i, nxt in enumerate(list(hidden) + [out]):
            linear = nn.Linear(width, nxt)
            nn.init.orthogonal_(linear.weight, gain=1.0)
            nn.init.zeros_(linear.bias)
            layers.append(linear)
            if i < len(hidden):
                layers.append(nn.ReLU())
            width = nxt
        return nn.Sequential(*layers)

    # The replay buffer of benches/learn.rs: 50 trajectories of 70 steps, 2-D states.
    steps = 70
    i = torch.arange(steps + 1, dtype=torch.float32)
    k = torch.arange(50, dtype=torch.float32)
    states = torch.stack(
        [0.01 * i.expand(50, steps + 1), 0.01 * k[:, None].expand(50, steps + 1)], dim=-1
    )
    actions = (torch.arange(steps) % 9).expand(50, steps)

    policy = mlp(4, 9)
    optimizer = torch.optim.Adam(policy.parameters(), lr=5e-4)
    batch = 100

    def gcsl_update():
        traj = torch.randint(0, 50, (batch,))
        t1 = torch.randint(0, steps, (batch,))
        t2 = t1 + 1 + (torch.rand(batch) * (steps - t1)).long().clamp(max=steps - 1 - t1)
        x = torch.cat([states[traj, t1], states[traj, t2]], dim=1)
        a = actions[traj, t1]
        loss = torch.nn.functional.nll_loss(torch.log_softmax(policy(x), dim=-1), a)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 5.0)
        optimizer.step()
        return loss.item()

    actor = mlp(4, 9)

    def act():
        with torch.no_grad():
            x = torch.tensor([[0.4, -0.4, 0.25, 0.25]])
            return int(actor(x).argmax())

    selector = mlp(4, 1)
    candidates = torch.tensor(
        [math.sin(j * 0.37) * 0.5 for j in range(2000)], dtype=torch.float32
    ).view(1000, 2)
    goal = torch.tensor([0.25, 0.25])
    scores = torch.empty(1000)

    def score():
        with torch.no_grad():
            x = torch.cat([candidates, goal.expand(1000, 2)], dim=1)
            scores.copy_(selector(x).squeeze(-1))

    results = {}
    for threads in [int(t) for t in args.threads.split(",")]:
        torch.set_num_threads(threads)
        results[str(threads)] = {
            "gcsl_update_batch_100": timed(gcsl_update, args.warmup, args.seconds),
            "policy_act_batch_1": timed(act, args.warmup, args.seconds),
            "selector_score_1000_candidates": timed(score, args.warmup, args.seconds),
        }
    print(json.dumps({"torch": torch.__version__, "results": results}))


if __name__ == "__main__":
    main()
