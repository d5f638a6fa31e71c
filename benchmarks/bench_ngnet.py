"""Benchmark the NGnet's on-line EM: the 2-D test function of Sato & Ishii (2000) and
the cost of one update.

    python benchmarks/bench_ngnet.py [--samples 50000]

Learns y = max(exp(-10 x1^2), exp(-50 x2^2), 1.25 exp(-5 (x1^2 + x2^2))) on [-1, 1]^2
from samples with Gaussian noise of sd 0.1, one pass, and reports the normalized MSE on a
41x41 noiseless grid at 5k, 10k, 20k, 50k samples. Then times updates at input dims 2
19 (the default critic) and 41 with 100 live units, per solver, early and late in a stream (the cost must not
grow with the samples seen). The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import torch

from cpgrl.ngnet import NGnet, NGnetConfig, online_em


def target(x):
    return torch.maximum(
        torch.maximum(torch.exp(-10 * x[:, 0] ** 2), torch.exp(-50 * x[:, 1] ** 2)),
        1.25 * torch.exp(-5 * (x[:, 0] ** 2 + x[:, 1] ** 2)),
    )[:, None]


def regression(samples: int, seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    grid1 = torch.linspace(-1, 1, 41, dtype=torch.float64)
    grid = torch.stack(torch.meshgrid(grid1, grid1, indexing="ij"), -1).reshape(-1, 2)
    y_true = target(grid)
    net = NGnet(2, 1, NGnetConfig(init_width=0.1))
    curve = {}
    checkpoints = {5000, 10000, 20000, 50000, samples}
    t0 = time.perf_counter()
    for i in range(1, samples + 1):
        x = torch.rand(1, 2, generator=g, dtype=torch.float64) * 2 - 1
        y = target(x) + 0.1 * torch.randn(1, 1, generator=g, dtype=torch.float64)
        net.update(x[0], y[0])
        if i in checkpoints:
            with torch.no_grad():
                e = float(((net(grid) - y_true) ** 2).mean() / y_true.var())
            curve[i] = {"nmse": round(e, 5), "units": net.n_units}
    return {"curve": curve, "wall_s": round(time.perf_counter() - t0, 1), "units": net.n_units,
            "nmse": curve[samples]["nmse"]}  # fmt: skip


def switching(samples: int = 3000, seed: int = 1) -> dict:
    """A constant-lambda NGnet (lambda = 0.995) learns sin(pi x), then the target switches
    to -sin(pi x): the grid nMSE before, right at, and after the switch."""
    import math

    g = torch.Generator().manual_seed(seed)
    grid = torch.linspace(-1, 1, 101, dtype=torch.float64)[:, None]
    net = NGnet(1, 1, NGnetConfig(init_width=0.15, lam=0.995, produce_error=0.15))

    def nmse(fn):
        with torch.no_grad():
            y = fn(grid)
            return round(float(((net(grid) - y) ** 2).mean() / y.var()), 5)

    first = lambda x: torch.sin(math.pi * x)  # noqa: E731
    second = lambda x: -torch.sin(math.pi * x)  # noqa: E731
    net.update_many(x := torch.rand(samples, 1, generator=g, dtype=torch.float64) * 2 - 1, first(x))
    out = {"before": nmse(first), "at_switch": nmse(second)}
    x = torch.rand(samples, 1, generator=g, dtype=torch.float64) * 2 - 1
    for k in range(0, samples, samples // 3):
        net.update_many(x[k : k + samples // 3], second(x[k : k + samples // 3]))
        out[f"after_{k + samples // 3}"] = nmse(second)
    return out


def time_updates(dim: int, solver: str, units: int = 100, n: int = 200, warm: int = 2000) -> dict:
    g = torch.Generator().manual_seed(1)
    cfg = NGnetConfig(max_units=units, solver=solver, produce_error=float("inf"), lam=0.999)
    net = NGnet(dim, 1, cfg)
    xs = torch.randn(units, dim, generator=g, dtype=torch.float64)
    for i in range(units):  # 100 live units spread over the input
        online_em.add_unit(net, xs[i], xs[i, :1].sin(), 0.01)

    def rate(k):
        x = torch.randn(k, dim, generator=g, dtype=torch.float64)
        y = x[:, :1].sin()
        t0 = time.perf_counter()
        for j in range(k):
            net.update(x[j], y[j])
        return (time.perf_counter() - t0) / k * 1e6

    early = rate(n)
    rate(warm)
    late = rate(n)
    return {"us_early": round(early, 1), "us_late": round(late, 1), "units": net.n_units}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=50_000)
    args = ap.parse_args()
    out = {"platform": platform.platform(), "torch_threads": torch.get_num_threads()}
    reg = regression(args.samples)
    out.update(samples=args.samples, units=reg["units"], nmse=reg["nmse"], curve=reg["curve"],
               regression_wall_s=reg["wall_s"])  # fmt: skip
    out["switch_nmse"] = switching()
    for dim in (2, 19, 41):
        for solver in ("recursive", "direct"):
            r = time_updates(dim, solver)
            out[f"us_per_update_dim{dim}_{solver}"] = r["us_late"]
            out[f"us_per_update_dim{dim}_{solver}_early"] = r["us_early"]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
