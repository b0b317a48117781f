//! `mpirun -n N mrtune tune CONFIG` (feature `mpi`): rank 0 runs the engine, writes the results
//! folder and checkpoints; every rank, rank 0 included, evaluates a contiguous share of each
//! generation's batch with its own rayon pool.
//!
//! The protocol is a loop of collectives on the world communicator, led by rank 0:
//! - a header broadcast `[tag, a, b]`;
//! - `START` (a = length of the resolved config, b = `--threads` or 0): the config's bytes are
//!   broadcast, each rank sets the same problem up, and a gather of replies (a 0 byte = ready,
//!   or a 1 byte and the error text) tells rank 0 whether every rank could;
//! - `BATCH` (a = genomes, b = genes each): a scatter of each rank's genomes (raw `f64`), then a
//!   gather of each rank's evaluations, CBOR-encoded (ciborium, as the checkpoints: every `f64`
//!   keeps its bits);
//! - `STOP`: every rank leaves the loop and finalises MPI.
//!
//! The results are the single-process results bit for bit, for any rank count: every genome is
//! evaluated by the same deterministic code wherever it lands (the batched SIMD path gives the
//! scalar bits at any batch size), and rank 0 puts the answers back in input order. Nothing
//! about the ranks enters a checkpoint, so `--resume` works under any rank count.
//!
//! Signals: rank 0 handles SIGINT/SIGTERM as a single-process `tune` does (finish the batch,
//! checkpoint, exit 130/143). The other ranks only note them, for an external objective's
//! workers, and keep serving until rank 0 says `STOP`. A rank that dies takes the job down
//! (MPI's default error handler); the last checkpoint is then where a resume starts.

use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::anyhow;
use mpi::datatype::{Partition, PartitionMut};
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::*;
use mpi::{Count, Threading};
use mrtune::ga::{Evaluation, GeneSet, Problem};

use super::cluster::Cluster;
use super::{input, CliResult, Failure};

/// Rank 0's (empty) contribution to a gather. Not `&[]`: an empty slice's address is 1, which
/// Open MPI reads as `MPI_IN_PLACE`. For the same reason every rank's message has a byte.
static NOTHING: [u8; 1] = [0];

const STOP: u64 = 0;
const START: u64 = 1;
const BATCH: u64 = 2;

/// Environment variables that MPI launchers (Open MPI, MPICH/Hydra, PMIx, Slurm's PMI) set in
/// every process they start; without one, `tune` does not initialise MPI at all.
const LAUNCHER_VARS: [&str; 6] = [
    "OMPI_COMM_WORLD_SIZE",
    "PMI_SIZE",
    "PMIX_RANK",
    "PMI_RANK",
    "MV2_COMM_WORLD_SIZE",
    "MRTUNE_MPI",
];

/// How this process takes part in a `tune`.
pub enum Launch {
    /// Not started by an MPI launcher: an ordinary run.
    Single,
    /// Rank 0 (of one rank or more).
    Leader(Leader),
    /// Any other rank, with its default thread count.
    Worker(Universe, usize),
}

/// The default threads of a rank: its node's cores shared among the node's ranks, so that
/// `mpirun -n 4` on one 32-core node gives each rank 8 threads, not 32.
fn node_share(node_ranks: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / node_ranks.max(1)).max(1)
}

/// Initialises MPI when an MPI launcher started this process.
pub fn launch() -> Result<Launch, Failure> {
    if !LAUNCHER_VARS.iter().any(|v| std::env::var_os(v).is_some()) {
        return Ok(Launch::Single);
    }
    // the engine, and so every MPI call of rank 0, runs on a rayon thread: calls come from
    // one thread at a time, but not always the main one
    let (universe, level) = mpi::initialize_with_threading(Threading::Serialized)
        .ok_or_else(|| input(anyhow!("MPI is already initialised")))?;
    if level < Threading::Serialized {
        return Err(input(anyhow!(
            "this MPI library offers thread level {level:?}; mrtune needs MPI_THREAD_SERIALIZED"
        )));
    }
    let world = universe.world();
    // the ranks that share this node (a collective: every rank calls it here)
    let node_ranks = world.split_shared(world.rank()).size() as usize;
    let threads = node_share(node_ranks);
    Ok(match (world.rank(), world.size()) {
        (0, n) => Launch::Leader(Leader {
            _universe: universe,
            ranks: n as usize,
            threads,
            stats: Mutex::new(Stats::default()),
        }),
        _ => Launch::Worker(universe, threads),
    })
}

