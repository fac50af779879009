"""pycma driving `Problem.evaluate`: the ask/tell loop of `cma` with each generation's
offspring evaluated in one batch on the backend.

    python examples/pycma.py            # full20, EJDM, sep-CMA-ES, λ 64, σ0 0.3, 8192 evaluations

and, for comparison, the library's own CMA-ES on the same problem (`mr.optimize`).
"""

import pathlib
import time
import warnings

warnings.filterwarnings("ignore", message="Could not import matplotlib")  # cma's plotting, unused
import cma  # noqa: E402
import numpy as np

import mocap_retarget as mr

WALK = pathlib.Path(__file__).resolve().parents[2] / "data" / "HDM_mm_01-02_03_120.c3d"


def main(evals=8192, seed=1):
    p = mr.Problem(mr.load(WALK), markers="full20", fitness="ejdm", backend="cpu")
    print(p)
    es = cma.CMAEvolutionStrategy(p.start(), 0.3, {
        "popsize": 64, "seed": seed, "maxfevals": evals, "CMA_diagonal": True, "verbose": -9,
    })
    t = time.perf_counter()
    while not es.stop():
        x = np.asarray(es.ask(), dtype=np.float64)
        es.tell(list(x), p.evaluate(x).tolist())
    wall = time.perf_counter() - t
    print(f"pycma (sep, λ 64): best f {es.result.fbest:.4f} after {es.result.evaluations} evaluations, {wall:.1f} s")
    t = time.perf_counter()
    r = mr.optimize(p, optimizer="cmaes", evals=evals, seed=seed)
    print(f"mr.optimize cmaes:  best f {r.fitness:.4f}, {time.perf_counter() - t:.1f} s; {r.verdict}")


if __name__ == "__main__":
    main()
