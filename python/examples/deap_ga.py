"""The thesis' GA (SPEC §7) in DEAP, as the thesis ran it — `algorithms.eaSimple` with
tournament selection, two-point crossover and Gaussian mutation — but with every generation's
population evaluated in one batch by `Problem.evaluate` (SIMD CPU or GPU) instead of one
Python call per individual.

    python examples/deap_ga.py                       # full20, EJDM, P 300, G 50, 3 runs
    python examples/deap_ga.py --cli ../target/release/mocap-retarget   # and the CLI's GA

The CLI's `optimize --optimizer ga` is the same algorithm with its own generator (ChaCha8
instead of Python's Mersenne Twister), so the runs differ individually; the comparison is of
quality over runs (the thesis' table: final min averaged over runs, best over all runs).
"""

import argparse
import json
import pathlib
import random
import subprocess
import tempfile
import time

import numpy as np
from deap import algorithms, base, creator, tools

import mocap_retarget as mr

HERE = pathlib.Path(__file__).resolve().parent
WALK = HERE.parents[1] / "data" / "HDM_mm_01-02_03_120.c3d"


def ga_run(problem, seed, pop=300, gens=50, tournament=15, cxpb=0.5, mutpb=0.05, sigma=1.0):
    """One run of the thesis GA; returns (best fitness, final generation's min, logbook)."""
    random.seed(seed)
    L = problem.n_genes
    if not hasattr(creator, "FitnessMin"):
        creator.create("FitnessMin", base.Fitness, weights=(-1.0,))
        creator.create("Individual", list, fitness=creator.FitnessMin)
    tb = base.Toolbox()
    tb.register("gene", random.uniform, -2.0, 2.0)
    tb.register("individual", tools.initRepeat, creator.Individual, tb.gene, n=L)
    tb.register("population", tools.initRepeat, list, tb.individual)
    tb.register("mate", tools.cxTwoPoint)
    tb.register("mutate", tools.mutGaussian, mu=0.0, sigma=sigma, indpb=1.0 / L)
    tb.register("select", tools.selTournament, tournsize=tournament)

    # The batch evaluator: eaSimple evaluates through toolbox.map(toolbox.evaluate, invalid);
    # this map hands the whole list to the backend in one call.
    def batch_map(_evaluate, individuals):
        inds = list(individuals)
        if not inds:
            return []
        f = problem.evaluate(np.asarray(inds, dtype=np.float64))
        return [(float(v),) for v in f]

    tb.register("evaluate", lambda ind: None)  # never called one by one
    tb.register("map", batch_map)

    population = tb.population(n=pop)
    hof = tools.HallOfFame(1)
    stats = tools.Statistics(lambda ind: ind.fitness.values[0])
    for name, fn in (("min", np.min), ("avg", np.mean), ("max", np.max), ("std", np.std)):
        stats.register(name, fn)
    population, log = algorithms.eaSimple(population, tb, cxpb=cxpb, mutpb=mutpb, ngen=gens,
                                          stats=stats, halloffame=hof, verbose=False)
    return hof[0].fitness.values[0], log[-1]["min"], log, np.array(hof[0])


def cli_ga(exe, markers, fitness, backend, pop, gens, runs, seed):
    with tempfile.TemporaryDirectory() as d:
        out = pathlib.Path(d) / "ga"
        subprocess.run([exe, "optimize", str(WALK), "--markers", markers, "--fitness", fitness,
                        "--optimizer", "ga", "--pop", str(pop), "--gens", str(gens), "--runs", str(runs),
                        "--seed", str(seed), "--backend", backend, "--out", str(out), "--no-report",
                        "--quiet"], check=True, stdout=subprocess.DEVNULL)
        s = json.loads((out / "summary.json").read_text())
        b = json.loads((out / "best.json").read_text())
        return [r["fitness"] for r in b["runs"]], s["avg_min"], s["best"], s["wall_s"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--markers", default="full20")
    ap.add_argument("--fitness", default="ejdm")
    ap.add_argument("--backend", default="cpu")
    ap.add_argument("--pop", type=int, default=300)
    ap.add_argument("--gens", type=int, default=50)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cli", help="the mocap-retarget binary: also run its GA on the same problem")
    a = ap.parse_args()

    p = mr.Problem(mr.load(WALK), markers=a.markers, fitness=a.fitness, backend=a.backend)
    print(f"{p}\nDEAP eaSimple: P {a.pop}, G {a.gens}, {a.runs} runs (seeds {a.seed}…), tournament 15, "
          f"cxpb 0.5, mutpb 0.05, N(0, 1), indpb 1/L")
    t = time.perf_counter()
    bests, finals = [], []
    for r in range(a.runs):
        best, final, _, w = ga_run(p, a.seed + r, pop=a.pop, gens=a.gens)
        # The hall of fame's fitness is the backend's; the f64 reference agrees to f32 precision.
        print(f"  run {r}: best {best:.4f}  (f64 reference {p.report(w)['fitness_ref']:.4f})")
        bests.append(best)
        finals.append(final)
    wall = time.perf_counter() - t
    print(f"DEAP + Problem.evaluate: best per run {np.mean(bests):.4f} ± {np.std(bests):.4f} (mean ± sd), final min "
          f"averaged over runs {np.mean(finals):.4f}, best {min(bests):.4f}, {wall:.1f} s")
    if a.cli:
        runs, avg_min, best, wall = cli_ga(a.cli, a.markers, a.fitness, a.backend, a.pop, a.gens, a.runs, a.seed)
        print(f"CLI optimize --optimizer ga: best per run {np.mean(runs):.4f} ± {np.std(runs):.4f} (runs "
              f"{', '.join(f'{x:.4f}' for x in runs)}); final min averaged over runs {avg_min:.4f}, best {best:.4f}, "
              f"{wall:.1f} s")


if __name__ == "__main__":
    main()
