#!/bin/bash
# An overnight mrtune tuning run on a Slurm cluster: 4 nodes, one MPI rank per node, every
# core of a node evaluating through that rank's threads. Submit from the repository:
#
#     sbatch examples/slurm/tune.sbatch configs/fuzzy_pid.toml
#
# mrtune must be built with MPI (`cargo build --release --features mpi`) against the cluster's
# MPI (load its module first, e.g. `module load openmpi`). The results folder must be on a file
# system rank 0 can write; the other ranks read nothing from it.
#
# At the time limit Slurm sends SIGTERM to every task (and SIGKILL `KillWait` seconds later,
# 30 s by default): rank 0 finishes the batch in flight, saves the checkpoint and exits 143.
# `--signal=TERM@120` asks for that signal two minutes early, so a long batch still fits.
# Continue with `sbatch examples/slurm/tune.sbatch --resume results/<folder>`: any node
# count gives the same bits.
#SBATCH --job-name=mrtune
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=32
#SBATCH --time=08:00:00
#SBATCH --signal=TERM@120
#SBATCH --output=mrtune-%j.log

set -euo pipefail
threads=${SLURM_CPUS_PER_TASK:-1}
if [ "${1:-}" = "--resume" ]; then
  exec srun --kill-on-bad-exit=1 target/release/mrtune tune --resume "$2" --threads "$threads"
fi
config=${1:?usage: sbatch examples/slurm/tune.sbatch CONFIG.toml | --resume DIR}
# `srun` starts the ranks through PMI/PMIx; `mpirun -n "$SLURM_NTASKS"` works as well
exec srun --kill-on-bad-exit=1 target/release/mrtune tune "$config" --threads "$threads" \
  --out "results/$(basename "$config" .toml)-slurm-$SLURM_JOB_ID"
