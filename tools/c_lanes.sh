#!/bin/sh
# mrtune's lane loop against the independent 8-lane C loop of benches/c/pid_lanes.c (issue 25),
# on the same 128 random PID candidates, both thesis scenarios, one thread, process CPU time,
# fastest of 30, three interleaved rounds. The C is built twice: without FMA, as mrtune
# computes (-ffp-contract=off), and with it (GCC contracts a*b+c by default). Their J agree
# with mrtune's to 1e-12 (tests/it/c_lanes.rs). Run from anywhere: sh tools/c_lanes.sh
# Meaningful on AVX-512 only: elsewhere GCC lowers the C's 64-byte vectors poorly.
set -e
cd "$(dirname "$0")/.."
t="${TMPDIR:-/tmp}/mrtune-c-lanes"
mkdir -p "$t"
cc -O3 -march=native -ffp-contract=off -o "$t/c_nofma" benches/c/pid_lanes.c -lm
cc -O3 -march=native -o "$t/c_fma" benches/c/pid_lanes.c -lm
cargo build --release --features dev --example prof_batch
awk 'BEGIN { srand(7); for (i = 0; i < 128; i++)
  printf "%.17g %.17g %.17g\n", 100 * rand(), 10 * 2000 ^ rand(), 0.2 * rand() }' > "$t/candidates.txt"
isa=avx512
grep -q avx512f /proc/cpuinfo || isa=avx2
for round in 1 2 3; do
    target/release/examples/prof_batch pid "$isa" 30 "$t/candidates.txt"
    "$t/c_nofma" "$t/candidates.txt" 30 > /dev/null
    "$t/c_fma" "$t/candidates.txt" 30 > /dev/null
done
