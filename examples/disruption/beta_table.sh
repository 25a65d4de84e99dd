#!/usr/bin/env bash
# The remnant of a Sun-like star after a tidal disruption as a function of the penetration
# factor β, at two resolutions: runs examples/disruption/disruption.toml for each β and N and
# prints, from the last row of each run's bound.csv, the gas mass fractions in the remnant,
# bound to the point mass and unbound (the star's mass is 1).
#
#   examples/disruption/beta_table.sh [work folder]      (default: beta-table)
#
# STARSPH names the executable (default: starsph on PATH); BETAS and SIZES override the lists.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
starsph="${STARSPH:-starsph}"
work="${1:-beta-table}"
betas="${BETAS:-0.5 0.7 1.0 1.5 2.0}"
sizes="${SIZES:-2000 8000}"
mkdir -p "$work"
printf '%-5s %6s %9s %9s %9s\n' beta N remnant bound unbound
for n in $sizes; do
  for beta in $betas; do
    name="beta${beta}-n${n}"
    sed -e "s/^beta = .*/beta = ${beta}/" \
        -e "s/particles = [0-9]*/particles = ${n}/" \
        "$here/disruption.toml" > "$work/$name.toml"
    grep -q "^beta = ${beta}$" "$work/$name.toml"
    "$starsph" run "$work/$name.toml" -o "$work/$name" -q --overwrite
    tail -n 1 "$work/$name/bound.csv" |
      awk -F, -v b="$beta" -v n="$n" '{ printf "%-5s %6s %9.4f %9.4f %9.4f\n", b, n, $2, $3, $4 }'
  done
done
