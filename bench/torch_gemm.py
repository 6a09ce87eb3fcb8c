"""One f32 matrix product [M, K] x [K, N] in PyTorch on the CPU: median ms and GFLOP/s.

The roofline partner of `sinmdm bench step`'s gemm_gflops_per_s: the same shape (a k=3
convolution of the step as a GEMM), the same thread count.
Usage: python bench/torch_gemm.py M K N [--threads 2] [--iters 10]   (prints one JSON line)
"""
import argparse
import json
import statistics
import time

import torch

p = argparse.ArgumentParser()
p.add_argument("m", type=int)
p.add_argument("k", type=int)
p.add_argument("n", type=int)
p.add_argument("--threads", type=int, default=2)
p.add_argument("--iters", type=int, default=10)
a = p.parse_args()
torch.set_num_threads(a.threads)
lhs = torch.rand(a.m, a.k)
rhs = torch.rand(a.k, a.n)
torch.matmul(lhs, rhs)  # warm-up
times = []
for _ in range(a.iters):
    s = time.perf_counter()
    torch.matmul(lhs, rhs)
    times.append((time.perf_counter() - s) * 1e3)
ms = statistics.median(times)
print(json.dumps({"gemm_ms": ms, "gemm_gflops_per_s": 2.0 * a.m * a.k * a.n / ms / 1e6}))
