"""Stress the NGnet's on-line EM with the inputs that used to corrupt it, then with a
million random updates of mixed scale.

    python benchmarks/ngnet_stress.py [--updates 1000000] [--out ngnet_stress.json]

Cases (issue 11): inputs at scale 1e6; samples whose square overflows (1e155); finite but
huge samples (1e150, whose products overflow inside the statistics); the same sample
repeated 10,000 times under forgetting with the training critic's settings; then
``--updates`` random samples whose scale is drawn log-uniformly from 1e-6 to 1e6 (and one
in a thousand from 1e100 to 1e160). After every refused or failed update the state must
equal, bitwise, the state before it (checked for the first 200 errors of each case), and
no buffer may end non-finite. The last stdout line is the JSON (also written to ``--out``).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import torch

from cpgrl.algos.critics import CriticConfig
from cpgrl.ngnet import NGnet, NGnetConfig

D64 = torch.float64


def nonfinite_buffers(net: NGnet) -> int:
    return sum(int((~torch.isfinite(b.double())).sum()) for b in net.buffers())


class Counter:
    """Runs updates, counts errors by type, checks the state after each error."""

    def __init__(self, net: NGnet, check_first: int = 200):
        self.net, self.check_first = net, check_first
        self.updates = self.errors = self.changed_on_error = self.checked = 0
        self.kinds: dict[str, int] = {}

    def __call__(self, x, y) -> bool:
        self.updates += 1
        before = (
            {k: v.clone() for k, v in self.net.state_dict().items()}
            if self.checked < self.check_first
            else None
        )
        try:
            self.net.update(x, y)
            return True
        except Exception as err:  # every kind is counted and reported
            self.errors += 1
            name = type(err).__name__
            self.kinds[name] = self.kinds.get(name, 0) + 1
            if before is not None:
                self.checked += 1
                after = self.net.state_dict()
                if any(not torch.equal(before[k], after[k]) for k in before):
                    self.changed_on_error += 1
            return False

    def report(self) -> dict:
        return {"updates": self.updates, "errors": self.errors, "error_types": self.kinds,
                "errors_checked_bitwise": self.checked,
                "state_changed_by_a_failed_update": self.changed_on_error,
                "nonfinite_buffer_entries": nonfinite_buffers(self.net),
                "units": self.net.n_units}  # fmt: skip


def case_scale_1e6(g) -> dict:
    net = NGnet(3, 1, NGnetConfig(init_width=0.3))
    run = Counter(net)
    for _ in range(3000):
        x = (torch.rand(3, generator=g, dtype=D64) * 2 - 1) * 1e6
        run(x, torch.sin(x[:1] / 3e5))
    xt = (torch.rand(500, 3, generator=g, dtype=D64) * 2 - 1) * 1e6
    yt = torch.sin(xt[:, :1] / 3e5)
    with torch.no_grad():
        nmse = float(((net(xt) - yt) ** 2).mean() / yt.var())
    return {**run.report(), "nmse": round(nmse, 4)}


def case_huge(g, scale: float) -> dict:
    net = NGnet(3, 1, NGnetConfig(init_width=0.3))
    run = Counter(net)
    for _ in range(300):
        x = torch.rand(3, generator=g, dtype=D64) * 2 - 1
        run(x, torch.sin(3 * x[:1]))
    for _ in range(100):
        x = (torch.rand(3, generator=g, dtype=D64) * 2 - 1) * scale
        run(x, torch.ones(1, dtype=D64))
    return run.report()


def case_repeated(g) -> dict:
    net = NGnet(19, 1, CriticConfig().ngnet)
    xs = torch.randn(300, 19, generator=g, dtype=D64) * 0.5
    run = Counter(net)
    for x in xs:
        run(x, torch.sin(x[:1]))
    x0, y0 = xs[7], torch.tensor([0.7], dtype=D64)
    worst = 0.0
    for k in range(10_000):
        run(x0, y0)
        if k >= 1000:
            with torch.no_grad():
                worst = max(worst, abs(float(net(x0[None])[0, 0]) - 0.7) / 0.7)
    with torch.no_grad():
        final = float(net(x0[None])[0, 0])
    cond = float(torch.linalg.cond(net.c[net.alive]).max())
    return {**run.report(), "target": 0.7, "final_prediction": final,
            "worst_relative_drift_after_1000": worst, "max_cond_C": cond}  # fmt: skip


def case_mixed(g, n: int) -> dict:
    net = NGnet(5, 1, NGnetConfig(init_width=0.3, lam=0.999, max_units=50))
    run = Counter(net)
    t0 = time.perf_counter()
    for k in range(n):
        if k % 1000 == 999:
            scale = 10 ** (100 + 60 * float(torch.rand(1, generator=g)))
        else:
            scale = 10 ** (12 * float(torch.rand(1, generator=g)) - 6)
        x = torch.randn(5, generator=g, dtype=D64) * scale
        y = torch.tanh(x[:1] / scale) * math.log10(scale)
        run(x, y)
    return {**run.report(), "wall_s": round(time.perf_counter() - t0, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=1_000_000)
    ap.add_argument("--out", default="ngnet_stress.json")
    args = ap.parse_args()
    g = torch.Generator().manual_seed(0)
    result = {
        "scale_1e6": case_scale_1e6(g),
        "square_overflows_1e155": case_huge(g, 1e155),
        "finite_but_huge_1e150": case_huge(g, 1e150),
        "repeated_sample_10000": case_repeated(g),
        "mixed_scale": case_mixed(g, args.updates),
    }
    cases = result.values()
    result["total"] = {
        "updates": sum(c["updates"] for c in cases),
        "errors_raised": sum(c["errors"] for c in cases),
        "nonfinite_buffer_entries_after": sum(c["nonfinite_buffer_entries"] for c in cases),
        "state_changed_by_a_failed_update": sum(c["state_changed_by_a_failed_update"] for c in cases),
        "worst_relative_drift_repeated_sample": result["repeated_sample_10000"][
            "worst_relative_drift_after_1000"],
    }  # fmt: skip
    text = json.dumps(result)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w") as f:
        f.write(json.dumps(result, indent=2))
    print(text)


if __name__ == "__main__":
    main()
