#!/usr/bin/env python3
"""Peer benchmark: PySPH's summation density, single-threaded, for comparison with StarSPH.

N uniform random particles in the unit box (numpy, fixed seed), one fixed smoothing length

    h = 0.5 * (3 N_N / (4 pi N))**(1/3)

so that a sphere of radius 2h holds N_N particles on average (default N_N = 48), equal masses 1/N
(rho = 1).  The timed work is PySPH's neighbour-search update (LinkedListNNPS, the default of
pysph.tools.sph_evaluator.SPHEvaluator, with its neighbour cache) plus one evaluation of the
symmetrised summation density

    rho_i = sum_j m_j (W(r_ij, h_i) + W(r_ij, h_j)) / 2

with PySPH's CubicSpline kernel in 3D (support 2h, sigma = 1/(pi h^3), the M4 spline of
Monaghan 1992).  Compilation (Cython, cached under ~/.pysph) and the first call are not timed:
the evaluation runs once, then `--repeat` more times and the best is reported.

Run single-threaded: OpenMP is off in compyle's configuration and OMP_NUM_THREADS is forced to 1.

    python bench/pysph_density.py                  # N = 10^6, prints a JSON line at the end
    python bench/pysph_density.py --check          # N = 2000, compare against numpy brute force

See bench/README.md for the install recipe and measured figures.
"""

import argparse
import json
import os
import platform
import sys
import time

os.environ["OMP_NUM_THREADS"] = "1"

import numpy as np  # noqa: E402

from compyle.config import get_config  # noqa: E402
from pysph.base.kernels import CubicSpline  # noqa: E402
from pysph.base.nnps import LinkedListNNPS  # noqa: E402
from pysph.base.utils import get_particle_array  # noqa: E402
from pysph.sph.equation import Equation  # noqa: E402
from pysph.tools.sph_evaluator import SPHEvaluator  # noqa: E402


class SymmetrisedSummationDensity(Equation):
    """rho_i = sum_j m_j (W(r_ij, h_i) + W(r_ij, h_j)) / 2, the gather-scatter mean of
    PySPH's SummationDensity (which uses W(r_ij, (h_i + h_j)/2))."""

    def initialize(self, d_idx, d_rho):
        d_rho[d_idx] = 0.0

    def loop(self, d_idx, d_rho, d_h, s_idx, s_m, s_h, XIJ, RIJ, SPH_KERNEL):
        wi = SPH_KERNEL.kernel(XIJ, RIJ, d_h[d_idx])
        wj = SPH_KERNEL.kernel(XIJ, RIJ, s_h[s_idx])
        d_rho[d_idx] += s_m[s_idx] * 0.5 * (wi + wj)


def smoothing_length(n, neighbours):
    """h with (4 pi / 3) (2h)^3 n = N_N in the unit box."""
    return 0.5 * (3.0 * neighbours / (4.0 * np.pi * n)) ** (1.0 / 3.0)


def make_particles(n, neighbours, seed):
    rng = np.random.default_rng(seed)
    x, y, z = rng.random((3, n))
    h = np.full(n, smoothing_length(n, neighbours))
    m = np.full(n, 1.0 / n)
    return get_particle_array(name="fluid", x=x, y=y, z=z, h=h, m=m, rho=np.zeros(n))


def m4_kernel(r, h):
    """M4 cubic spline, support 2h: 1/(pi h^3) {1 - 1.5 q^2 + 0.75 q^3; 0.25 (2 - q)^3; 0}."""
    q = r / h
    w = np.where(q < 1.0, 1.0 - 1.5 * q * q + 0.75 * q ** 3, np.where(q < 2.0, 0.25 * (2.0 - q) ** 3, 0.0))
    return w / (np.pi * h ** 3)


def brute_force_density(pa, chunk=256):
    """O(N^2) numpy symmetrised sum, self term included."""
    pos = np.stack([pa.x, pa.y, pa.z], axis=1)
    h, m = pa.h.copy(), pa.m.copy()
    rho = np.empty(len(h))
    for start in range(0, len(h), chunk):
        stop = min(start + chunk, len(h))
        r = np.linalg.norm(pos[start:stop, None, :] - pos[None, :, :], axis=2)
        w = 0.5 * (m4_kernel(r, h[start:stop, None]) + m4_kernel(r, h[None, :]))
        rho[start:stop] = w @ m
    return rho


