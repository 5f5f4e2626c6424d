"""``tdcr-bench mdn``: MDN latency and throughput against matmul peak and the Cosserat solve.

Records (one dict each):

* ``case=model``: which network was timed (the sweep's selected model, a given file or
  URI, or a randomly initialised network of the configured architecture).
* ``case=matmul_peak``: this machine's measured fp32 matrix-multiply rate (square GEMM,
  numpy and torch, best of both) on the configured number of threads.
* ``case=mdn``, ``path`` in ``torch_autograd`` (plain forward, autograd on),
  ``torch_predict`` (``predict``: checked input, inference mode, mixture in metres) and
  ``numpy_fused`` (``FusedMDN``, lowest overhead for one configuration) and
  ``torch_fused`` (``FusedTorchMDN``, cache-sized chunks for batches), both checked
  against ``predict``: per ``batch``, microseconds per
  configuration, configurations per second, GFLOP/s of the network's matrix products and
  their share of the matmul peak.
* ``case=cosserat``: ``TendonRobot.solve_displacements`` per configuration (cold start).
* ``case=summary``: Cosserat time per configuration over the MDN's (one configuration
  against one, a batch against a batch), the best batched share of the peak, and whether
  the targets (<= 10 us single, >= 60 % of peak batched, >= 100x) are met.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig

from tdcr_mdn.models.fast import FusedMDN, FusedTorchMDN, max_relative_error
from tdcr_mdn.models.network import MixtureDensityNetwork
from tdcr_mdn.threads import torch_threads


def time_per_call(fn: Callable[[], Any], *, min_seconds: float, repeats: int) -> float:
    """Best over ``repeats`` of the mean time of ``fn`` (seconds), each run >= min_seconds."""
    fn()
    start = time.perf_counter()
    n = 0
    while time.perf_counter() - start < min_seconds / 4 or n < 1:
        fn()
        n += 1
    calls = max(1, int(n * 4 * min_seconds / max(time.perf_counter() - start, 1e-9) / 4))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best


def matmul_peak(size: int, *, min_seconds: float, repeats: int) -> dict[str, float]:
    """Measured fp32 GEMM rate (GFLOP/s) of numpy and torch for ``size x size`` matrices."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((size, size), dtype=np.float32)
    b = rng.standard_normal((size, size), dtype=np.float32)
    c = np.empty_like(a)
    flops = 2.0 * size**3
    t_np = time_per_call(lambda: np.dot(a, b, out=c), min_seconds=min_seconds, repeats=repeats)
    ta, tb, tc = torch.from_numpy(a), torch.from_numpy(b), torch.empty(size, size)
    t_torch = time_per_call(
        lambda: torch.mm(ta, tb, out=tc), min_seconds=min_seconds, repeats=repeats
    )
    return {"numpy_gflops": flops / t_np / 1e9, "torch_gflops": flops / t_torch / 1e9}


def load_benchmark_network(cfg: DictConfig) -> tuple[MixtureDensityNetwork, str]:
    """The network to time and a description of where it came from."""
    bench = cfg.bench
    if bench.get("model"):
        from tdcr_mdn.tracking.registry import load_network

        return load_network(str(bench.model)), f"given: {bench.model}"
    sweep = Path(cfg.paths.reports_dir) / "sweep.json"
    if sweep.is_file():
        report = json.loads(sweep.read_text(encoding="utf-8"))
        job = report.get("selection", {}).get("job")
        path = Path(report["jobs"][job]["model_dir"]) / "mdn.pt" if job else None
        if path is not None and path.is_file():
            return MixtureDensityNetwork.load(path), f"sweep-selected: {job}"
    arch = bench.architecture
    torch.manual_seed(int(bench.seed))
    lo, hi = (float(v) for v in cfg.robot.displacement_limits)
    n_tendons = len(cfg.robot.tendons)
    net = MixtureDensityNetwork(
        n_tendons=n_tendons,
        n_components=int(arch.n_components),
        width=int(arch.width),
        depth=int(arch.depth),
        activation=str(arch.activation),
        input_mean=[(lo + hi) / 2] * n_tendons,
        input_scale=[(hi - lo) / np.sqrt(12)] * n_tendons,
        output_mean=[0.0, 0.0, 0.1],
        output_scale=[0.02, 0.02, 0.05],
    )
    return net.eval(), "random-init (no trained model found)"


def run_benchmark(cfg: DictConfig) -> list[dict[str, Any]]:
    """Time the MDN paths, the GEMM peak and the Cosserat solve; return the records."""
    from threadpoolctl import threadpool_limits

    bench = cfg.bench
    threads = int(bench.threads)
    with torch_threads(threads, "bench.threads"), threadpool_limits(limits=threads):
        return _run(cfg, bench, threads)