/// What rank 0 counts while it spreads batches.
#[derive(Default)]
struct Stats {
    batches: u64,
    genomes: u64,
    /// Genomes sent to the other ranks, and their bytes.
    sent_genomes: u64,
    sent_bytes: u64,
    /// Bytes of the results received for those genomes.
    recv_bytes: u64,
    /// Wall time inside batches (scatter, evaluation, gather) [s].
    batch_s: f64,
}

/// Rank 0 of a multi-rank run.
pub struct Leader {
    _universe: Universe,
    ranks: usize,
    /// Rank 0's default thread count (see `node_share`).
    threads: usize,
    stats: Mutex<Stats>,
}

fn header(tag: u64, a: u64, b: u64) {
    let world = SimpleCommunicator::world();
    let mut h = [tag, a, b];
    world.process_at_rank(0).broadcast_into(&mut h[..]);
}

/// The first genome of rank `r`'s share when `n` genomes are split among `ranks` (contiguous,
/// sizes differing by at most one).
fn share_start(n: usize, ranks: usize, r: usize) -> usize {
    n * r / ranks
}

/// Counts and displacements of a split of `n` genomes of `d` values each.
fn partition(n: usize, ranks: usize, d: usize) -> (Vec<Count>, Vec<Count>) {
    let counts = (0..ranks)
        .map(|r| ((share_start(n, ranks, r + 1) - share_start(n, ranks, r)) * d) as Count)
        .collect();
    let displs = (0..ranks)
        .map(|r| (share_start(n, ranks, r) * d) as Count)
        .collect();
    (counts, displs)
}

/// Rank 0's side of a gather of one byte message per rank (its own is empty): the messages,
/// indexed by rank.
fn gather_replies(ranks: usize) -> Vec<Vec<u8>> {
    let world = SimpleCommunicator::world();
    let root = world.process_at_rank(0);
    let mut lens: Vec<Count> = vec![0; ranks];
    root.gather_into_root(&0 as &Count, &mut lens[..]);
    let mut displs = Vec::with_capacity(ranks);
    let mut total = 0;
    for &l in &lens {
        displs.push(total);
        total += l;
    }
    // never empty: see NOTHING
    let mut bytes = vec![0u8; (total as usize).max(1)];
    {
        let mut part = PartitionMut::new(&mut bytes[..], &lens[..], &displs[..]);
        root.gather_varcount_into_root(&NOTHING[..0], &mut part);
    }
    (0..ranks)
        .map(|r| bytes[displs[r] as usize..(displs[r] + lens[r]) as usize].to_vec())
        .collect()
}

/// A worker rank's side of that gather.
fn send_reply(bytes: &[u8]) {
    let world = SimpleCommunicator::world();
    let root = world.process_at_rank(0);
    root.gather_into(&(bytes.len() as Count));
    root.gather_varcount_into(bytes);
}

fn encode(evals: &Option<Vec<Evaluation>>) -> Vec<u8> {
    let mut out = Vec::new();
    // writing into a Vec cannot fail
    let _ = ciborium::into_writer(evals, &mut out);
    out
}

impl Leader {
    /// Tells every other rank to leave its loop. Called once, when `tune` returns.
    pub fn stop(&self) {
        header(STOP, 0, 0);
    }