def build_evaluator(pa):
    eq = SymmetrisedSummationDensity(dest="fluid", sources=["fluid"])
    return SPHEvaluator(
        arrays=[pa], equations=[eq], dim=3, kernel=CubicSpline(dim=3), backend="cython", nnps_factory=LinkedListNNPS
    )


def timed_run(ev):
    """One neighbour-search update plus one density evaluation: (total, update, evaluate) seconds."""
    t0 = time.perf_counter()
    ev.update()
    t1 = time.perf_counter()
    ev.evaluate()
    t2 = time.perf_counter()
    return t2 - t0, t1 - t0, t2 - t1


def check_kernel_matches_m4():
    """PySPH's CubicSpline(dim=3) evaluated directly against the M4 formula."""
    k = CubicSpline(dim=3)
    worst = 0.0
    for h in (0.3, 1.0, 2.5):
        for q in np.linspace(0.0, 2.5, 251):
            r = q * h
            a = k.kernel([r, 0.0, 0.0], r, h)
            b = float(m4_kernel(np.array(r), h))
            worst = max(worst, abs(a - b) / max(abs(b), 1e-300) if b != 0 else abs(a))
    return worst


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--particles", type=int, default=None, help="N (default 1000000, or 2000 with --check)")
    p.add_argument("--neighbours", type=float, default=48.0, help="mean neighbours within 2h (default 48)")
    p.add_argument("--repeat", type=int, default=3, help="timed evaluations after the first; best is reported")
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--check", action="store_true", help="compare with a brute-force numpy sum (small N)")
    p.add_argument("--sort", action="store_true",
                   help="reorder the particles once by linked-list cell (PySPH's spatially_order_particles) "
                        "before timing; the reordering itself is not timed")
    args = p.parse_args()
    n = args.particles if args.particles is not None else (2000 if args.check else 1_000_000)

    cfg = get_config()
    cfg.use_openmp = False
    cfg.use_opencl = False

    pa = make_particles(n, args.neighbours, args.seed)
    h = pa.h[0]
    print(f"PySPH summation density: N = {n}, N_N = {args.neighbours:g}, h = {h:.6g}, threads = 1", flush=True)

    t0 = time.perf_counter()
    ev = build_evaluator(pa)
    t_compile = time.perf_counter() - t0
    if args.sort:
        t0 = time.perf_counter()
        ev.update()
        ev.nnps.spatially_order_particles(0)
        print(f"  spatial ordering {time.perf_counter() - t0:.3f} s (not timed below)", flush=True)
    t_first = timed_run(ev)[0]
    print(f"  build/compile {t_compile:.3f} s, first evaluation {t_first:.3f} s", flush=True)

    runs = [timed_run(ev) for _ in range(max(args.repeat, 1))]
    best, best_update, best_eval = min(runs)
    us = best / n * 1e6
    print(f"  update + evaluate (s): {', '.join(f'{t:.4f} ({u:.3f} + {e:.3f})' for t, u, e in runs)}")
    print(f"  best {best:.4f} s = {us:.4f} us/particle")

    rho = pa.rho.copy()
    print(f"  mean rho = {rho.mean():.6f} (Poisson expectation 1 + 32/(3 N_N) = {1 + 32 / (3 * args.neighbours):.6f}"
          f" away from the walls; the box walls lower it)")

    result = {
        "code": "pysph",
        "version": __import__("pysph").__version__,
        "particles": n,
        "threads": 1,
        "neighbours": args.neighbours,
        "nnps": "LinkedListNNPS",
        "kernel": "CubicSpline",
        "order": "cell-sorted" if args.sort else "random",
        "density_seconds": best,
        "nnps_update_seconds": best_update,
        "evaluate_seconds": best_eval,
        "us_per_particle": us,
        "compile_seconds": t_compile,
        "machine": platform.processor() or platform.machine(),
    }
    if args.check:
        worst_kernel = check_kernel_matches_m4()
        ref = brute_force_density(pa)
        rel = np.abs(rho - ref) / ref
        print(f"  CubicSpline(dim=3) vs M4 formula: worst relative difference {worst_kernel:.3e}")
        print(f"  rho vs brute force: max relative difference {rel.max():.3e}, mean {rel.mean():.3e}")
        result["check_max_rel_diff"] = float(rel.max())
        result["kernel_max_rel_diff"] = float(worst_kernel)
        ok = rel.max() < 1e-10 and worst_kernel < 1e-12
        print("  check", "PASSED" if ok else "FAILED")
        print(json.dumps(result))
        return 0 if ok else 1
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
