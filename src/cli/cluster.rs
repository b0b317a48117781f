//! What `tune` needs from a cluster of processes, whatever carries it (MPI under the `mpi`
//! feature, see `mpi.rs`). Without a cluster, `tune` runs in one process as always.

use mrtune::ga::Problem;

use super::Failure;

/// The leading process's view of a cluster: rank 0 runs the engine and writes every file;
/// the other ranks only evaluate.
pub trait Cluster {
    /// Number of processes, this one included.
    fn ranks(&self) -> usize;
    /// This process's threads when `--threads` is not given: its share of its node's cores.
    fn default_threads(&self) -> usize;
    /// Hands the resolved run config (`config.resolved.toml`) and the `--threads` choice to
    /// every other rank (without one, each rank takes its share of its node's cores), which
    /// set the same problem up. An error names the rank that could not.
    fn start(&self, resolved_toml: &str, threads: Option<usize>) -> Result<(), Failure>;
    /// `problem`, with each batch split among the ranks (results in input order, the same
    /// bits as one process would give).
    fn spread<'a>(&'a self, problem: &'a dyn Problem) -> Box<dyn Problem + 'a>;
    /// One line on what the ranks exchanged and how long the engine's serial part took, once
    /// the run is over.
    fn summary(&self, wall_s: f64, generations: u64) -> String;
}