    /// One batch across the ranks; `None` when a rank's share was cancelled.
    fn batch(
        &self,
        inner: &dyn Problem,
        genomes: &[Vec<f64>],
        cancel: Option<&AtomicBool>,
    ) -> Option<Vec<Evaluation>> {
        let t0 = Instant::now();
        let n = genomes.len();
        let d = genomes.first().map_or(0, Vec::len);
        let world = SimpleCommunicator::world();
        let root = world.process_at_rank(0);
        header(BATCH, n as u64, d as u64);
        let flat: Vec<f64> = genomes.concat();
        let (counts, displs) = partition(n, self.ranks, d);
        let mut mine = vec![0.0; counts[0] as usize];
        root.scatter_varcount_into_root(
            &Partition::new(&flat[..], &counts[..], &displs[..]),
            &mut mine[..],
        );
        let own_n = share_start(n, self.ranks, 1);
        let own = match cancel {
            Some(c) => inner.evaluate_batch_cancellable(&genomes[..own_n], c),
            None => Some(inner.evaluate_batch(&genomes[..own_n])),
        };
        let replies = gather_replies(self.ranks);
        let mut out = own?;
        out.reserve(n - own_n);
        let mut cancelled = false;
        for (r, reply) in replies.iter().enumerate().skip(1) {
            let (lo, hi) = (
                share_start(n, self.ranks, r),
                share_start(n, self.ranks, r + 1),
            );
            match ciborium::from_reader::<Option<Vec<Evaluation>>, _>(&reply[..]) {
                Ok(Some(e)) if e.len() == hi - lo => out.extend(e),
                Ok(None) => cancelled = true,
                Ok(Some(e)) => out.extend((lo..hi).map(|_| {
                    Evaluation::failed(
                        f64::INFINITY,
                        format!("rank {r} answered {} evaluations for {}", e.len(), hi - lo),
                    )
                })),
                Err(e) => out.extend((lo..hi).map(|_| {
                    Evaluation::failed(f64::INFINITY, format!("rank {r}: unreadable reply: {e}"))
                })),
            }
        }
        let mut s = self.stats.lock().unwrap_or_else(|p| p.into_inner());
        s.batches += 1;
        s.genomes += n as u64;
        s.sent_genomes += (n - own_n) as u64;
        s.sent_bytes += ((n - own_n) * d * 8) as u64;
        s.recv_bytes += replies.iter().map(|b| b.len() as u64).sum::<u64>();
        s.batch_s += t0.elapsed().as_secs_f64();
        (!cancelled).then_some(out)
    }
}

impl Cluster for Leader {
    fn ranks(&self) -> usize {
        self.ranks
    }

    fn default_threads(&self) -> usize {
        self.threads
    }

    fn start(&self, resolved_toml: &str, threads: Option<usize>) -> Result<(), Failure> {
        let world = SimpleCommunicator::world();
        let root = world.process_at_rank(0);
        header(
            START,
            resolved_toml.len() as u64,
            threads.unwrap_or(0) as u64,
        );
        let mut text = resolved_toml.as_bytes().to_vec();
        root.broadcast_into(&mut text[..]);
        let replies = gather_replies(self.ranks);
        for (r, b) in replies.iter().enumerate().skip(1) {
            if b.first() != Some(&0) {
                return Err(input(anyhow!(
                    "MPI rank {r} could not set the run up: {}",
                    String::from_utf8_lossy(b.get(1..).unwrap_or_default())
                )));
            }
        }
        Ok(())
    }

    fn spread<'a>(&'a self, problem: &'a dyn Problem) -> Box<dyn Problem + 'a> {
        Box::new(Spread {
            leader: self,
            inner: problem,
        })
    }

    fn summary(&self, wall_s: f64, generations: u64) -> String {
        let s = self.stats.lock().unwrap_or_else(|p| p.into_inner());
        let per = |b: u64, k: u64| if k == 0 { 0.0 } else { b as f64 / k as f64 };
        let serial = (wall_s - s.batch_s).max(0.0);
        format!(
            "mpi: {} rank(s), {} batches of {:.1} genomes on average, {:.2} ms each; {:.0} bytes \
             sent per genome, {:.0} bytes received per result; outside the batches (engine, \
             files) {:.2} ms per generation",
            self.ranks,
            s.batches,
            per(s.genomes, s.batches),
            1e3 * s.batch_s / s.batches.max(1) as f64,
            per(s.sent_bytes, s.sent_genomes),
            per(s.recv_bytes, s.sent_genomes),
            1e3 * serial / generations.max(1) as f64,
        )
    }
}

/// A problem whose batches are spread over the ranks; single evaluations stay on rank 0.
struct Spread<'a> {
    leader: &'a Leader,
    inner: &'a dyn Problem,
}