def _run(cfg: DictConfig, bench: DictConfig, threads: int) -> list[dict[str, Any]]:
    min_s, reps = float(bench.min_seconds), int(bench.repeats)
    net, source = load_benchmark_network(cfg)
    fused = FusedMDN(net)
    fused_torch = FusedTorchMDN(net, chunk=int(bench.chunk))
    rng = np.random.default_rng(int(bench.seed))
    lo, hi = (float(v) for v in cfg.robot.displacement_limits)
    records: list[dict[str, Any]] = []
    d_check = rng.uniform(lo, hi, size=(256, net.n_tendons)).astype(np.float32)
    flops = net.flops_per_config()
    records.append(
        {
            "case": "model",
            "source": source,
            "n_components": net.n_components,
            "width": net.width,
            "depth": net.depth,
            "activation": net.activation,
            "parameters": net.n_parameters(),
            "flops_per_config": flops,
            "numpy_fused_max_rel_error": max_relative_error(net, fused, d_check),
            "torch_fused_max_rel_error": max_relative_error(net, fused_torch, d_check),
            "threads": threads,
        }
    )
    peak = matmul_peak(int(bench.gemm_size), min_seconds=min_s, repeats=reps)
    peak_gflops = max(peak.values())
    records.append(
        {
            "case": "matmul_peak",
            "size": int(bench.gemm_size),
            **peak,
            "gflops": peak_gflops,
            "threads": threads,
        }
    )

    best_single = best_batched = float("inf")
    best_pct = 0.0
    for batch in bench.batches:
        batch = int(batch)
        d = np.ascontiguousarray(rng.uniform(lo, hi, size=(batch, net.n_tendons)), dtype=np.float32)
        dt = torch.from_numpy(d)

        def autograd(dt: torch.Tensor = dt) -> Any:
            return net.mixture(dt)

        paths = {
            "torch_autograd": autograd,
            "torch_predict": lambda dt=dt: net.predict(dt),
            "numpy_fused": lambda d=d: fused(d),
            "torch_fused": lambda dt=dt: fused_torch(dt),
        }
        for name, fn in paths.items():
            seconds = time_per_call(fn, min_seconds=min_s, repeats=reps)
            per = seconds / batch
            gflops = flops / per / 1e9
            records.append(
                {
                    "case": "mdn",
                    "path": name,
                    "batch": batch,
                    "us_per_config": per * 1e6,
                    "configs_per_s": 1.0 / per,
                    "gflops": gflops,
                    "pct_of_peak": 100.0 * gflops / peak_gflops,
                }
            )
            if batch == 1:
                best_single = min(best_single, per)
            else:
                best_batched = min(best_batched, per)
                best_pct = max(best_pct, 100.0 * gflops / peak_gflops)

    from tdcr_mdn.robot import TendonRobot

    robot = TendonRobot.from_config(cfg.robot)
    cosserat_single = cosserat_batched = float("inf")
    for batch in bench.cosserat_batches:
        batch = int(batch)
        d = rng.uniform(lo, hi, size=(batch, net.n_tendons))
        start = time.perf_counter()
        sol = None
        for _ in range(int(bench.cosserat_repeats)):
            sol = robot.solve_displacements(d)
        per = (time.perf_counter() - start) / int(bench.cosserat_repeats) / batch
        if batch == 1:
            cosserat_single = per
        else:
            cosserat_batched = min(cosserat_batched, per)
        records.append(
            {
                "case": "cosserat",
                "batch": batch,
                "us_per_config": per * 1e6,
                "configs_per_s": 1.0 / per,
                "converged_fraction": float(sol.converged.double().mean()) if sol else 0.0,
            }
        )
    # like with like: one configuration against one, a batch against a batch
    single_ratio = cosserat_single / best_single
    batched_ratio = cosserat_batched / best_batched
    records.append(
        {
            "case": "summary",
            "mdn_single_us": best_single * 1e6,
            "mdn_batched_us": best_batched * 1e6,
            "cosserat_single_us": cosserat_single * 1e6,
            "cosserat_batched_us": cosserat_batched * 1e6,
            "single_speedup": single_ratio,
            "batched_speedup": batched_ratio,
            "batched_pct_of_peak": best_pct,
            "single_le_10us": bool(best_single <= 10e-6),
            "batched_ge_60pct_peak": bool(best_pct >= 60.0),
            "speedup_ge_100x": bool(min(single_ratio, batched_ratio) >= 100.0),
        }
    )
    return records
