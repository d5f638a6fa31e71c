"""The NGnet where inputs carry little signal: Sato & Ishii's 2-D test function embedded in
more input dimensions whose values carry none.

    python benchmarks/ngnet_dims.py [--samples 20000] [--dims 0 2 5 10 17] [--init-width 0.1]
        [--set KEY=VALUE ...]

For each number of extra dimensions d: x uniform on [-1, 1]^(2 + d), y = f(x1, x2) + noise
(sd 0.1), one pass of on-line EM (lambda = 1, the bench_ngnet.py settings), then the
normalized MSE on 2000 noiseless test points (x1, x2 uniform, the extra dimensions
uniform too), the live units, how many were produced and deleted, and each unit's width
(standard deviation) along the signal and the noise dimensions (medians over the
units), and the update time per sample (wall, this machine's load included).
``--production``: the NGnetConfig's production variant; ``--set``: other NGnetConfig
keys. The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from cpgrl.ngnet import NGnet, NGnetConfig

D64 = torch.float64


def target(x):
    return torch.maximum(
        torch.maximum(torch.exp(-10 * x[:, 0] ** 2), torch.exp(-50 * x[:, 1] ** 2)),
        1.25 * torch.exp(-5 * (x[:, 0] ** 2 + x[:, 1] ** 2)),
    )[:, None]


def run(extra: int, samples: int, init_width: float, production: str, seed: int = 0,
        **overrides) -> dict:  # fmt: skip
    g = torch.Generator().manual_seed(seed)
    n = 2 + extra
    x = torch.rand(samples, n, generator=g, dtype=D64) * 2 - 1
    y = target(x) + 0.1 * torch.randn(samples, 1, generator=g, dtype=D64)
    net = NGnet(n, 1, NGnetConfig(init_width=init_width, production=production, **overrides))
    t0 = time.perf_counter()
    stats = net.update_many(x, y)
    wall = time.perf_counter() - t0
    xt = torch.rand(2000, n, generator=g, dtype=D64) * 2 - 1
    with torch.no_grad():
        nmse = float(((net(xt) - target(xt)) ** 2).mean() / target(xt).var())
    live = net.alive
    sd = torch.sqrt(torch.diagonal(torch.linalg.inv(net.prec[live]), dim1=-2, dim2=-1))
    return {"extra_dims": extra, "nmse": round(nmse, 4), "units": net.n_units,
            "produced": stats["produced"], "deleted": stats["deleted"],
            "width_signal_median": round(float(sd[:, :2].median()), 4),
            "width_noise_median": round(float(sd[:, 2:].median()), 4) if extra else None,
            "wall_s": round(wall, 1), "us_per_sample": round(wall / samples * 1e6, 1)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--dims", type=int, nargs="+", default=[0, 2, 5, 10, 17])
    ap.add_argument("--init-width", type=float, default=0.1)
    ap.add_argument("--production", default=NGnetConfig.production)
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                    help="other NGnetConfig keys")  # fmt: skip
    args = ap.parse_args()
    overrides = {}
    for kv in args.set:
        key, sep, value = kv.partition("=")
        if not sep or key not in NGnetConfig.__dataclass_fields__:
            ap.error(f"--set {kv!r}: give KEY=VALUE with KEY an NGnetConfig field")
        if key in ("init_width", "production"):
            ap.error(f"--set {key}: use --{key.replace('_', '-')}")
        kind = type(getattr(NGnetConfig(), key))
        try:
            overrides[key] = {"true": True, "false": False}[value.lower()] if kind is bool else kind(value)
        except (KeyError, ValueError):
            ap.error(f"--set {kv!r}: {key} takes a {kind.__name__}")
        try:
            NGnetConfig(**overrides)
        except ValueError as e:
            ap.error(f"--set {kv!r}: {e}")
    rows = [run(d, args.samples, args.init_width, args.production, **overrides) for d in args.dims]
    for r in rows:
        print(r)
    print(json.dumps({"samples": args.samples, "init_width": args.init_width,
                      "production": args.production, "set": overrides, "rows": rows}))  # fmt: skip


if __name__ == "__main__":
    main()
