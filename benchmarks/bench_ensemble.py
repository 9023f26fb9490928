"""Member loop vs vectorised ensemble (grouped convolutions, torch.func vmap): training and inference speed.

Side by side in one run, on the same random data, for the ``quick`` and ``paper`` architectures:

* training throughput — images per second over all members (Adam, batch ``batch_size`` per member, Gaussian
  NLL, each member on its own mini-batch);
* single-image latency — one image through all M members (what the online loop pays every control step);
* batch inference throughput (evaluation, the taut/slack report).

``--write`` records the ``## CNN ensemble`` section of ``docs/performance.md``.

    ./dev python -m benchmarks.bench_ensemble [--presets quick paper] [--train-steps 10] [--write]   # CPU, and CUDA if present
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import time
from collections.abc import Callable

import torch
from torch.func import functional_call, stack_module_state, vmap

from benchmarks._report import publish
from lvspc_core.config import resolve_config
from lvspc_core.contracts.specs import ImageSpec
from lvspc_core.perception.ensemble import (
    Architecture,
    Member,
    gaussian_nll,
    make_members,
    split_output,
    stack_members,
)

SECTION = "CNN ensemble"


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _timeit(fn: Callable[[], object], repeats: int, device: torch.device, warmup: int = 3) -> list[float]:
    for _ in range(warmup):
        fn()
    _sync(device)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return times


class VmapEnsemble:
    """torch.func: the members' parameters stacked, one functional member vmapped over them."""

    def __init__(self, members: list[Member]) -> None:
        self.params, self.buffers = stack_module_state(members)  # type: ignore[arg-type]
        self.base = copy.deepcopy(members[0]).to("meta")

    def _one(self, params: dict, buffers: dict, x: torch.Tensor) -> torch.Tensor:
        return functional_call(self.base, (params, buffers), (x,))

    def members_forward(self, x: torch.Tensor) -> torch.Tensor:
        return vmap(self._one)(self.params, self.buffers, x)

    def shared_forward(self, x: torch.Tensor) -> torch.Tensor:
        return vmap(self._one, in_dims=(0, 0, None))(self.params, self.buffers, x)