impl Problem for Spread<'_> {
    fn genes(&self) -> &GeneSet {
        self.inner.genes()
    }
    fn evaluate(&self, genome: &[f64]) -> Evaluation {
        self.inner.evaluate(genome)
    }
    fn evaluate_batch(&self, genomes: &[Vec<f64>]) -> Vec<Evaluation> {
        // a rank whose external workers were told to stop (a signal to that rank alone)
        // answers nothing; this batch may not be cut short, so rank 0 evaluates it: the
        // same bits, later
        self.leader
            .batch(self.inner, genomes, None)
            .unwrap_or_else(|| self.inner.evaluate_batch(genomes))
    }
    fn evaluate_batch_cancellable(
        &self,
        genomes: &[Vec<f64>],
        cancel: &AtomicBool,
    ) -> Option<Vec<Evaluation>> {
        self.leader.batch(self.inner, genomes, Some(cancel))
    }
    fn reference_point(&self) -> Option<Vec<f64>> {
        self.inner.reference_point()
    }
    fn fingerprint(&self) -> String {
        self.inner.fingerprint()
    }
}

/// The loop of every rank but 0: set the problem up when told, evaluate shares, stop when
/// told. Prints nothing unless its problem cannot be set up (rank 0 reports that too).
pub fn serve(universe: Universe, default_threads: usize) -> CliResult {
    let world = universe.world();
    let rank = world.rank() as usize;
    let ranks = world.size() as usize;
    let root = world.process_at_rank(0);
    // a scheduler's SIGTERM reaches every rank: rank 0 saves and says STOP; here it only
    // tells an external objective's workers to stop
    let cancel = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&cancel)).map_err(super::io)?;
    }
    let mut job: Option<(super::tune::Job, rayon::ThreadPool)> = None;
    loop {
        let mut h = [0u64; 3];
        root.broadcast_into(&mut h[..]);
        match h[0] {
            START => {
                let mut text = vec![0u8; h[1] as usize];
                root.broadcast_into(&mut text[..]);
                let threads = if h[2] > 0 {
                    h[2] as usize
                } else {
                    default_threads
                };
                // a leading byte: 0 = ready, 1 = the error text follows
                let err = match set_up(&text, threads, &cancel) {
                    Ok(j) => {
                        job = Some(j);
                        vec![0]
                    }
                    Err(e) => {
                        let mut b = vec![1];
                        b.extend(format!("{:#}", e.error()).into_bytes());
                        b
                    }
                };
                send_reply(&err);
            }
            BATCH => {
                let (n, d) = (h[1] as usize, h[2] as usize);
                let (lo, hi) = (share_start(n, ranks, rank), share_start(n, ranks, rank + 1));
                let mut flat = vec![0.0f64; (hi - lo) * d];
                root.scatter_varcount_into(&mut flat[..]);
                let genomes: Vec<Vec<f64>> = if d == 0 {
                    vec![Vec::new(); hi - lo]
                } else {
                    flat.chunks(d).map(<[f64]>::to_vec).collect()
                };
                let evals = match &job {
                    Some((j, pool)) => {
                        pool.install(|| j.problem().evaluate_batch_cancellable(&genomes, &cancel))
                    }
                    None => Some(
                        genomes
                            .iter()
                            .map(|_| Evaluation::failed(f64::INFINITY, "rank not set up"))
                            .collect(),
                    ),
                };
                send_reply(&encode(&evals));
            }
            _ => break,
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// Builds a worker rank's problem from the resolved config rank 0 sent.
fn set_up(
    text: &[u8],
    threads: usize,
    cancel: &Arc<AtomicBool>,
) -> Result<(super::tune::Job, rayon::ThreadPool), Failure> {
    let text = std::str::from_utf8(text).map_err(|e| input(anyhow!("config: {e}")))?;
    let threads = super::tune::check_threads(Some(threads))?;
    let job = super::tune::parse_resolved(text, "the resolved config from rank 0")?
        .into_job(threads, Arc::clone(cancel))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| input(anyhow!("--threads: {e}")))?;
    Ok((job, pool))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_cover_the_batch_in_order() {
        for n in 0..20 {
            for ranks in 1..6 {
                let (c, d) = partition(n, ranks, 3);
                assert_eq!(c.iter().sum::<Count>() as usize, 3 * n);
                let sizes: Vec<usize> = c.iter().map(|&x| x as usize / 3).collect();
                let (lo, hi) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
                assert!(hi - lo <= 1, "n {n} ranks {ranks}: {sizes:?}");
                for r in 1..ranks {
                    assert_eq!(d[r], d[r - 1] + c[r - 1]);
                }
            }
        }
    }
}
