"""Throughput of `Problem.evaluate` from Python against the CLI's `bench` on the same
population size, motion, marker set, fitness and backend, measured in one run (alternating
rounds, so both see the same machine state).

    python examples/bench.py [--bin ../target/release/mocap-retarget] [--backend cpu] [--pop 300]

Prints the median seconds per population evaluation of each and the ratio (the binding's
cost). The genomes are uniform in [-2, 2] like the CLI's (another generator: the cost of an
evaluation does not depend on the values).
"""

import argparse
import json
import pathlib
import platform
import subprocess
import time

import numpy as np

import mocap_retarget as mr

ROOT = pathlib.Path(__file__).resolve().parents[2]
WALK = ROOT / "data" / "HDM_mm_01-02_03_120.c3d"


def cpu_name():
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=str(ROOT / "target" / "release" / "mocap-retarget"))
    ap.add_argument("--backend", default="cpu")
    ap.add_argument("--pop", type=int, default=300)
    ap.add_argument("--markers", default="full28")
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()

    p = mr.Problem(mr.load(WALK), markers=a.markers, fitness="ejdm", backend=a.backend)
    genomes = np.random.default_rng(1).uniform(-2.0, 2.0, (a.pop, p.n_genes))
    p.evaluate(genomes)  # warm-up, as bench does
    py, cli = [], []
    for _ in range(a.rounds):
        out = subprocess.run([a.bin, "bench", "--backends", a.backend, "--pop", str(a.pop), "--motion", str(WALK),
                              "--markers", a.markers, "--reps", str(a.reps), "--json"],
                             capture_output=True, text=True, check=True).stdout
        row = json.loads(out)["robots"][0]["results"][0]
        cli.append(row["median_s"])
        times = []
        for _ in range(a.reps):
            t = time.perf_counter()
            p.evaluate(genomes)
            times.append(time.perf_counter() - t)
        py.append(float(np.median(times)))
    # Paired in one process: the library's evaluator timed in Rust (no Python between calls,
    # as `bench` times it) and Problem.evaluate, alternating call by call, so machine load
    # (a shared VM) hits both alike.
    native, paired = [], []
    for _ in range(a.rounds * a.reps):
        native += p._time_native(genomes, 1)
        t = time.perf_counter()
        p.evaluate(genomes)
        paired.append(time.perf_counter() - t)
    c, q = float(np.median(cli)), float(np.median(py))
    frames = p.frames
    print(f"CPU: {cpu_name()}; backend {p.backend} (CLI: {row['adapter']})")
    print(f"P {a.pop} × {frames} frames, {a.markers} EJDM, UR5; median of {a.reps} reps, median over {a.rounds} rounds")
    print(f"  CLI bench          {c * 1e3:8.2f} ms / evaluation  ({a.pop * frames / c / 1e6:.2f} M individual-frames/s)"
          f"   rounds: {', '.join(f'{x * 1e3:.2f}' for x in cli)}")
    print(f"  Problem.evaluate   {q * 1e3:8.2f} ms / evaluation  ({a.pop * frames / q / 1e6:.2f} M individual-frames/s)"
          f"   rounds: {', '.join(f'{x * 1e3:.2f}' for x in py)}")
    n_, p_ = float(np.median(native)), float(np.median(paired))
    print(f"  paired, one process: Rust-timed {n_ * 1e3:.2f} ms, Problem.evaluate {p_ * 1e3:.2f} ms, "
          f"ratio {p_ / n_:.4f} (binding cost {100 * (p_ / n_ - 1):+.2f} %; median of per-call ratios "
          f"{float(np.median(np.array(paired) / np.array(native))):.4f}, {len(native)} pairs)")
    ratios = sorted(y / x for x, y in zip(cli, py))
    print(f"  Python / CLI time  {q / c:.4f}  (binding cost {100 * (q / c - 1):+.2f} %); per round: "
          f"{', '.join(f'{r:.4f}' for r in ratios)}; fastest rounds: {min(py) / min(cli):.4f}")


if __name__ == "__main__":
    main()