def bench_arch(
    arch: Architecture, spec: ImageSpec, device: torch.device, batch: int, train_steps: int, latency_reps: int
) -> dict[str, dict[str, float]]:
    m = arch.members
    members = [mem.to(device) for mem in make_members(arch, 0)]
    x = torch.rand(m, batch, *spec.shape, device=device)
    y = torch.randn(m, batch, arch.outputs, device=device)
    results: dict[str, dict[str, float]] = {"loop": {}, "grouped": {}, "vmap": {}}

    # ---- training
    loop_opt = torch.optim.Adam([p for mem in members for p in mem.parameters()], lr=1e-3)

    def loop_step() -> None:
        loop_opt.zero_grad(set_to_none=True)
        loss = sum(gaussian_nll(*split_output(mem(x[i]), arch.min_std), y[i]) for i, mem in enumerate(members))
        loss.backward()  # type: ignore[union-attr]
        loop_opt.step()

    grouped = stack_members(members)
    g_opt = torch.optim.Adam(grouped.parameters(), lr=1e-3)

    def grouped_step() -> None:
        g_opt.zero_grad(set_to_none=True)
        mean, var = split_output(grouped.forward_members(x), arch.min_std)
        # mean over batch and dims, summed over members: the same gradients as the loop
        (gaussian_nll(mean, var, y) * m).backward()
        g_opt.step()

    vm = VmapEnsemble(members)
    v_params = list(vm.params.values())
    for p in v_params:
        p.requires_grad_(True)
    v_opt = torch.optim.Adam(v_params, lr=1e-3)

    def vmap_step() -> None:
        v_opt.zero_grad(set_to_none=True)
        mean, var = split_output(vm.members_forward(x), arch.min_std)
        (gaussian_nll(mean, var, y) * m).backward()
        v_opt.step()

    for name, step in (("loop", loop_step), ("grouped", grouped_step), ("vmap", vmap_step)):
        times = _timeit(step, train_steps, device, warmup=2)
        results[name]["train_img_s"] = m * batch / statistics.median(times)

    # ---- inference: one image, and batches of 16 and 256, through all members
    one = torch.rand(1, *spec.shape, device=device)
    some = torch.rand(16, *spec.shape, device=device)
    many = torch.rand(256, *spec.shape, device=device)
    grouped_eval = stack_members(members).eval()
    with torch.inference_mode():
        forwards: dict[str, Callable[[torch.Tensor], object]] = {
            "loop": lambda im: torch.stack([mem(im) for mem in members]),
            "grouped": grouped_eval.forward_shared,
            "vmap": vm.shared_forward,
        }
        for name, fwd in forwards.items():
            lat = _timeit(lambda: fwd(one), latency_reps, device, warmup=10)
            results[name]["latency_ms"] = 1e3 * statistics.median(lat)
            thr = _timeit(lambda: fwd(some), max(5, latency_reps // 10), device, warmup=3)
            results[name]["infer16_img_s"] = 16 / statistics.median(thr)
            thr = _timeit(lambda: fwd(many), max(3, latency_reps // 20), device, warmup=2)
            results[name]["infer_img_s"] = 256 / statistics.median(thr)
    return results


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["quick", "paper"], choices=["smoke", "quick", "paper"])
    ap.add_argument("--height", type=int, default=64)
    ap.add_argument("--width", type=int, default=64)
    ap.add_argument("--train-steps", type=int, default=15, help="timed optimiser steps per variant")
    ap.add_argument("--paper-train-steps", type=int, default=4, help="timed steps for the (slow) paper architecture")
    ap.add_argument("--latency-reps", type=int, default=200, help="timed single-image calls per variant")
    ap.add_argument("--threads", type=int, nargs="+", default=[torch.get_num_threads()])
    ap.add_argument("--write", action="store_true", help="record the result in docs/performance.md")
    args = ap.parse_args(argv)
    load_before = os.getloadavg()[0]

    spec = ImageSpec(args.height, args.width)
    devices = [torch.device("cpu")] + ([torch.device("cuda")] if torch.cuda.is_available() else [])
    rows = []
    for preset in args.presets:
        cfg = resolve_config(preset).perception
        arch = Architecture.build(cfg, spec, outputs=3)
        n_params = sum(p.numel() for p in Member(arch).parameters())
        for device in devices:
            for threads in args.threads if device.type == "cpu" else [torch.get_num_threads()]:
                torch.set_num_threads(threads)
                steps = args.paper_train_steps if preset == "paper" else args.train_steps
                res = bench_arch(arch, spec, device, cfg.batch_size, steps, args.latency_reps)
                for variant, r in res.items():
                    row = (preset, arch.members, n_params, device.type, threads, variant, r)
                    rows.append(row)
                    print(
                        f"{preset:6s} M={arch.members:2d} {n_params / 1e6:5.2f}M params {device.type} "
                        f"threads={threads} {variant:8s} train {r['train_img_s']:8.0f} img/s  "
                        f"1 image {r['latency_ms']:6.2f} ms  batch-16 {r['infer16_img_s']:7.0f} img/s  "
                        f"batch-256 {r['infer_img_s']:7.0f} img/s",
                        flush=True,
                    )

    lines = [
        f"Images {spec.height}×{spec.width}×{spec.channels}, batch per member = preset's `batch_size`, Adam, "
        "Gaussian NLL, each member on its own mini-batch. *train* = images/s over all members; "
        "*1 image* = median latency of one image through all members; *batch 16/256* = inference "
        "images/s at that batch size (each image through all members).",
        "",
        "| preset | M | params/member | device | threads | variant | train img/s | 1 image (ms) | batch 16 img/s | batch 256 img/s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for preset, members, n_params, dev, threads, variant, r in rows:
        lines.append(
            f"| {preset} | {members} | {n_params / 1e6:.2f} M | {dev} | {threads} | {variant} | "
            f"{r['train_img_s']:.0f} | {r['latency_ms']:.2f} | {r['infer16_img_s']:.0f} | {r['infer_img_s']:.0f} |"
        )
    best: dict[tuple[str, str], tuple[str, str]] = {}
    for preset in args.presets:
        for dev in {r[3] for r in rows}:
            sel = [r for r in rows if r[0] == preset and r[3] == dev]
            if sel:
                tr = max(sel, key=lambda r: r[6]["train_img_s"])
                la = min(sel, key=lambda r: r[6]["latency_ms"])
                best[(preset, dev)] = (tr[5], la[5])
    lines += ["", "Fastest here: " + "; ".join(f"{p} on {d}: train with **{t}**, infer with **{i}**" for (p, d), (t, i) in best.items()) + "."]
    lines += [
        "",
        "What the code does with this: `train_ensemble` uses `perception.train_backend` (default `auto`: the "
        "member loop on CPU, grouped on CUDA — no GPU was available to measure that choice); "
        "`Ensemble.predict` sends batches of up to `GROUPED_MAX_BATCH` images through the grouped form (first "
        "convolution shared by all members: one input, no copy) and larger ones through the member loop.",
    ]
    publish(SECTION, lines, "performance.md", load_before, args.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
