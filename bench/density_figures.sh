#!/usr/bin/env bash
# Reproduces the density figures of docs/PERFORMANCE.md: StarSPH's `bench density` on 10^6 uniform
# random, Plummer and clumpy particles (1 and 2 threads, fixed h and exact N_N, all kernels), and
# PySPH's symmetrised summation density on the same uniform problem, side by side in one run.
# Usage: bench/density_figures.sh [PYSPH_PYTHON]   (default /work/pysph-venv/bin/python; see bench/README.md)
set -euo pipefail
cd "$(dirname "$0")/.."
py=${1:-/work/pysph-venv/bin/python}
n=1000000
cargo build --release -q
B=target/release/starsph
tmp=$(mktemp -d)
$B -q generate plummer -N $n -o "$tmp/plummer.sph"
$B -q generate clumps -N $n -o "$tmp/clumps.sph"
$B -q generate uniform -N $n -o "$tmp/uniform.sph"
json() { "$@" --json | tail -n 1; }
echo "== uniform, fixed h"
for t in 1 2; do json $B -q bench density -N $n --fixed-h -t $t --repeat 5; done
echo "== uniform, exact N_N"
for t in 1 2; do json $B -q bench density -N $n -t $t --repeat 5; done
echo "== kernels (uniform, fixed h, 1 thread)"
for k in m4 m4-table wendland-c4; do json $B -q bench density -N $n --fixed-h -t 1 --repeat 5 --kernel $k; done
echo "== clustered, exact N_N"
for f in plummer clumps uniform; do for t in 1 2; do echo -n "$f "; json $B -q bench density --input "$tmp/$f.sph" -t $t --repeat 3; done; done
if [ -x "$py" ]; then
    echo "== PySPH (1 thread), random order and cell-sorted"
    OMP_NUM_THREADS=1 "$py" bench/pysph_density.py --particles $n --repeat 3 | tail -n 1
    OMP_NUM_THREADS=1 "$py" bench/pysph_density.py --particles $n --repeat 3 --sort | tail -n 1
    echo "== StarSPH again (2 threads, fixed h), same run"
    json $B -q bench density -N $n --fixed-h -t 2 --repeat 5
fi
rm -rf "$tmp"
