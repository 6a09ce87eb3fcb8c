"""The PyTorch baseline (../shared/bench/pytorch_step.py) as a step server, so that
`sinmdm bench step --baseline-cmd ...` can alternate one of its steps with one of ours and
compare each step with its neighbour: both programs then see the same machine at the same
moment (on a shared 2-core VM either program's step time moves by a third within minutes).

The network and forward pass are the baseline's own (make_params and forward, loaded from the
file); the optimizer, the batch and the two step functions below are copies of those in its
main() (which cannot be imported), timed the same way, one perf_counter span per step.

Protocol (one line each way): after setting up, print `ready <description>`. Then, for each
request `train N` or `sample N` on stdin, run that many steps, each timed (none untimed), and
print `<request> <median ms>`, e.g. `train 1 812.5`; at end of input, exit. Anything else gets
`error: <what was expected>`.

Usage: python bench/pytorch_pair.py [--baseline PATH] --batch B --frames F --channels C
       --width W --threads T
"""
import argparse
import importlib.util
import os
import statistics
import sys
import time

here = os.path.dirname(os.path.abspath(__file__))
p = argparse.ArgumentParser()
p.add_argument("--baseline", default=os.path.join(here, "..", "..", "shared", "bench", "pytorch_step.py"))
p.add_argument("--batch", type=int, default=64)
p.add_argument("--frames", type=int, default=128)
p.add_argument("--channels", type=int, default=174)
p.add_argument("--width", type=int, default=256)
p.add_argument("--threads", type=int, default=2)
a = p.parse_args()
if not os.path.isfile(a.baseline):
    sys.exit(f"pytorch_pair: no baseline at {a.baseline} (../shared is absent?)")
spec = importlib.util.spec_from_file_location("pytorch_step", a.baseline)
base = importlib.util.module_from_spec(spec)
spec.loader.exec_module(base)
torch = base.torch

torch.set_num_threads(a.threads)
gen = torch.Generator().manual_seed(0)
P = base.make_params(a.channels, a.width, gen)
opt = torch.optim.AdamW(P.values(), lr=1e-4, weight_decay=0.0)
x0 = torch.randn(a.batch, a.channels, a.frames, generator=gen)


def train_step():
    t = torch.randint(0, 1000, (a.batch,), generator=gen)
    xt = x0 + torch.randn_like(x0)
    loss = ((base.forward(P, xt, t, a.width) - x0) ** 2).mean()
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()


def sample_step():
    with torch.no_grad():
        base.forward(P, x0[:1], torch.tensor([500]), a.width)


steps = {"train": train_step, "sample": sample_step}
print(f"ready torch {torch.__version__}, {a.threads} threads", flush=True)
for line in sys.stdin:
    words = line.split()
    if len(words) != 2 or words[0] not in steps or not words[1].isdigit() or int(words[1]) < 1:
        print(f"error: expected 'train N' or 'sample N' (N >= 1), got {line.strip()!r}", flush=True)
        continue
    fn, n = steps[words[0]], int(words[1])
    ts = []
    for _ in range(n):
        s = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - s) * 1e3)
    print(f"{words[0]} {n} {statistics.median(ts):.4f}", flush=True)
